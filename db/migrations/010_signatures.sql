-- tiltbench schema version 10: electronic signatures (issue 31; 21 CFR Part 11
-- 11.50, 11.70, 11.200).
--
-- An engineer signs a determination or a lot's release with their password
-- given again at signing, a meaning and an optional comment. The signature
-- keeps the printed name, the time (UTC), the meaning and the SHA-256 of the
-- signed record's canonical JSON (daemon/api/signing.hpp): the record as it
-- was signed. A record whose content no longer hashes so is shown with its
-- signature invalid. Append-only, like the records it signs.
ALTER TABLE users ADD COLUMN full_name TEXT NOT NULL DEFAULT '';  -- the printed name ('' : the user name)

CREATE TABLE signatures (
  id            INTEGER PRIMARY KEY,
  record_kind   TEXT NOT NULL CHECK (record_kind IN ('determination', 'lot')),
  record_key    TEXT NOT NULL,              -- the determination's id, or the lot's name
  user_name     TEXT NOT NULL,
  printed_name  TEXT NOT NULL,
  role          TEXT NOT NULL,              -- the signer's role when signing
  meaning       TEXT NOT NULL CHECK (meaning IN ('reviewed', 'approved', 'rejected')),
  comment       TEXT NOT NULL DEFAULT '',
  signed_utc    TEXT NOT NULL,
  record_sha256 TEXT NOT NULL
);
CREATE INDEX signatures_record ON signatures(record_kind, record_key, id);
CREATE TRIGGER signatures_append_only_u BEFORE UPDATE ON signatures
  BEGIN SELECT RAISE(ABORT, 'signatures are append-only: a signature never changes'); END;
CREATE TRIGGER signatures_append_only_d BEFORE DELETE ON signatures
  BEGIN SELECT RAISE(ABORT, 'signatures are append-only: a signature is never deleted'); END;
CREATE TRIGGER signatures_no_replace BEFORE INSERT ON signatures WHEN EXISTS (SELECT 1 FROM signatures WHERE id = NEW.id)
  BEGIN SELECT RAISE(ABORT, 'signatures are append-only: that signature exists already'); END;
CREATE TRIGGER signatures_outbox AFTER INSERT ON signatures WHEN (SELECT enabled FROM replication)
  BEGIN INSERT INTO outbox(tbl, k1) VALUES ('signatures', NEW.id); END;
