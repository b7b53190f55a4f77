-- tiltbench lab database, schema version 5: the audit log read lab-wide.
-- Each entry gets a lab id as it arrives (as runs and sweeps did in schema
-- 2), the cursor of GET /api/v1/audit on the lab's service: newest first,
-- one number across the stations. Not a station column: the replicator
-- never writes it.
ALTER TABLE audit ADD COLUMN lab_id BIGSERIAL;
CREATE UNIQUE INDEX audit_lab_id ON audit(lab_id);
-- An entry's run by its station id (the lab's filter ?run= names the lab id).
CREATE INDEX audit_run ON audit(station, run_id);
