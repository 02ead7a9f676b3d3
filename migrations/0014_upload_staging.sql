-- Uploads staged in short transactions (issue 17, item 2): an upload's point blocks and the
-- file's bytes are written in several small transactions, each a few MB, so that other
-- writers interleave; one small final transaction then makes the upload visible.

-- An upload being written: its id (the `uploads` row it becomes) and the sequence numbers it
-- reserves. While this row exists, the point blocks of the job in seq_first..=seq_last are
-- not visible to any reader, and its `upload_parts` belong to no upload. The final
-- transaction inserts the `uploads` row and deletes this one; a failed or refused upload
-- deletes it with its blocks and parts at once, and `serve` deletes leftovers of a crash at
-- start (`Store::remove_staged_uploads`).
CREATE TABLE upload_staging (
    id         TEXT PRIMARY KEY,
    job_id     TEXT NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    seq_first  INTEGER NOT NULL,
    seq_last   INTEGER NOT NULL,
    created_at INTEGER NOT NULL                                 -- Unix ms
);

CREATE INDEX upload_staging_by_job ON upload_staging (job_id, seq_first);

-- The bytes of an upload's file in parts of a few MB (uploads.content is then empty): written
-- one part per transaction, read back in order of `part`.
CREATE TABLE upload_parts (
    upload_id TEXT NOT NULL,
    job_id    TEXT NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    part      INTEGER NOT NULL,
    data      BLOB NOT NULL,
    PRIMARY KEY (upload_id, part)
);

CREATE INDEX upload_parts_by_job ON upload_parts (job_id);
