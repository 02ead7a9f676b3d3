-- Checkpoints of long simulations: the latest saved state of each track (a replica's
-- preshear, one angle of one replica), so that a job interrupted by a crash or a shutdown
-- resumes where it was. Removed when the job ends.

CREATE TABLE checkpoints (
    job_id   TEXT NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    track    TEXT NOT NULL,
    strain   REAL NOT NULL,                                 -- simulation strain at the save
    data     BLOB NOT NULL,                                 -- engine-encoded state
    saved_at INTEGER NOT NULL,
    UNIQUE (job_id, track)
);
