-- tiltbench schema version 13: the events the station hands to the factory
-- (issue 33; publish/publisher.hpp sends them, docs/schema/ describes them).
--
-- An event is written by the same transaction that commits what it tells
-- of (the triggers below): a determination, a signature, a lot's release
-- (a lot signed "approved"), an issued certificate, a run's end (its last
-- running sweep ended). A fault (a run paused by a fault, or failed) is
-- written by the service when the engine says so (Store::add_fault_event).
-- Append-only, like the records: the message of an event is a function of
-- the records as they were at its commit, so a message composed again (a
-- retry, after a restart, for a second publisher) is the same bytes.
-- `signatures_upto`, `certificates_upto` and `determinations_upto` are the
-- newest signature, certificate and determination then (the records are
-- append-only: what was there then is what has an id up to them); a run's
-- end keeps its sweeps' statuses and points as they were in detail_json
-- (a sweep resumed later changes).
--
-- `delivery_id` is the event's one name for its receivers (the
-- X-Tiltbench-Delivery header, the MQTT message's "delivery_id"): random,
-- made once with the row, never made again for it and never for another
-- event (a database restored from a backup numbers its new events again
-- from the backup's last seq, but they get new delivery ids).
CREATE TABLE events (
  seq               INTEGER PRIMARY KEY AUTOINCREMENT,  -- commit order: the order of delivery
  delivery_id       TEXT NOT NULL UNIQUE DEFAULT (lower(hex(randomblob(16)))),
  kind              TEXT NOT NULL CHECK (kind IN ('determination', 'signature', 'lot_release', 'certificate', 'run_end', 'fault')),
  subject_id        INTEGER NOT NULL,  -- the determination, signature (signature, lot_release), certificate, run (run_end, fault)
  detail_json       TEXT NOT NULL DEFAULT '{}',  -- a fault's state and reason; a run's end, its sweeps
  signatures_upto   INTEGER NOT NULL DEFAULT 0,
  certificates_upto INTEGER NOT NULL DEFAULT 0,
  determinations_upto INTEGER NOT NULL DEFAULT 0,
  occurred_utc      TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
);
CREATE TRIGGER events_append_only_u BEFORE UPDATE ON events
  BEGIN SELECT RAISE(ABORT, 'events are append-only: an event never changes'); END;
CREATE TRIGGER events_append_only_d BEFORE DELETE ON events
  BEGIN SELECT RAISE(ABORT, 'events are append-only: an event is never deleted'); END;

CREATE TRIGGER determinations_event AFTER INSERT ON determinations
  BEGIN INSERT INTO events(kind, subject_id, signatures_upto, certificates_upto)
        VALUES ('determination', NEW.id, (SELECT COALESCE(MAX(id), 0) FROM signatures), (SELECT COALESCE(MAX(id), 0) FROM certificates)); END;
CREATE TRIGGER signatures_event AFTER INSERT ON signatures
  BEGIN INSERT INTO events(kind, subject_id, signatures_upto, certificates_upto)
        VALUES ('signature', NEW.id, NEW.id, (SELECT COALESCE(MAX(id), 0) FROM certificates));
        INSERT INTO events(kind, subject_id, signatures_upto, certificates_upto, determinations_upto)
        SELECT 'lot_release', NEW.id, NEW.id, (SELECT COALESCE(MAX(id), 0) FROM certificates),
               (SELECT COALESCE(MAX(id), 0) FROM determinations)
        WHERE NEW.record_kind = 'lot' AND NEW.meaning = 'approved'; END;
CREATE TRIGGER certificates_event AFTER INSERT ON certificates
  BEGIN INSERT INTO events(kind, subject_id, signatures_upto, certificates_upto)
        VALUES ('certificate', NEW.id, (SELECT COALESCE(MAX(id), 0) FROM signatures), NEW.id); END;
CREATE TRIGGER sweeps_run_end_event AFTER UPDATE OF status ON sweeps
  WHEN OLD.status = 'running' AND NEW.status <> 'running'
       AND NOT EXISTS (SELECT 1 FROM sweeps WHERE run_id = NEW.run_id AND status = 'running')
  BEGIN INSERT INTO events(kind, subject_id, detail_json, signatures_upto, certificates_upto)
        VALUES ('run_end', NEW.run_id,
                (SELECT json_object('sweeps', json_group_array(json_object('id', s.id, 'status', s.status, 'reason', s.reason,
                                                                           'finished_utc', s.finished_utc,
                                                                           'points', (SELECT COUNT(*) FROM points p WHERE p.sweep_id = s.id))))
                 FROM (SELECT * FROM sweeps WHERE run_id = NEW.run_id ORDER BY id) s),
                (SELECT COALESCE(MAX(id), 0) FROM signatures), (SELECT COALESCE(MAX(id), 0) FROM certificates)); END;

-- Each publisher's place in the events (config "publish": a webhook's or the
-- MQTT broker's name): every event up to `delivered_seq` is acknowledged by
-- its receiver, not one it takes, or a dead letter. Moved only after the
-- receiver's acknowledgement. A publisher new to the station starts at 0:
-- every event kept.
CREATE TABLE publish_cursors (
  publisher     TEXT PRIMARY KEY,
  delivered_seq INTEGER NOT NULL DEFAULT 0,
  delivered     INTEGER NOT NULL DEFAULT 0,  -- events acknowledged, all time
  updated_utc   TEXT NOT NULL DEFAULT ''
);

-- An event its receiver answered and refused for longer than the
-- publisher's dead_letter_after_s: set aside so the ones after it go, kept
-- here until `tiltbench publish retry NAME` sends it again and the receiver
-- takes it (then the row goes). Never dropped.
CREATE TABLE dead_letters (
  publisher   TEXT NOT NULL,
  seq         INTEGER NOT NULL REFERENCES events(seq),
  attempts    INTEGER NOT NULL,
  last_error  TEXT NOT NULL,
  parked_utc  TEXT NOT NULL,
  retry       INTEGER NOT NULL DEFAULT 0 CHECK (retry IN (0, 1)),  -- asked to be sent again
  PRIMARY KEY (publisher, seq)
);

