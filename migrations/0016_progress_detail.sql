-- What a running job reports beside its fraction done (JSON): a fit's starts done of its
-- starts and the best χ²/dof so far (docs/fit.md). NULL for jobs that report a fraction only.
ALTER TABLE jobs ADD COLUMN progress_detail TEXT;
