-- The cost of a job estimated at submission (issue 19.3, `job::cost::Estimate` as JSON):
-- particle-steps, CPU hours, memory, wall time on the server and the cluster. NULL for jobs
-- stored before this migration (the API then shows no estimate).
ALTER TABLE jobs ADD COLUMN estimate TEXT;
