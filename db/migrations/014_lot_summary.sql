-- tiltbench schema version 14: each lot's summary (issue 34), kept by the
-- triggers below in the transaction that commits what changes it, so the
-- lots list and a part's trend read one row a lot instead of every member.
-- Not a record: an index of the records, rebuilt from them at any time (as
-- here), and tests check it against a full recomputation (the members'
-- determinations as lot_statistics reads them).
--
-- A lot's members are its devices' latest determinations in it (the highest
-- id: lot_members). A new determination of a device replaces its member:
-- the old one leaves the tallies, the new one joins them.
--   lot_summary: one row a lot: its runs' and sweeps' first and last start,
--     its sweeps, its members, and the moments of the decided members'
--     values about a reference value ref:
--       S = sum (x_i - ref),  Q = sum (x_i - ref)^2,
--       mean = ref + S/n,     ss = sum (x_i - mean)^2 = Q - S^2/n.
--     A new member adds its value (ref: the lot's first value, so equal
--     values give S = Q = 0 exactly). A member replaced makes them again
--     from the lot's members, in two passes (ref = the mean, S = 0, Q = ss):
--     in REAL, subtracting what it added leaves rounding, whose square root
--     reads as a spread of 1e-9 deg where the values are equal. (The lab's
--     sums are NUMERIC: exact, and kept running through replacements.)
--   lot_tally: the decided members (pass or fail) counted by the estimator
--     that judged them, the quantity, and the limit (none as 0): the judging
--     estimator, the one limit and the quantity are the most common ones.
CREATE TABLE lot_summary (
  lot_id          INTEGER PRIMARY KEY REFERENCES lots(id),
  first_run_utc   TEXT,  -- none before its first run
  last_run_utc    TEXT,
  first_sweep_utc TEXT,
  last_sweep_utc  TEXT,
  sweeps          INTEGER NOT NULL DEFAULT 0,
  devices         INTEGER NOT NULL DEFAULT 0,
  valued          INTEGER NOT NULL DEFAULT 0,  -- decided members with a value
  ref_deg         REAL,
  sum_dev         REAL NOT NULL DEFAULT 0,     -- S
  sumsq_dev       REAL NOT NULL DEFAULT 0,     -- Q
  stale           INTEGER NOT NULL DEFAULT 0   -- inside the trigger: a valued member is being replaced
);
CREATE TABLE lot_members (
  lot_id           INTEGER NOT NULL REFERENCES lots(id),
  device_id        INTEGER NOT NULL REFERENCES devices(id),
  determination_id INTEGER NOT NULL REFERENCES determinations(id),
  PRIMARY KEY (lot_id, device_id)
) WITHOUT ROWID;
CREATE TABLE lot_tally (
  lot_id    INTEGER NOT NULL REFERENCES lots(id),
  estimator TEXT NOT NULL,
  quantity  TEXT NOT NULL,
  limit_deg REAL NOT NULL,
  judged    INTEGER NOT NULL DEFAULT 0,
  passed    INTEGER NOT NULL DEFAULT 0,
  PRIMARY KEY (lot_id, estimator, quantity, limit_deg)
) WITHOUT ROWID;

-- The rebuild from the records.
INSERT INTO lot_members(lot_id, device_id, determination_id)
  SELECT lot_id, device_id, MAX(id) FROM determinations GROUP BY lot_id, device_id;
INSERT INTO lot_summary(lot_id, first_run_utc, last_run_utc, first_sweep_utc, last_sweep_utc, sweeps, devices)
  SELECT l.id, (SELECT MIN(r.started_utc) FROM runs r WHERE r.lot_id = l.id),
         (SELECT MAX(r.started_utc) FROM runs r WHERE r.lot_id = l.id),
         (SELECT MIN(s.started_utc) FROM runs r JOIN sweeps s ON s.run_id = r.id WHERE r.lot_id = l.id),
         (SELECT MAX(s.started_utc) FROM runs r JOIN sweeps s ON s.run_id = r.id WHERE r.lot_id = l.id),
         (SELECT COUNT(*) FROM runs r JOIN sweeps s ON s.run_id = r.id WHERE r.lot_id = l.id),
         (SELECT COUNT(*) FROM lot_members m WHERE m.lot_id = l.id)
  FROM lots l;
UPDATE lot_summary SET ref_deg = (
    SELECT AVG(t.value_deg) FROM lot_members m JOIN determinations t ON t.id = m.determination_id
    WHERE m.lot_id = lot_summary.lot_id AND t.state IN ('pass', 'fail') AND t.value_deg IS NOT NULL)
  WHERE true;
UPDATE lot_summary SET
  valued = (SELECT COUNT(*) FROM lot_members m JOIN determinations t ON t.id = m.determination_id
            WHERE m.lot_id = lot_summary.lot_id AND t.state IN ('pass', 'fail') AND t.value_deg IS NOT NULL),
  sum_dev = 0,
  sumsq_dev = COALESCE((SELECT SUM((t.value_deg - lot_summary.ref_deg) * (t.value_deg - lot_summary.ref_deg))
            FROM lot_members m JOIN determinations t ON t.id = m.determination_id WHERE m.lot_id = lot_summary.lot_id
            AND t.state IN ('pass', 'fail') AND t.value_deg IS NOT NULL), 0),
  stale = 0
  WHERE true;
INSERT INTO lot_tally(lot_id, estimator, quantity, limit_deg, judged, passed)
  SELECT m.lot_id, t.estimator, t.quantity, COALESCE(t.limit_deg, 0), COUNT(*), SUM(t.state = 'pass')
  FROM lot_members m JOIN determinations t ON t.id = m.determination_id WHERE t.state IN ('pass', 'fail')
  GROUP BY m.lot_id, t.estimator, t.quantity, COALESCE(t.limit_deg, 0);

