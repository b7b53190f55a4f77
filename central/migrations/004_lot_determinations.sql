-- Central schema 4: each device's latest determination in each lot,
-- lab-wide (a lot by name, a device by serial, across the stations), kept
-- by a trigger as determinations arrive: the lab's lots list and a part's
-- trend count members, yield and judged from it, as a station counts them
-- from its own determinations (db/src/queries.cpp). Latest: decided_utc,
-- then arrival (lab_id). A determination's device and lot arrive before it
-- (the outbox sends the tables in order, determinations last).
-- lab_lot_latest (schema 2, the latest completed sweep) stays for the
-- readers of sweeps.
CREATE TABLE lab_lot_determination (
  lot TEXT NOT NULL, serial TEXT NOT NULL,
  station TEXT NOT NULL, determination_id BIGINT NOT NULL, lab_id BIGINT NOT NULL, decided_utc TEXT NOT NULL,
  PRIMARY KEY (lot, serial)
);
CREATE FUNCTION lab_lot_determination_note() RETURNS trigger LANGUAGE plpgsql AS $$
BEGIN
  INSERT INTO lab_lot_determination (lot, serial, station, determination_id, lab_id, decided_utc)
    SELECT l.name, d.serial, NEW.station, NEW.id, NEW.lab_id, NEW.decided_utc
    FROM lots l JOIN devices d ON d.station = NEW.station AND d.id = NEW.device_id
    WHERE l.station = NEW.station AND l.id = NEW.lot_id
  ON CONFLICT (lot, serial) DO UPDATE SET station = excluded.station, determination_id = excluded.determination_id,
    lab_id = excluded.lab_id, decided_utc = excluded.decided_utc
    WHERE excluded.decided_utc > lab_lot_determination.decided_utc
       OR (excluded.decided_utc = lab_lot_determination.decided_utc AND excluded.lab_id > lab_lot_determination.lab_id);
  RETURN NULL;
END
$$;
CREATE TRIGGER determinations_lab_lot AFTER INSERT ON determinations
  FOR EACH ROW EXECUTE FUNCTION lab_lot_determination_note();
INSERT INTO lab_lot_determination (lot, serial, station, determination_id, lab_id, decided_utc)
  SELECT DISTINCT ON (l.name, d.serial) l.name, d.serial, t.station, t.id, t.lab_id, t.decided_utc
  FROM determinations t JOIN lots l ON l.station = t.station AND l.id = t.lot_id
  JOIN devices d ON d.station = t.station AND d.id = t.device_id
  ORDER BY l.name, d.serial, t.decided_utc DESC, t.lab_id DESC;
