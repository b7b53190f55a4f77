-- Central schema 10: each lot's summary, lab-wide (issue 34), kept by the
-- triggers below in the replicator's batch transaction, so the lots list
-- and a part's trend read a few rows a lot instead of every member. As the
-- station's (its schema 14): an index of the records, rebuilt from them at
-- any time (as here), checked by tests against a full recomputation.
--
-- One row per station's lot (lab_lot_station) and per station's lot and
-- judging (lab_lot_tally); a lot's figures are the sums over its stations.
-- A member (lab_lot_determination: each serial's latest determination in
-- the lot, on any station) that a newer one replaces leaves the sums and
-- the newer one joins them, both counted on the row of the station whose
-- determination made the change (the writer), so one station's batches
-- only ever lock its own rows: a row may go below zero, the sums over the
-- stations cannot. The values' sums are NUMERIC: exact, so what a member
-- added it subtracts, and equal values have a spread of exactly 0:
--   n = sum 1, S = sum x_i, Q = sum x_i^2,  mean = S/n,  sum (x_i - mean)^2 = Q - S^2/n.
CREATE TABLE lab_lot_station (
  station TEXT NOT NULL, lot_id BIGINT NOT NULL,
  lot TEXT NOT NULL, part_number TEXT NOT NULL, created_utc TEXT NOT NULL,
  first_run_utc TEXT, last_run_utc TEXT, first_sweep_utc TEXT, last_sweep_utc TEXT,
  sweeps BIGINT NOT NULL DEFAULT 0,
  devices BIGINT NOT NULL DEFAULT 0,           -- members this station's determinations added
  valued BIGINT NOT NULL DEFAULT 0,            -- decided members with a value
  sum_deg NUMERIC NOT NULL DEFAULT 0, sumsq_deg NUMERIC NOT NULL DEFAULT 0,
  PRIMARY KEY (station, lot_id)
);
CREATE INDEX lab_lot_station_lot ON lab_lot_station(lot);
CREATE INDEX lab_lot_station_part ON lab_lot_station(part_number);
CREATE TABLE lab_lot_tally (
  station TEXT NOT NULL, lot_id BIGINT NOT NULL, lot TEXT NOT NULL,
  estimator TEXT NOT NULL, quantity TEXT NOT NULL, limit_deg DOUBLE PRECISION NOT NULL,
  judged BIGINT NOT NULL DEFAULT 0, passed BIGINT NOT NULL DEFAULT 0,
  PRIMARY KEY (station, lot_id, estimator, quantity, limit_deg)
);
CREATE INDEX lab_lot_tally_lot ON lab_lot_tally(lot);

-- A member's part in the sums: +1 joining, -1 leaving (a decided one only).
CREATE FUNCTION lab_lot_count(p_station TEXT, p_lot_id BIGINT, p_lot TEXT, d determinations, sign INT)
RETURNS void LANGUAGE plpgsql AS $$
BEGIN
  IF d.state NOT IN ('pass', 'fail') THEN RETURN; END IF;
  INSERT INTO lab_lot_tally AS g (station, lot_id, lot, estimator, quantity, limit_deg, judged, passed)
    VALUES (p_station, p_lot_id, p_lot, d.estimator, d.quantity, COALESCE(d.limit_deg, 0), sign,
            CASE WHEN d.state = 'pass' THEN sign ELSE 0 END)
    ON CONFLICT (station, lot_id, estimator, quantity, limit_deg)
    DO UPDATE SET judged = g.judged + excluded.judged, passed = g.passed + excluded.passed;
  IF d.value_deg IS NOT NULL THEN
    UPDATE lab_lot_station SET valued = valued + sign, sum_deg = sum_deg + sign * d.value_deg::numeric,
                               sumsq_deg = sumsq_deg + sign * d.value_deg::numeric * d.value_deg::numeric
      WHERE station = p_station AND lot_id = p_lot_id;
  END IF;
END
$$;
-- A lot's member came or changed (lab_lot_determination, schema 4).
CREATE FUNCTION lab_lot_member_note() RETURNS trigger LANGUAGE plpgsql AS $$
DECLARE
  n determinations;
  o determinations;
BEGIN
  SELECT * INTO n FROM determinations WHERE station = NEW.station AND id = NEW.determination_id;
  IF TG_OP = 'UPDATE' THEN
    SELECT * INTO o FROM determinations WHERE station = OLD.station AND id = OLD.determination_id;
    PERFORM lab_lot_count(NEW.station, n.lot_id, NEW.lot, o, -1);
  ELSE
    UPDATE lab_lot_station SET devices = devices + 1 WHERE station = NEW.station AND lot_id = n.lot_id;
  END IF;
  PERFORM lab_lot_count(NEW.station, n.lot_id, NEW.lot, n, 1);
  RETURN NULL;
END
$$;
CREATE TRIGGER lab_lot_determination_summary AFTER INSERT OR UPDATE ON lab_lot_determination
  FOR EACH ROW EXECUTE FUNCTION lab_lot_member_note();

