-- A job that ends, however it ends (finished by its worker, cancelled while queued after a
-- crash, cancelled by the lease reaper, released while a cancel was pending), is never
-- resumed: its checkpoints go in the same statement. Before, only a worker's own finish
-- removed them, so a job cancelled by the reaper kept its checkpoints until it was deleted.

CREATE TRIGGER checkpoints_end_with_the_job
AFTER UPDATE OF status ON jobs
WHEN NEW.status IN ('succeeded', 'failed', 'cancelled')
BEGIN
    DELETE FROM checkpoints WHERE job_id = NEW.id;
END;

-- Checkpoints left behind by such jobs before this migration.
DELETE FROM checkpoints WHERE job_id IN
    (SELECT id FROM jobs WHERE status IN ('succeeded', 'failed', 'cancelled'));
