-- Finished preshear states of simulations, kept per lab so that a later job with the same
-- preshear branches from them instead of recomputing it (issue 19, docs/shared-lab.md).
-- A state is keyed by the content hash of what determines it (src/job/reuse.rs: φ, the dem
-- block's physics and numerics, the preshear strain, the packing seed, the engine version).
-- It outlives the job that made it (made_by_job is a name, not a reference): the state is
-- what it is whoever made it. Evicted least recently used first beyond the lab's limits.

CREATE TABLE preshear_states (
    lab            TEXT NOT NULL REFERENCES labs (name) ON DELETE CASCADE,
    state_hash     TEXT NOT NULL,
    engine_version INTEGER NOT NULL,
    made_by_job    TEXT NOT NULL,
    replica        INTEGER NOT NULL,            -- the replica index in the making job
    steps          INTEGER NOT NULL,            -- time steps of the preshear
    particles      INTEGER NOT NULL,
    data           BLOB NOT NULL,               -- the engine's checkpoint encoding
    bytes          INTEGER NOT NULL,
    created_at     INTEGER NOT NULL,
    last_used_at   INTEGER NOT NULL,
    uses           INTEGER NOT NULL DEFAULT 0,  -- later jobs that started from it
    PRIMARY KEY (lab, state_hash)
);

CREATE INDEX preshear_states_by_use ON preshear_states (lab, last_used_at);

-- The lab's limits (NULL: the server's defaults, 1 GiB and 30 days; 0 bytes: keep none).
ALTER TABLE labs ADD COLUMN preshear_max_bytes INTEGER;
ALTER TABLE labs ADD COLUMN preshear_max_age_s INTEGER;
