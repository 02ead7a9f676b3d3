-- A scratch table for the write probe of /healthz (store::health): after a failed write
-- (a full disk), a row that needs fresh pages is written and deleted to see whether the
-- store accepts writes again. Always empty between probes.
CREATE TABLE store_probe (
    id     INTEGER PRIMARY KEY,
    filler BLOB NOT NULL
);
