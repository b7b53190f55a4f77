-- tiltbench lab database, schema version 8: each station's hash chain (its
-- schema 11), as it records it: the lab's copy is the witness of the
-- station's records (tiltbench db verify --url walks it).
CREATE TABLE chain (
  station TEXT NOT NULL, seq BIGINT NOT NULL,
  tbl TEXT NOT NULL, k1 BIGINT NOT NULL, k2 TEXT, columns BIGINT NOT NULL, row_sha256 TEXT NOT NULL, link_sha256 TEXT NOT NULL,
  PRIMARY KEY (station, seq)
);
CREATE INDEX chain_row ON chain(station, tbl, k1, k2, seq);
