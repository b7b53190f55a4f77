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

-- Each device's latest completed sweep in each lot, lab-wide (a lot by
-- name, a device by serial, across the stations): kept by a trigger as
-- sweeps arrive or complete, as a station's lot_latest is (db/migrations/
-- 004_records.sql), so a lot's counts and a part's trend read one index
-- range instead of every sweep of the lot. Latest: started_utc, then
-- arrival (lab_id). A run's lot and a sweep's device arrive before the
-- sweep (the outbox sends parents first).
CREATE TABLE lab_lot_latest (
  lot TEXT NOT NULL, serial TEXT NOT NULL,
  station TEXT NOT NULL, sweep_id BIGINT NOT NULL, lab_id BIGINT NOT NULL, started_utc TEXT NOT NULL,
  PRIMARY KEY (lot, serial)
);
CREATE FUNCTION lab_lot_latest_note() RETURNS trigger LANGUAGE plpgsql AS $$
BEGIN
  INSERT INTO lab_lot_latest (lot, serial, station, sweep_id, lab_id, started_utc)
    SELECT l.name, d.serial, NEW.station, NEW.id, NEW.lab_id, NEW.started_utc
    FROM runs r JOIN lots l ON l.station = r.station AND l.id = r.lot_id
    JOIN devices d ON d.station = NEW.station AND d.id = NEW.device_id
    WHERE r.station = NEW.station AND r.id = NEW.run_id
  ON CONFLICT (lot, serial) DO UPDATE SET station = excluded.station, sweep_id = excluded.sweep_id,
    lab_id = excluded.lab_id, started_utc = excluded.started_utc
    WHERE excluded.started_utc > lab_lot_latest.started_utc
       OR (excluded.started_utc = lab_lot_latest.started_utc AND excluded.lab_id > lab_lot_latest.lab_id);
  RETURN NULL;
END
$$;
CREATE TRIGGER sweeps_lab_lot_latest AFTER INSERT OR UPDATE OF status ON sweeps
  FOR EACH ROW WHEN (NEW.status = 'completed') EXECUTE FUNCTION lab_lot_latest_note();
INSERT INTO lab_lot_latest (lot, serial, station, sweep_id, lab_id, started_utc)
  SELECT DISTINCT ON (l.name, d.serial) l.name, d.serial, s.station, s.id, s.lab_id, s.started_utc
  FROM sweeps s JOIN runs r ON r.station = s.station AND r.id = s.run_id
  JOIN lots l ON l.station = r.station AND l.id = r.lot_id
  JOIN devices d ON d.station = s.station AND d.id = s.device_id
  WHERE s.status = 'completed'
  ORDER BY l.name, d.serial, s.started_utc DESC, s.lab_id DESC;
