-- Central schema 11: every determination of each lot's serials, lab-wide
-- (a lot by name, a device by serial), with the few columns a lot's
-- retests are read from (Lab::lot_members): kept by a trigger as
-- determinations arrive. A determination never changes once it arrived
-- (a review or a retest is a new one), and a replayed one is not inserted
-- again (ON CONFLICT DO NOTHING fires no AFTER INSERT trigger), so a row
-- here is each determination once. A lot's retests are then one index
-- range, not a join of its determinations with their lots, devices and
-- sweeps (bench_central, a 1,000-member lot of 3,000 determinations: 16 ms
-- joined, 2 ms here). Its device, lot and sweep arrive before it (the
-- outbox sends the tables in order, determinations last), as schema 4's
-- trigger has it.
CREATE TABLE lab_lot_every_determination (
  lab_id BIGINT PRIMARY KEY,
  lot TEXT NOT NULL, serial TEXT NOT NULL, decided_utc TEXT NOT NULL, state TEXT NOT NULL,
  sweep_lab_id BIGINT NOT NULL, station TEXT NOT NULL, sweep_id BIGINT NOT NULL, sweep_ids TEXT NOT NULL
);
CREATE INDEX lab_lot_every_determination_order ON lab_lot_every_determination (lot, serial, decided_utc DESC, lab_id DESC);
CREATE FUNCTION lab_lot_every_determination_note() RETURNS trigger LANGUAGE plpgsql AS $$
BEGIN
  INSERT INTO lab_lot_every_determination (lab_id, lot, serial, decided_utc, state, sweep_lab_id, station, sweep_id, sweep_ids)
    SELECT NEW.lab_id, l.name, d.serial, NEW.decided_utc, NEW.state, s.lab_id, NEW.station, NEW.sweep_id, NEW.sweep_ids
    FROM lots l JOIN devices d ON d.station = NEW.station AND d.id = NEW.device_id
    JOIN sweeps s ON s.station = NEW.station AND s.id = NEW.sweep_id
    WHERE l.station = NEW.station AND l.id = NEW.lot_id;
  RETURN NULL;
END
$$;
CREATE TRIGGER determinations_lab_lot_every AFTER INSERT ON determinations
  FOR EACH ROW EXECUTE FUNCTION lab_lot_every_determination_note();
INSERT INTO lab_lot_every_determination (lab_id, lot, serial, decided_utc, state, sweep_lab_id, station, sweep_id, sweep_ids)
  SELECT t.lab_id, l.name, d.serial, t.decided_utc, t.state, s.lab_id, t.station, t.sweep_id, t.sweep_ids
  FROM determinations t JOIN lots l ON l.station = t.station AND l.id = t.lot_id
  JOIN devices d ON d.station = t.station AND d.id = t.device_id
  JOIN sweeps s ON s.station = t.station AND s.id = t.sweep_id;
