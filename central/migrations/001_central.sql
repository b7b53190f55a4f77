-- tiltbench lab database, schema version 1: the stations' records, one row
-- per station and local key. Every table is a station's table of the same
-- name (db/migrations, schema 7) with the same columns (INTEGER is BIGINT,
-- REAL is DOUBLE PRECISION) and `station` first: the station's name, part
-- of every key, so run 12 of bench-a and run 12 of bench-b are two runs.
-- Devices and lots are the stations' rows too; lab-wide, a device is its
-- serial and a lot its name (the indexes below serve those).
--
-- No foreign keys: each station's records are checked where they are made
-- (its SQLite), and a batch arrives parents first.
CREATE TABLE station_databases (
  station       TEXT PRIMARY KEY,
  database_id   TEXT NOT NULL,   -- the station's SQLite file (replication.database_id)
  first_seen_utc TEXT NOT NULL
);
CREATE TABLE stations (
  station TEXT NOT NULL, id BIGINT NOT NULL,
  name TEXT NOT NULL, created_utc TEXT NOT NULL,
  PRIMARY KEY (station, id)
);
CREATE TABLE fixtures (
  station TEXT NOT NULL, id BIGINT NOT NULL,
  station_id BIGINT NOT NULL, name TEXT NOT NULL,
  zero_offset_deg DOUBLE PRECISION, zero_offset_uncertainty_deg DOUBLE PRECISION, zero_offset_utc TEXT,
  PRIMARY KEY (station, id)
);
CREATE TABLE lots (
  station TEXT NOT NULL, id BIGINT NOT NULL,
  name TEXT NOT NULL, part_number TEXT NOT NULL, created_utc TEXT NOT NULL,
  PRIMARY KEY (station, id)
);
CREATE INDEX lots_name ON lots(name);
CREATE TABLE devices (
  station TEXT NOT NULL, id BIGINT NOT NULL,
  serial TEXT NOT NULL, part_number TEXT NOT NULL, notes TEXT NOT NULL, created_utc TEXT NOT NULL,
  PRIMARY KEY (station, id)
);
CREATE INDEX devices_serial ON devices(serial);
CREATE TABLE runs (
  station TEXT NOT NULL, id BIGINT NOT NULL,
  station_id BIGINT NOT NULL, fixture_id BIGINT, operator TEXT NOT NULL, profile TEXT NOT NULL,
  config_json TEXT NOT NULL, config_hash TEXT NOT NULL, software_version TEXT NOT NULL, started_utc TEXT NOT NULL,
  points_planned BIGINT, lot_id BIGINT, part_number TEXT NOT NULL, judged BIGINT NOT NULL, git_commit TEXT NOT NULL,
  inclinometer_model TEXT NOT NULL, inclinometer_serial TEXT NOT NULL, inclinometer_calibration_due TEXT NOT NULL,
  fixture_model TEXT NOT NULL, fixture_serial TEXT NOT NULL, fixture_calibration_due TEXT NOT NULL,
  calibration_override TEXT NOT NULL,
  PRIMARY KEY (station, id)
);
CREATE INDEX runs_lot ON runs(station, lot_id);
CREATE INDEX runs_started ON runs(started_utc);
CREATE INDEX runs_part ON runs(part_number);
CREATE TABLE sweeps (
  station TEXT NOT NULL, id BIGINT NOT NULL,
  run_id BIGINT NOT NULL, device_id BIGINT NOT NULL, channel TEXT NOT NULL, orientation_deg BIGINT NOT NULL,
  status TEXT NOT NULL, reason TEXT NOT NULL, started_utc TEXT NOT NULL, finished_utc TEXT, partner_sweep_id BIGINT,
  PRIMARY KEY (station, id)
);
CREATE INDEX sweeps_run ON sweeps(station, run_id);
CREATE INDEX sweeps_device ON sweeps(station, device_id);
CREATE TABLE points (
  station TEXT NOT NULL, sweep_id BIGINT NOT NULL, seq BIGINT NOT NULL,
  target_deg DOUBLE PRECISION NOT NULL, angle_deg DOUBLE PRECISION NOT NULL, angle_std_deg DOUBLE PRECISION NOT NULL,
  output_v DOUBLE PRECISION NOT NULL, output_std_v DOUBLE PRECISION NOT NULL, samples BIGINT NOT NULL, time_utc TEXT NOT NULL,
  PRIMARY KEY (station, sweep_id, seq)
);
CREATE TABLE fixture_offsets (
  station TEXT NOT NULL, id BIGINT NOT NULL,
  fixture_id BIGINT NOT NULL, offset_deg DOUBLE PRECISION NOT NULL, uncertainty_deg DOUBLE PRECISION NOT NULL,
  measured_utc TEXT NOT NULL, sweep_id BIGINT, partner_sweep_id BIGINT, run_id BIGINT, partner_run_id BIGINT,
  devices BIGINT, chi2 DOUBLE PRECISION, dof BIGINT, p_value DOUBLE PRECISION, consistent BIGINT,
  PRIMARY KEY (station, id)
);
CREATE TABLE estimates (
  station TEXT NOT NULL, sweep_id BIGINT NOT NULL, estimator TEXT NOT NULL,
  ok BIGINT NOT NULL, misalignment_deg DOUBLE PRECISION, uncertainty_deg DOUBLE PRECISION, result_json TEXT NOT NULL,
  offset_v DOUBLE PRECISION, sensitivity_v_per_g DOUBLE PRECISION, informative BIGINT, flags TEXT NOT NULL,
  fixture_offset_id BIGINT, fixture_offset_deg DOUBLE PRECISION,
  PRIMARY KEY (station, sweep_id, estimator)
);
CREATE INDEX estimates_estimator ON estimates(estimator, station, sweep_id);
CREATE TABLE verdicts (
  station TEXT NOT NULL, sweep_id BIGINT NOT NULL,
  pass BIGINT NOT NULL, limit_deg DOUBLE PRECISION NOT NULL, estimator TEXT NOT NULL, misalignment_deg DOUBLE PRECISION,
  decided_utc TEXT NOT NULL, reason TEXT NOT NULL, rule TEXT NOT NULL, expanded_uncertainty_deg DOUBLE PRECISION,
  PRIMARY KEY (station, sweep_id)
);
CREATE TABLE audit (
  station TEXT NOT NULL, id BIGINT NOT NULL,
  time_utc TEXT NOT NULL, client TEXT NOT NULL, action TEXT NOT NULL, run_id BIGINT, outcome TEXT NOT NULL,
  status BIGINT NOT NULL, reason TEXT NOT NULL, detail_json TEXT NOT NULL,
  PRIMARY KEY (station, id)
);
CREATE INDEX audit_time ON audit(time_utc);
CREATE TABLE campaigns (
  station TEXT NOT NULL, id BIGINT NOT NULL,
  station_id BIGINT NOT NULL, orientations TEXT NOT NULL, request_json TEXT NOT NULL, created_utc TEXT NOT NULL,
  PRIMARY KEY (station, id)
);
CREATE TABLE campaign_runs (
  station TEXT NOT NULL, campaign_id BIGINT NOT NULL, step BIGINT NOT NULL,
  run_id BIGINT NOT NULL,
  PRIMARY KEY (station, campaign_id, step)
);
CREATE TABLE campaign_ends (
  station TEXT NOT NULL, campaign_id BIGINT NOT NULL,
  state TEXT NOT NULL, reason TEXT NOT NULL, time_utc TEXT NOT NULL,
  PRIMARY KEY (station, campaign_id)
);
