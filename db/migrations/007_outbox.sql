-- tiltbench schema version 7: the replication outbox (issue 17).
--
-- Every row committed to a replicated table enters the outbox in the same
-- transaction that commits it (the triggers below), and the replicator
-- (central/replicator.hpp) sends the outbox to the lab's PostgreSQL and
-- deletes what it sent only after PostgreSQL committed it. An entry names
-- its row by key (tbl, k1, k2), not by a copy: the rows are append-only, and
-- the two that change (a sweep's status, a fixture's current offset) are sent
-- as they are when sent, so an entry sent twice sends the same row twice and
-- PostgreSQL keeps it once.
--
-- Replication is off until a config names a lab database: then the store
-- queues every row already committed (a backfill) and the triggers queue the
-- rest; off again, the outbox is emptied. `target` is the database it was
-- turned on for: another one gets the whole history again.
--
-- `database_id` names this database file in the lab database: a second
-- station configured with a station name already taken is refused there,
-- not merged into the first one's records.
CREATE TABLE replication (
  id          INTEGER PRIMARY KEY CHECK (id = 1),
  enabled     INTEGER NOT NULL DEFAULT 0 CHECK (enabled IN (0, 1)),
  target      TEXT NOT NULL DEFAULT '',
  database_id TEXT NOT NULL
);
INSERT INTO replication(id, enabled, target, database_id) VALUES (1, 0, '', lower(hex(randomblob(16))));
CREATE TABLE outbox (
  seq      INTEGER PRIMARY KEY,
  tbl      TEXT NOT NULL,
  k1       INTEGER NOT NULL,
  k2,                          -- the second key column (points.seq, estimates.estimator, campaign_runs.step), else NULL
  queued_s REAL NOT NULL DEFAULT ((julianday('now') - 2440587.5) * 86400.0)  -- Unix time, for the lag's age
);
CREATE TRIGGER stations_outbox AFTER INSERT ON stations WHEN (SELECT enabled FROM replication)
  BEGIN INSERT INTO outbox(tbl, k1) VALUES ('stations', NEW.id); END;
CREATE TRIGGER fixtures_outbox AFTER INSERT ON fixtures WHEN (SELECT enabled FROM replication)
  BEGIN INSERT INTO outbox(tbl, k1) VALUES ('fixtures', NEW.id); END;
CREATE TRIGGER fixtures_outbox_u AFTER UPDATE ON fixtures WHEN (SELECT enabled FROM replication)
  BEGIN INSERT INTO outbox(tbl, k1) VALUES ('fixtures', NEW.id); END;
CREATE TRIGGER lots_outbox AFTER INSERT ON lots WHEN (SELECT enabled FROM replication)
  BEGIN INSERT INTO outbox(tbl, k1) VALUES ('lots', NEW.id); END;
CREATE TRIGGER devices_outbox AFTER INSERT ON devices WHEN (SELECT enabled FROM replication)
  BEGIN INSERT INTO outbox(tbl, k1) VALUES ('devices', NEW.id); END;
CREATE TRIGGER devices_outbox_u AFTER UPDATE ON devices WHEN (SELECT enabled FROM replication)
  BEGIN INSERT INTO outbox(tbl, k1) VALUES ('devices', NEW.id); END;
CREATE TRIGGER runs_outbox AFTER INSERT ON runs WHEN (SELECT enabled FROM replication)
  BEGIN INSERT INTO outbox(tbl, k1) VALUES ('runs', NEW.id); END;
CREATE TRIGGER sweeps_outbox AFTER INSERT ON sweeps WHEN (SELECT enabled FROM replication)
  BEGIN INSERT INTO outbox(tbl, k1) VALUES ('sweeps', NEW.id); END;
CREATE TRIGGER sweeps_outbox_u AFTER UPDATE ON sweeps WHEN (SELECT enabled FROM replication)
  BEGIN INSERT INTO outbox(tbl, k1) VALUES ('sweeps', NEW.id); END;
CREATE TRIGGER points_outbox AFTER INSERT ON points WHEN (SELECT enabled FROM replication)
  BEGIN INSERT INTO outbox(tbl, k1, k2) VALUES ('points', NEW.sweep_id, NEW.seq); END;
CREATE TRIGGER fixture_offsets_outbox AFTER INSERT ON fixture_offsets WHEN (SELECT enabled FROM replication)
  BEGIN INSERT INTO outbox(tbl, k1) VALUES ('fixture_offsets', NEW.id); END;
CREATE TRIGGER estimates_outbox AFTER INSERT ON estimates WHEN (SELECT enabled FROM replication)
  BEGIN INSERT INTO outbox(tbl, k1, k2) VALUES ('estimates', NEW.sweep_id, NEW.estimator); END;
CREATE TRIGGER verdicts_outbox AFTER INSERT ON verdicts WHEN (SELECT enabled FROM replication)
  BEGIN INSERT INTO outbox(tbl, k1) VALUES ('verdicts', NEW.sweep_id); END;
CREATE TRIGGER audit_outbox AFTER INSERT ON audit WHEN (SELECT enabled FROM replication)
  BEGIN INSERT INTO outbox(tbl, k1) VALUES ('audit', NEW.id); END;
CREATE TRIGGER campaigns_outbox AFTER INSERT ON campaigns WHEN (SELECT enabled FROM replication)
  BEGIN INSERT INTO outbox(tbl, k1) VALUES ('campaigns', NEW.id); END;
CREATE TRIGGER campaign_runs_outbox AFTER INSERT ON campaign_runs WHEN (SELECT enabled FROM replication)
  BEGIN INSERT INTO outbox(tbl, k1, k2) VALUES ('campaign_runs', NEW.campaign_id, NEW.step); END;
CREATE TRIGGER campaign_ends_outbox AFTER INSERT ON campaign_ends WHEN (SELECT enabled FROM replication)
  BEGIN INSERT INTO outbox(tbl, k1) VALUES ('campaign_ends', NEW.campaign_id); END;
