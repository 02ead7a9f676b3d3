-- Compact points for uploads, and the points queued jobs will store (issue 17, items 2 and 5).

-- An experiment's points, per angle in blocks of consecutive sequence numbers: each block's
-- columns (strain, eta12, eta32, their errors, the file's line of each point, the file's
-- other channels) as little-endian f64 arrays in one BLOB (`store::blocks` has the format).
-- One row per block instead of one per point: about 8 bytes per value instead of ~20x the
-- CSV. Points stored before this migration stay in `points`; readers read both tables.
-- A plain rowid table: its rows hold large BLOBs (WITHOUT ROWID is for small rows).
CREATE TABLE point_blocks (
    job_id     TEXT NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    seq_first  INTEGER NOT NULL,                            -- its points: seq_first..=seq_last
    seq_last   INTEGER NOT NULL,
    theta_deg  REAL NOT NULL,
    strain_min REAL NOT NULL,                               -- for strain filters
    strain_max REAL NOT NULL,
    n          INTEGER NOT NULL,
    data       BLOB NOT NULL
);

CREATE UNIQUE INDEX point_blocks_by_seq ON point_blocks (job_id, seq_first);

-- The points a job is estimated to store (from its spec at submission): queued and running
-- jobs count against their lab's max_points quota with it.
ALTER TABLE jobs ADD COLUMN estimated_points INTEGER NOT NULL DEFAULT 0;
