-- tiltbench schema version 2: the history of each fixture's zero offset from
-- reversal pairs (its latest stays on fixtures), so fixture drift shows, and
-- the index the lot statistics read.
CREATE TABLE fixture_offsets (
  id              INTEGER PRIMARY KEY,
  fixture_id      INTEGER NOT NULL REFERENCES fixtures(id),
  offset_deg      REAL NOT NULL,
  uncertainty_deg REAL NOT NULL,
  measured_utc    TEXT NOT NULL,
  sweep_id        INTEGER REFERENCES sweeps(id),
  partner_sweep_id INTEGER REFERENCES sweeps(id)
);
CREATE INDEX fixture_offsets_fixture ON fixture_offsets(fixture_id, measured_utc);
CREATE INDEX estimates_estimator ON estimates(estimator, sweep_id);
