-- A simulation's preshear as a series (η12 against preshear strain, η12_SS and the window
-- it is the mean of), stored when every replica's preshear is done: the dashboard draws it
-- and normalises the branches by its η12_SS before the job ends.
CREATE TABLE preshear_series (
    job_id     TEXT PRIMARY KEY REFERENCES jobs (id) ON DELETE CASCADE,
    series     TEXT NOT NULL,
    stored_at  INTEGER NOT NULL
);
