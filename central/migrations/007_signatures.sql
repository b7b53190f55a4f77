-- tiltbench lab database, schema version 7: the stations' electronic
-- signatures (their schema 10), as they record them.
CREATE TABLE signatures (
  station TEXT NOT NULL, id BIGINT NOT NULL,
  record_kind TEXT NOT NULL, record_key TEXT NOT NULL, user_name TEXT NOT NULL, printed_name TEXT NOT NULL,
  role TEXT NOT NULL, meaning TEXT NOT NULL, comment TEXT NOT NULL, signed_utc TEXT NOT NULL, record_sha256 TEXT NOT NULL,
  PRIMARY KEY (station, id)
);
CREATE INDEX signatures_record ON signatures(record_kind, record_key, station);
