-- tiltbench schema version 12: issued certificates (issue 31; ISO/IEC 17025
-- 7.8.2 and 7.8.8).
--
-- A run names whom it measured for and how the items came in: the customer,
-- the date the items were received (YYYY-MM-DD, '' not given) and their
-- condition on receipt (7.8.2.1 e, f).
ALTER TABLE runs ADD COLUMN customer TEXT NOT NULL DEFAULT '';
ALTER TABLE runs ADD COLUMN received_date TEXT NOT NULL DEFAULT '';
ALTER TABLE runs ADD COLUMN item_condition TEXT NOT NULL DEFAULT '';

-- A certificate is issued once, for one determination, the first time it is
-- asked for (and approved, where the part requires it), and numbered then:
-- `number` is "<station>-C<id, six digits>", unique in the lab. Every later
-- rendering of it carries the same number and date of issue. A determination
-- that supersedes one whose certificate was issued gets an amended
-- certificate that names the one it replaces (7.8.8.2): `replaces`, the
-- device's latest earlier certificate in the same lot. Append-only.
CREATE TABLE certificates (
  id               INTEGER PRIMARY KEY,
  number           TEXT NOT NULL UNIQUE,
  determination_id INTEGER NOT NULL UNIQUE REFERENCES determinations(id),
  replaces         TEXT REFERENCES certificates(number),
  issued_utc       TEXT NOT NULL,
  issued_by        TEXT NOT NULL   -- the user whose request issued it
);
CREATE INDEX certificates_replaces ON certificates(replaces);
CREATE TRIGGER certificates_append_only_u BEFORE UPDATE ON certificates
  BEGIN SELECT RAISE(ABORT, 'certificates are append-only: an issued certificate never changes, an amended one replaces it'); END;
CREATE TRIGGER certificates_append_only_d BEFORE DELETE ON certificates
  BEGIN SELECT RAISE(ABORT, 'certificates are append-only: an issued certificate is never deleted'); END;
CREATE TRIGGER certificates_outbox AFTER INSERT ON certificates WHEN (SELECT enabled FROM replication)
  BEGIN INSERT INTO outbox(tbl, k1) VALUES ('certificates', NEW.id); END;
CREATE TRIGGER certificates_chain AFTER INSERT ON certificates
  BEGIN INSERT INTO chain_pending(tbl, k1, k2) VALUES ('certificates', NEW.id, NULL); END;

-- The room at each point (ISO/IEC 17025 7.8.3.1 a): the environment sensor's
-- reading taken with it (drivers.environment), NULL on a station without one.
ALTER TABLE points ADD COLUMN temperature_c REAL;
ALTER TABLE points ADD COLUMN humidity_pct REAL;
