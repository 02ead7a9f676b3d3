-- Provenance of every attempt at a job: which server, host and build ran it, when, how it
-- ended and what it cost. A job re-run after a crash has one row per attempt.

CREATE TABLE runs (
    job_id     TEXT NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    attempt    INTEGER NOT NULL,
    owner      TEXT NOT NULL,                               -- lease owner (server instance)
    host       TEXT NOT NULL,
    version    TEXT NOT NULL,                               -- shearlab version
    git_commit TEXT NOT NULL,                               -- commit the binary was built from
    started_at INTEGER NOT NULL,
    ended_at   INTEGER,
    outcome    TEXT,                                        -- succeeded | failed | cancelled | released | lease_lost | store_failed
    wall_s     REAL,
    cpu_s      REAL,
    PRIMARY KEY (job_id, attempt)
);
