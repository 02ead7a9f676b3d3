-- Jobs, their series (one row per point) and their analysis summaries.
-- Times are Unix milliseconds (UTC).

CREATE TABLE jobs (
    num                  INTEGER PRIMARY KEY AUTOINCREMENT, -- creation order, pagination cursor
    id                   TEXT NOT NULL UNIQUE,              -- public id (UUID v4)
    kind                 TEXT NOT NULL,
    spec                 TEXT NOT NULL,                     -- the spec as submitted
    spec_canonical       TEXT NOT NULL,                     -- validated, every default filled in
    spec_hash            TEXT NOT NULL,                     -- SHA-256 of the canonical physics
    phi                  REAL NOT NULL,
    label                TEXT,
    tags                 TEXT NOT NULL DEFAULT '[]',        -- JSON array of strings
    priority             INTEGER NOT NULL,                  -- 0: cheap (fast lane), 1: expensive
    status               TEXT NOT NULL CHECK (status IN
                           ('queued', 'running', 'cancel_requested', 'succeeded', 'failed', 'cancelled')),
    progress             REAL NOT NULL DEFAULT 0,
    attempts             INTEGER NOT NULL DEFAULT 0,
    lease_owner          TEXT,
    lease_expires_at     INTEGER,
    created_at           INTEGER NOT NULL,
    started_at           INTEGER,
    finished_at          INTEGER,
    wall_s               REAL,
    cpu_s                REAL,
    points               INTEGER NOT NULL DEFAULT 0,        -- points stored so far
    error_reason         TEXT,                              -- invalid | jammed | engine_error | ...
    error_message        TEXT,
    jammed               TEXT,                              -- JSON: [{theta_deg, strain, phase}]
    idempotency_key      TEXT UNIQUE,
    idempotency_response TEXT                               -- JSON body returned for that key
);

CREATE INDEX jobs_claim ON jobs (status, priority, num);
CREATE INDEX jobs_hash ON jobs (spec_hash);
CREATE INDEX jobs_kind_phi ON jobs (kind, phi);

CREATE TABLE points (
    job_id    TEXT NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    seq       INTEGER NOT NULL,
    theta_deg REAL NOT NULL,
    strain    REAL NOT NULL,
    eta12     REAL NOT NULL,
    eta32     REAL NOT NULL,
    eta12_h   REAL NOT NULL,
    eta12_c   REAL NOT NULL,
    eta32_h   REAL NOT NULL,
    eta32_c   REAL NOT NULL,
    xi        REAL NOT NULL,
    a11       REAL NOT NULL,
    a22       REAL NOT NULL,
    a33       REAL NOT NULL,
    a12       REAL NOT NULL,
    a13       REAL NOT NULL,
    a23       REAL NOT NULL,
    eta12_err REAL,                                         -- uncertainties (DEM replicas, experiments)
    eta32_err REAL,
    raw       TEXT,                                         -- JSON of raw channels (experiments)
    PRIMARY KEY (job_id, seq)
) WITHOUT ROWID;

CREATE INDEX points_by_angle ON points (job_id, theta_deg, strain);

CREATE TABLE summaries (
    job_id   TEXT PRIMARY KEY REFERENCES jobs (id) ON DELETE CASCADE,
    summary  TEXT NOT NULL,                                 -- analysis::Summary as JSON
    accuracy TEXT NOT NULL,                                 -- how accurate, as JSON
    timing   TEXT NOT NULL                                  -- how fast, as JSON
);
