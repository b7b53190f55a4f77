-- Central schema 3: the stations' determinations (station schema 8), the
-- unit of judgement: the lab's lots, part trends and exports read them.
-- One row per station and id, as the station has it; `lab_id` is the lab's
-- own number for each (given on arrival, never sent).
CREATE TABLE determinations (
  station TEXT NOT NULL, id BIGINT NOT NULL,
  device_id BIGINT NOT NULL, lot_id BIGINT NOT NULL, part_number TEXT NOT NULL,
  kind TEXT NOT NULL, state TEXT NOT NULL, reason TEXT NOT NULL, quantity TEXT NOT NULL,
  value_deg DOUBLE PRECISION, u_deg DOUBLE PRECISION, expanded_u_deg DOUBLE PRECISION, k DOUBLE PRECISION,
  limit_deg DOUBLE PRECISION, rule TEXT NOT NULL, false_accept_probability DOUBLE PRECISION,
  estimator TEXT NOT NULL, sweep_ids TEXT NOT NULL, sweep_id BIGINT NOT NULL, run_id BIGINT NOT NULL,
  supersedes BIGINT, detail_json TEXT NOT NULL, decided_utc TEXT NOT NULL,
  lab_id BIGSERIAL UNIQUE,
  PRIMARY KEY (station, id)
);
CREATE INDEX determinations_lot ON determinations(station, lot_id, device_id, id);
CREATE INDEX determinations_device ON determinations(station, device_id, id);
CREATE INDEX determinations_sweep ON determinations(station, sweep_id);
