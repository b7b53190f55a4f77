-- tiltbench lab database, schema version 2: the lab's own ids for runs and
-- sweeps. A station's ids are its own (run 12 of bench-a, run 12 of bench-b);
-- the lab-wide read API (tiltbenchd --central) names each run and sweep by
-- its lab_id instead, given as it arrives, so `tiltbench sweep show 12
-- --url <lab>` means one sweep. Not a station column: the replicator never
-- writes it.
ALTER TABLE runs ADD COLUMN lab_id BIGSERIAL;
CREATE UNIQUE INDEX runs_lab_id ON runs(lab_id);
ALTER TABLE sweeps ADD COLUMN lab_id BIGSERIAL;
CREATE UNIQUE INDEX sweeps_lab_id ON sweeps(lab_id);
-- Lab-wide reads: a device's sweeps by serial, a lot's runs by name, the
-- runs list newest first.
CREATE INDEX devices_serial_station ON devices(serial, station, id);
CREATE INDEX runs_lab_order ON runs(started_utc DESC, lab_id DESC);
