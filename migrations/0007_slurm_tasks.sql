-- Simulations run on a Slurm cluster (queue::executor::slurm): one row per (job, track,
-- attempt), i.e. per array task submitted. The server finds its Slurm work here after a
-- restart (nothing is submitted twice) and the provenance shows every attempt.
-- A row is written before its `sbatch` (state 'submitting', no Slurm id yet); a server that
-- died between the two finds the submission again in squeue by its comment.

CREATE TABLE slurm_tasks (
    job_id        TEXT NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    track         TEXT NOT NULL,                -- replica<r>/preshear | replica<r>/angle<a>
    attempt       INTEGER NOT NULL,             -- 1, 2, … per track
    submission    TEXT NOT NULL,                -- the sbatch call (its --comment), e.g. 1-preshear
    array_job_id  TEXT,                         -- Slurm's array job id (NULL while submitting)
    array_task_id INTEGER NOT NULL,             -- the replica
    state         TEXT NOT NULL CHECK (state IN
                    ('submitting', 'pending', 'running', 'completed', 'failed', 'lost',
                     'cancelled', 'superseded')),
    reason        TEXT,                         -- Slurm's pending reason, or why it ended
    node          TEXT,                         -- where it ran
    submitted_at  INTEGER NOT NULL,             -- Unix milliseconds
    started_at    INTEGER,
    ended_at      INTEGER,
    PRIMARY KEY (job_id, track, attempt)
);

CREATE INDEX slurm_tasks_submission ON slurm_tasks (job_id, submission);
