-- tiltbench schema version 1: stations, fixtures, lots, devices, runs of
-- sweeps (several devices together on one fixture), points, estimates,
-- verdicts.
CREATE TABLE stations (
  id          INTEGER PRIMARY KEY,
  name        TEXT NOT NULL UNIQUE,
  created_utc TEXT NOT NULL
);
CREATE TABLE fixtures (
  id                          INTEGER PRIMARY KEY,
  station_id                  INTEGER NOT NULL REFERENCES stations(id),
  name                        TEXT NOT NULL,
  zero_offset_deg             REAL,
  zero_offset_uncertainty_deg REAL,
  zero_offset_utc             TEXT,
  UNIQUE (station_id, name)
);
CREATE TABLE lots (
  id          INTEGER PRIMARY KEY,
  name        TEXT NOT NULL UNIQUE,
  part_number TEXT NOT NULL,
  created_utc TEXT NOT NULL
);
CREATE TABLE devices (
  id          INTEGER PRIMARY KEY,
  serial      TEXT NOT NULL UNIQUE,
  lot_id      INTEGER REFERENCES lots(id),
  part_number TEXT NOT NULL,
  notes       TEXT NOT NULL DEFAULT '',
  created_utc TEXT NOT NULL
);
CREATE INDEX devices_lot ON devices(lot_id);
-- One run: the devices swept together, with the effective config.
CREATE TABLE runs (
  id               INTEGER PRIMARY KEY,
  station_id       INTEGER NOT NULL REFERENCES stations(id),
  fixture_id       INTEGER REFERENCES fixtures(id),
  operator         TEXT NOT NULL DEFAULT '',
  profile          TEXT NOT NULL DEFAULT '',
  config_json      TEXT NOT NULL,
  config_hash      TEXT NOT NULL,
  software_version TEXT NOT NULL,
  started_utc      TEXT NOT NULL
);
CREATE INDEX runs_station_started ON runs(station_id, started_utc);
CREATE TABLE sweeps (
  id               INTEGER PRIMARY KEY,
  run_id           INTEGER NOT NULL REFERENCES runs(id),
  device_id        INTEGER NOT NULL REFERENCES devices(id),
  channel          TEXT NOT NULL,
  orientation_deg  INTEGER NOT NULL DEFAULT 0 CHECK (orientation_deg IN (0, 90, 180, 270)),
  status           TEXT NOT NULL CHECK (status IN ('running', 'completed', 'aborted', 'failed', 'interrupted')),
  reason           TEXT NOT NULL DEFAULT '',
  started_utc      TEXT NOT NULL,
  finished_utc     TEXT,
  partner_sweep_id INTEGER REFERENCES sweeps(id)
);
CREATE INDEX sweeps_device_started ON sweeps(device_id, started_utc);
CREATE INDEX sweeps_run ON sweeps(run_id);
CREATE INDEX sweeps_status ON sweeps(status);
CREATE TABLE points (
  sweep_id      INTEGER NOT NULL REFERENCES sweeps(id),
  seq           INTEGER NOT NULL,
  target_deg    REAL NOT NULL,
  angle_deg     REAL NOT NULL,
  angle_std_deg REAL NOT NULL,
  output_v      REAL NOT NULL,
  output_std_v  REAL NOT NULL,
  samples       INTEGER NOT NULL,
  time_utc      TEXT NOT NULL,
  PRIMARY KEY (sweep_id, seq)
) WITHOUT ROWID;
CREATE TABLE estimates (
  sweep_id         INTEGER NOT NULL REFERENCES sweeps(id),
  estimator        TEXT NOT NULL,
  ok               INTEGER NOT NULL,
  misalignment_deg REAL,
  uncertainty_deg  REAL,
  result_json      TEXT NOT NULL,
  PRIMARY KEY (sweep_id, estimator)
) WITHOUT ROWID;
CREATE TABLE verdicts (
  sweep_id         INTEGER PRIMARY KEY REFERENCES sweeps(id),
  pass             INTEGER NOT NULL,
  limit_deg        REAL NOT NULL,
  estimator        TEXT NOT NULL,
  misalignment_deg REAL,
  decided_utc      TEXT NOT NULL
);
