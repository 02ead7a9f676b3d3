-- Hardening under hostile and careless use (issue 17).

-- Token lineage: a token made through the API records the token that made it and the root of
-- its family (the token made by `shearlab admin`); revoking or expiring an ancestor ends its
-- descendants, and rate and active-job limits are counted against the root's budget too.
ALTER TABLE tokens ADD COLUMN parent_id TEXT;               -- NULL: made by the admin CLI
ALTER TABLE tokens ADD COLUMN root_id TEXT;                 -- NULL: the token is a root
CREATE INDEX tokens_by_parent ON tokens (parent_id);
CREATE INDEX tokens_by_root ON tokens (root_id);

-- Storage quotas per lab (NULL: the server's default, `serve --lab-max-points` and
-- `--lab-max-upload-bytes`).
ALTER TABLE labs ADD COLUMN max_points INTEGER;
ALTER TABLE labs ADD COLUMN max_upload_bytes INTEGER;

-- Fair scheduling counts each lab's running jobs at every claim.
CREATE INDEX jobs_lab_status ON jobs (lab, status);
CREATE INDEX jobs_lab_started ON jobs (lab, started_at);
