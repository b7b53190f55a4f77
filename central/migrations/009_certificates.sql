-- tiltbench lab database, schema version 9: the stations' issued
-- certificates and their runs' customer and item receipt (their schema 12),
-- as they record them. A certificate's number is the station's, unique in
-- the lab (it names the station); determination_id is the station's own id.
ALTER TABLE runs ADD COLUMN customer TEXT NOT NULL DEFAULT '';
ALTER TABLE runs ADD COLUMN received_date TEXT NOT NULL DEFAULT '';
ALTER TABLE runs ADD COLUMN item_condition TEXT NOT NULL DEFAULT '';
CREATE TABLE certificates (
  station TEXT NOT NULL, id BIGINT NOT NULL,
  number TEXT NOT NULL, determination_id BIGINT NOT NULL, replaces TEXT, issued_utc TEXT NOT NULL, issued_by TEXT NOT NULL,
  PRIMARY KEY (station, id)
);
CREATE INDEX certificates_number ON certificates(number);
CREATE INDEX certificates_determination ON certificates(station, determination_id);
CREATE INDEX certificates_replaces ON certificates(replaces);
ALTER TABLE points ADD COLUMN temperature_c DOUBLE PRECISION;
ALTER TABLE points ADD COLUMN humidity_pct DOUBLE PRECISION;
