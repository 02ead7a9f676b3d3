-- Shared lab storage: labs own jobs (and through them uploads, points, summaries, runs);
-- bearer tokens, stored hashed, give one lab read, write or admin access, with limits.
--
-- Existing data (a single-user store from before labs existed) belongs to the lab `local`,
-- which always exists: the no-authentication mode (loopback only) works in it.

CREATE TABLE labs (
    name       TEXT PRIMARY KEY,                            -- [a-z0-9][a-z0-9_-]{0,63}
    created_at INTEGER NOT NULL
);

INSERT INTO labs (name, created_at) VALUES ('local', CAST(strftime('%s', 'now') AS INTEGER) * 1000);

CREATE TABLE tokens (
    id                   TEXT PRIMARY KEY,                  -- public part of the token (16 hex)
    lab                  TEXT NOT NULL REFERENCES labs (name),
    scope                TEXT NOT NULL CHECK (scope IN ('read', 'write', 'admin')),
    secret_sha256        TEXT NOT NULL,                     -- hex SHA-256 of the secret part
    label                TEXT,
    created_at           INTEGER NOT NULL,
    expires_at           INTEGER,                           -- NULL: never
    revoked_at           INTEGER,                           -- NULL: valid
    rate_per_minute      INTEGER NOT NULL,                  -- requests
    max_active_jobs      INTEGER NOT NULL,                  -- queued or running, submitted by it
    upload_bytes_per_day INTEGER NOT NULL                   -- rolling 24 h window
);

CREATE INDEX tokens_by_lab ON tokens (lab, created_at);

-- SQLite's ADD COLUMN cannot carry a REFERENCES clause with a non-NULL default while foreign
-- keys are on; the lab of a job is checked by the code that writes it (only existing labs).
ALTER TABLE jobs ADD COLUMN lab TEXT NOT NULL DEFAULT 'local';
ALTER TABLE jobs ADD COLUMN token_id TEXT;                  -- who submitted it (NULL: local mode)
CREATE INDEX jobs_lab ON jobs (lab, num);
CREATE INDEX jobs_lab_hash ON jobs (lab, spec_hash);
CREATE INDEX jobs_token_active ON jobs (token_id, status);

-- Idempotency keys are per lab now, stored as `lab/key`: the keys of before are the local lab's.
UPDATE jobs SET idempotency_key = 'local/' || idempotency_key WHERE idempotency_key IS NOT NULL;

ALTER TABLE uploads ADD COLUMN token_id TEXT;               -- who uploaded it (NULL: local mode)

-- Bytes uploaded per token, for its daily allowance: a ledger of its own, so that deleting
-- a job (and its uploads) does not give the allowance back.
CREATE TABLE upload_usage (
    token_id TEXT NOT NULL,
    at       INTEGER NOT NULL,                              -- Unix ms
    bytes    INTEGER NOT NULL
);
CREATE INDEX upload_usage_by_token ON upload_usage (token_id, at);