-- Lots, runs and sweeps, a batch at a time (a replay's rows that were there
-- already are not in the new rows: ON CONFLICT skipped or updated them).
CREATE FUNCTION lab_lot_lots_note() RETURNS trigger LANGUAGE plpgsql AS $$
BEGIN
  INSERT INTO lab_lot_station (station, lot_id, lot, part_number, created_utc)
    SELECT station, id, name, part_number, created_utc FROM new_lots;
  RETURN NULL;
END
$$;
CREATE TRIGGER lots_lab_lot_summary AFTER INSERT ON lots REFERENCING NEW TABLE AS new_lots
  FOR EACH STATEMENT EXECUTE FUNCTION lab_lot_lots_note();
CREATE FUNCTION lab_lot_runs_note() RETURNS trigger LANGUAGE plpgsql AS $$
BEGIN
  UPDATE lab_lot_station m SET first_run_utc = LEAST(m.first_run_utc, x.first), last_run_utc = GREATEST(m.last_run_utc, x.last)
    FROM (SELECT station, lot_id, MIN(started_utc) AS first, MAX(started_utc) AS last FROM new_runs
          WHERE lot_id IS NOT NULL GROUP BY station, lot_id) x
    WHERE m.station = x.station AND m.lot_id = x.lot_id;
  RETURN NULL;
END
$$;
CREATE TRIGGER runs_lab_lot_summary AFTER INSERT ON runs REFERENCING NEW TABLE AS new_runs
  FOR EACH STATEMENT EXECUTE FUNCTION lab_lot_runs_note();
CREATE FUNCTION lab_lot_sweeps_note() RETURNS trigger LANGUAGE plpgsql AS $$
BEGIN
  UPDATE lab_lot_station m SET sweeps = m.sweeps + x.n, first_sweep_utc = LEAST(m.first_sweep_utc, x.first),
                               last_sweep_utc = GREATEST(m.last_sweep_utc, x.last)
    FROM (SELECT r.station, r.lot_id, COUNT(*) AS n, MIN(s.started_utc) AS first, MAX(s.started_utc) AS last
          FROM new_sweeps s JOIN runs r ON r.station = s.station AND r.id = s.run_id
          WHERE r.lot_id IS NOT NULL GROUP BY r.station, r.lot_id) x
    WHERE m.station = x.station AND m.lot_id = x.lot_id;
  RETURN NULL;
END
$$;
CREATE TRIGGER sweeps_lab_lot_summary AFTER INSERT ON sweeps REFERENCING NEW TABLE AS new_sweeps
  FOR EACH STATEMENT EXECUTE FUNCTION lab_lot_sweeps_note();

-- The rebuild from the records.
INSERT INTO lab_lot_station (station, lot_id, lot, part_number, created_utc, first_run_utc, last_run_utc,
                             first_sweep_utc, last_sweep_utc, sweeps)
  SELECT l.station, l.id, l.name, l.part_number, l.created_utc, r.first, r.last, s.first, s.last, COALESCE(s.n, 0)
  FROM lots l
  LEFT JOIN (SELECT station, lot_id, MIN(started_utc) AS first, MAX(started_utc) AS last FROM runs
             GROUP BY station, lot_id) r ON r.station = l.station AND r.lot_id = l.id
  LEFT JOIN (SELECT r.station, r.lot_id, COUNT(*) AS n, MIN(w.started_utc) AS first, MAX(w.started_utc) AS last
             FROM sweeps w JOIN runs r ON r.station = w.station AND r.id = w.run_id GROUP BY r.station, r.lot_id) s
    ON s.station = l.station AND s.lot_id = l.id;
UPDATE lab_lot_station m SET devices = x.n, valued = x.valued, sum_deg = x.s, sumsq_deg = x.q
  FROM (SELECT t.station, t.lot_id, COUNT(*) AS n,
               COUNT(t.value_deg) FILTER (WHERE t.state IN ('pass', 'fail')) AS valued,
               COALESCE(SUM(t.value_deg::numeric) FILTER (WHERE t.state IN ('pass', 'fail')), 0) AS s,
               COALESCE(SUM(t.value_deg::numeric * t.value_deg::numeric) FILTER (WHERE t.state IN ('pass', 'fail')), 0) AS q
        FROM lab_lot_determination ld JOIN determinations t ON t.station = ld.station AND t.id = ld.determination_id
        GROUP BY t.station, t.lot_id) x
  WHERE m.station = x.station AND m.lot_id = x.lot_id;
INSERT INTO lab_lot_tally (station, lot_id, lot, estimator, quantity, limit_deg, judged, passed)
  SELECT t.station, t.lot_id, MIN(ld.lot), t.estimator, t.quantity, COALESCE(t.limit_deg, 0), COUNT(*),
         COUNT(*) FILTER (WHERE t.state = 'pass')
  FROM lab_lot_determination ld JOIN determinations t ON t.station = ld.station AND t.id = ld.determination_id
  WHERE t.state IN ('pass', 'fail') GROUP BY t.station, t.lot_id, t.estimator, t.quantity, COALESCE(t.limit_deg, 0);
