-- What a stored preshear state is the preshear of, shown by GET /api/v1/preshear-states
-- (issue 19, docs/shared-lab.md): φ, the preshear strain and the making job's seed (with
-- `replica`, the packing seed is seed + replica; NULL for a `dem.initial` file, whose
-- contents' sha-256 is in the key instead). NULL for states kept before this migration.

ALTER TABLE preshear_states ADD COLUMN phi REAL;
ALTER TABLE preshear_states ADD COLUMN preshear_strain REAL;
ALTER TABLE preshear_states ADD COLUMN seed INTEGER;
