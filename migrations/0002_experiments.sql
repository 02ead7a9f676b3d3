-- no-transaction
-- Experiments (cross-rheometer uploads).
--
-- 1. jobs: a new status 'awaiting_data' (an experiment job waits for its files; it is never
--    queued), so the CHECK constraint needs a new table definition.
-- 2. points: the hydrodynamic/contact parts, xi and the fabric become nullable; a rheometer
--    measures only the total eta12 and eta32 (NULL there), models and simulations keep filling
--    every column.
-- 3. uploads: one row per accepted file, with its provenance (file name, sha256, the bytes
--    themselves, formats, units and every conversion constant).
--
-- SQLite cannot alter a CHECK constraint or a NOT NULL in place: the tables are rebuilt
-- (the documented 12-step procedure). That needs foreign keys off, which cannot change inside
-- a transaction, hence `no-transaction` above and an explicit transaction here.

PRAGMA foreign_keys = OFF;

BEGIN IMMEDIATE;

CREATE TABLE jobs_new (
    num                  INTEGER PRIMARY KEY AUTOINCREMENT,
    id                   TEXT NOT NULL UNIQUE,
    kind                 TEXT NOT NULL,
    spec                 TEXT NOT NULL,
    spec_canonical       TEXT NOT NULL,
    spec_hash            TEXT NOT NULL,
    phi                  REAL NOT NULL,
    label                TEXT,
    tags                 TEXT NOT NULL DEFAULT '[]',
    priority             INTEGER NOT NULL,
    status               TEXT NOT NULL CHECK (status IN
                           ('queued', 'running', 'cancel_requested', 'succeeded', 'failed', 'cancelled',
                            'awaiting_data')),
    progress             REAL NOT NULL DEFAULT 0,
    attempts             INTEGER NOT NULL DEFAULT 0,
    lease_owner          TEXT,
    lease_expires_at     INTEGER,
    created_at           INTEGER NOT NULL,
    started_at           INTEGER,
    finished_at          INTEGER,
    wall_s               REAL,
    cpu_s                REAL,
    points               INTEGER NOT NULL DEFAULT 0,
    error_reason         TEXT,
    error_message        TEXT,
    jammed               TEXT,
    idempotency_key      TEXT UNIQUE,
    idempotency_response TEXT
);

INSERT INTO jobs_new SELECT num, id, kind, spec, spec_canonical, spec_hash, phi, label, tags,
    priority, status, progress, attempts, lease_owner, lease_expires_at, created_at, started_at,
    finished_at, wall_s, cpu_s, points, error_reason, error_message, jammed, idempotency_key,
    idempotency_response FROM jobs;
DROP TABLE jobs;
ALTER TABLE jobs_new RENAME TO jobs;

CREATE INDEX jobs_claim ON jobs (status, priority, num);
CREATE INDEX jobs_hash ON jobs (spec_hash);
CREATE INDEX jobs_kind_phi ON jobs (kind, phi);

CREATE TABLE points_new (
    job_id    TEXT NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    seq       INTEGER NOT NULL,
    theta_deg REAL NOT NULL,
    strain    REAL NOT NULL,
    eta12     REAL NOT NULL,
    eta32     REAL NOT NULL,
    eta12_h   REAL,                                          -- NULL: not measured (experiments)
    eta12_c   REAL,
    eta32_h   REAL,
    eta32_c   REAL,
    xi        REAL,
    a11       REAL,
    a22       REAL,
    a33       REAL,
    a12       REAL,
    a13       REAL,
    a23       REAL,
    eta12_err REAL,
    eta32_err REAL,
    raw       TEXT,                                          -- JSON of raw channels (experiments)
    PRIMARY KEY (job_id, seq)
) WITHOUT ROWID;

INSERT INTO points_new SELECT job_id, seq, theta_deg, strain, eta12, eta32, eta12_h, eta12_c,
    eta32_h, eta32_c, xi, a11, a22, a33, a12, a13, a23, eta12_err, eta32_err, raw FROM points;
DROP TABLE points;
ALTER TABLE points_new RENAME TO points;

CREATE INDEX points_by_angle ON points (job_id, theta_deg, strain);

-- summaries references jobs by name and is untouched.

CREATE TABLE uploads (
    id          TEXT PRIMARY KEY,                            -- public id (UUID v4)
    job_id      TEXT NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    created_at  INTEGER NOT NULL,                            -- Unix ms
    file_name   TEXT,                                        -- as sent (multipart) or ?file_name=
    sha256      TEXT NOT NULL,                               -- of the bytes as received
    bytes       INTEGER NOT NULL,
    content     BLOB NOT NULL,                               -- the file itself, for re-analysis
    thetas      TEXT NOT NULL,                               -- JSON array of the angles it holds
    seq_first   INTEGER NOT NULL,                            -- its points: seq_first..=seq_last
    seq_last    INTEGER NOT NULL,
    provenance  TEXT NOT NULL                                -- JSON: format, encoding, decimal
                                                             -- separator, columns and units,
                                                             -- every conversion constant
);

CREATE INDEX uploads_by_job ON uploads (job_id, created_at);

COMMIT;

PRAGMA foreign_keys = ON;