-- Kept: a lot, a run, a sweep (runs and sweeps are append-only; a run's lot
-- and a sweep's start never change).
CREATE TRIGGER lots_summary AFTER INSERT ON lots
BEGIN
  INSERT INTO lot_summary(lot_id) VALUES (NEW.id);
END;
CREATE TRIGGER runs_lot_summary AFTER INSERT ON runs WHEN NEW.lot_id IS NOT NULL
BEGIN
  UPDATE lot_summary SET first_run_utc = COALESCE(min(first_run_utc, NEW.started_utc), NEW.started_utc),
                         last_run_utc = COALESCE(max(last_run_utc, NEW.started_utc), NEW.started_utc)
  WHERE lot_id = NEW.lot_id;
END;
CREATE TRIGGER sweeps_lot_summary AFTER INSERT ON sweeps
BEGIN
  UPDATE lot_summary SET sweeps = sweeps + 1,
                         first_sweep_utc = COALESCE(min(first_sweep_utc, NEW.started_utc), NEW.started_utc),
                         last_sweep_utc = COALESCE(max(last_sweep_utc, NEW.started_utc), NEW.started_utc)
  WHERE lot_id = (SELECT lot_id FROM runs WHERE id = NEW.run_id);
END;
-- A determination: the device's member before it (if decided) leaves the
-- tallies and it joins them; its value is added to the lot's moments, or
-- they are made again when it replaces a member that had a value. A determination older than the member (none is:
-- ids grow) would change nothing.
CREATE TRIGGER determinations_lot_summary AFTER INSERT ON determinations
  WHEN NOT EXISTS (SELECT 1 FROM lot_members WHERE lot_id = NEW.lot_id AND device_id = NEW.device_id
                   AND determination_id > NEW.id)
BEGIN
  UPDATE lot_tally SET judged = judged - 1, passed = passed - (o.state = 'pass')
  FROM (SELECT t.* FROM lot_members m JOIN determinations t ON t.id = m.determination_id
        WHERE m.lot_id = NEW.lot_id AND m.device_id = NEW.device_id AND t.state IN ('pass', 'fail')) AS o
  WHERE lot_tally.lot_id = NEW.lot_id AND lot_tally.estimator = o.estimator AND lot_tally.quantity = o.quantity
    AND lot_tally.limit_deg = COALESCE(o.limit_deg, 0);
  UPDATE lot_summary SET stale = 1
  WHERE lot_id = NEW.lot_id AND EXISTS (SELECT 1 FROM lot_members m JOIN determinations t ON t.id = m.determination_id
        WHERE m.lot_id = NEW.lot_id AND m.device_id = NEW.device_id AND t.state IN ('pass', 'fail') AND t.value_deg IS NOT NULL);
  UPDATE lot_summary SET devices = devices + 1
  WHERE lot_id = NEW.lot_id AND NOT EXISTS (SELECT 1 FROM lot_members WHERE lot_id = NEW.lot_id AND device_id = NEW.device_id);
  INSERT INTO lot_members(lot_id, device_id, determination_id) VALUES (NEW.lot_id, NEW.device_id, NEW.id)
    ON CONFLICT (lot_id, device_id) DO UPDATE SET determination_id = excluded.determination_id;
  INSERT INTO lot_tally(lot_id, estimator, quantity, limit_deg, judged, passed)
    SELECT NEW.lot_id, NEW.estimator, NEW.quantity, COALESCE(NEW.limit_deg, 0), 1, NEW.state = 'pass'
    WHERE NEW.state IN ('pass', 'fail')
    ON CONFLICT (lot_id, estimator, quantity, limit_deg) DO UPDATE SET judged = judged + 1, passed = passed + excluded.passed;
  UPDATE lot_summary SET valued = valued + 1, ref_deg = COALESCE(ref_deg, NEW.value_deg),
                         sum_dev = sum_dev + (NEW.value_deg - COALESCE(ref_deg, NEW.value_deg)),
                         sumsq_dev = sumsq_dev + (NEW.value_deg - COALESCE(ref_deg, NEW.value_deg))
                                               * (NEW.value_deg - COALESCE(ref_deg, NEW.value_deg))
  WHERE lot_id = NEW.lot_id AND stale = 0 AND NEW.state IN ('pass', 'fail') AND NEW.value_deg IS NOT NULL;
  UPDATE lot_summary SET ref_deg = (
      SELECT AVG(t.value_deg) FROM lot_members m JOIN determinations t ON t.id = m.determination_id
      WHERE m.lot_id = lot_summary.lot_id AND t.state IN ('pass', 'fail') AND t.value_deg IS NOT NULL)
    WHERE lot_id = NEW.lot_id AND stale = 1;
  UPDATE lot_summary SET
    valued = (SELECT COUNT(*) FROM lot_members m JOIN determinations t ON t.id = m.determination_id
              WHERE m.lot_id = lot_summary.lot_id AND t.state IN ('pass', 'fail') AND t.value_deg IS NOT NULL),
    sum_dev = 0,
    sumsq_dev = COALESCE((SELECT SUM((t.value_deg - lot_summary.ref_deg) * (t.value_deg - lot_summary.ref_deg))
              FROM lot_members m JOIN determinations t ON t.id = m.determination_id WHERE m.lot_id = lot_summary.lot_id
              AND t.state IN ('pass', 'fail') AND t.value_deg IS NOT NULL), 0),
    stale = 0
    WHERE lot_id = NEW.lot_id AND stale = 1;
END;
