-- tiltbench schema version 11: a tamper-evident trail (issue 31).
--
-- Every row of the records (the tables replicated to the lab, audit log
-- included) is a link of one hash chain, in the order written:
--   row_sha256  = SHA-256 of the row's canonical bytes: its first `columns`
--                 columns in schema order, each a type tag and its value
--                 (db/src/chain.cpp: n; i<decimal>; r<shortest exact>; t<len>:<bytes>; b<len>:<bytes>)
--   link_sha256 = SHA-256(previous link "\n" tbl "\n" k1 "\n" k2 "\n" row_sha256),
--                 the first one's previous link SHA-256("tiltbench chain " database_id).
-- A changed row (an update of a sweep's status) is a new link of the same
-- key; its latest link holds its present bytes. The triggers below name each
-- row written in chain_pending, in the transaction that writes it; the Store
-- seals the pending rows into the chain before that transaction commits.
-- `tiltbench db verify` walks the chain: the first link that does not follow,
-- the first row whose bytes no longer hash as chained, a row gone, or a row
-- in no link (written with the triggers off) is named, by table and key.
-- It proves the records unchanged since written, not who wrote them: with
-- the file a person may recompute the whole chain; the lab's copy of it
-- (replicated) is then the witness.
CREATE TABLE chain (
  seq         INTEGER PRIMARY KEY,
  tbl         TEXT NOT NULL,
  k1          INTEGER NOT NULL,
  k2,                                  -- the second key column, else NULL
  columns     INTEGER NOT NULL,        -- how many of the row's columns row_sha256 covers
  row_sha256  TEXT NOT NULL,
  link_sha256 TEXT NOT NULL
);
CREATE INDEX chain_row ON chain(tbl, k1, k2, seq);
CREATE TRIGGER chain_append_only_u BEFORE UPDATE ON chain
  BEGIN SELECT RAISE(ABORT, 'the chain is append-only: a link never changes'); END;
CREATE TRIGGER chain_append_only_d BEFORE DELETE ON chain
  BEGIN SELECT RAISE(ABORT, 'the chain is append-only: a link is never deleted'); END;
CREATE TRIGGER chain_outbox AFTER INSERT ON chain WHEN (SELECT enabled FROM replication)
  BEGIN INSERT INTO outbox(tbl, k1) VALUES ('chain', NEW.seq); END;
CREATE TABLE chain_pending (
  seq INTEGER PRIMARY KEY,
  tbl TEXT NOT NULL,
  k1  INTEGER NOT NULL,
  k2
);
CREATE TRIGGER stations_chain AFTER INSERT ON stations
  BEGIN INSERT INTO chain_pending(tbl, k1, k2) VALUES ('stations', NEW.id, NULL); END;
CREATE TRIGGER fixtures_chain AFTER INSERT ON fixtures
  BEGIN INSERT INTO chain_pending(tbl, k1, k2) VALUES ('fixtures', NEW.id, NULL); END;
CREATE TRIGGER fixtures_chain_u AFTER UPDATE ON fixtures
  BEGIN INSERT INTO chain_pending(tbl, k1, k2) VALUES ('fixtures', NEW.id, NULL); END;
CREATE TRIGGER lots_chain AFTER INSERT ON lots
  BEGIN INSERT INTO chain_pending(tbl, k1, k2) VALUES ('lots', NEW.id, NULL); END;
CREATE TRIGGER devices_chain AFTER INSERT ON devices
  BEGIN INSERT INTO chain_pending(tbl, k1, k2) VALUES ('devices', NEW.id, NULL); END;
CREATE TRIGGER devices_chain_u AFTER UPDATE ON devices
  BEGIN INSERT INTO chain_pending(tbl, k1, k2) VALUES ('devices', NEW.id, NULL); END;
CREATE TRIGGER runs_chain AFTER INSERT ON runs
  BEGIN INSERT INTO chain_pending(tbl, k1, k2) VALUES ('runs', NEW.id, NULL); END;
CREATE TRIGGER sweeps_chain AFTER INSERT ON sweeps
  BEGIN INSERT INTO chain_pending(tbl, k1, k2) VALUES ('sweeps', NEW.id, NULL); END;
CREATE TRIGGER sweeps_chain_u AFTER UPDATE ON sweeps
  BEGIN INSERT INTO chain_pending(tbl, k1, k2) VALUES ('sweeps', NEW.id, NULL); END;
CREATE TRIGGER points_chain AFTER INSERT ON points
  BEGIN INSERT INTO chain_pending(tbl, k1, k2) VALUES ('points', NEW.sweep_id, NEW.seq); END;
CREATE TRIGGER fixture_offsets_chain AFTER INSERT ON fixture_offsets
  BEGIN INSERT INTO chain_pending(tbl, k1, k2) VALUES ('fixture_offsets', NEW.id, NULL); END;
CREATE TRIGGER estimates_chain AFTER INSERT ON estimates
  BEGIN INSERT INTO chain_pending(tbl, k1, k2) VALUES ('estimates', NEW.sweep_id, NEW.estimator); END;
CREATE TRIGGER verdicts_chain AFTER INSERT ON verdicts
  BEGIN INSERT INTO chain_pending(tbl, k1, k2) VALUES ('verdicts', NEW.sweep_id, NULL); END;
CREATE TRIGGER audit_chain AFTER INSERT ON audit
  BEGIN INSERT INTO chain_pending(tbl, k1, k2) VALUES ('audit', NEW.id, NULL); END;
CREATE TRIGGER campaigns_chain AFTER INSERT ON campaigns
  BEGIN INSERT INTO chain_pending(tbl, k1, k2) VALUES ('campaigns', NEW.id, NULL); END;
CREATE TRIGGER campaign_runs_chain AFTER INSERT ON campaign_runs
  BEGIN INSERT INTO chain_pending(tbl, k1, k2) VALUES ('campaign_runs', NEW.campaign_id, NEW.step); END;
CREATE TRIGGER campaign_ends_chain AFTER INSERT ON campaign_ends
  BEGIN INSERT INTO chain_pending(tbl, k1, k2) VALUES ('campaign_ends', NEW.campaign_id, NULL); END;
CREATE TRIGGER determinations_chain AFTER INSERT ON determinations
  BEGIN INSERT INTO chain_pending(tbl, k1, k2) VALUES ('determinations', NEW.id, NULL); END;
CREATE TRIGGER signatures_chain AFTER INSERT ON signatures
  BEGIN INSERT INTO chain_pending(tbl, k1, k2) VALUES ('signatures', NEW.id, NULL); END;
-- The records written before version 11, chained in the order of their tables and keys.
INSERT INTO chain_pending(tbl, k1, k2) SELECT 'stations', id, NULL FROM stations ORDER BY id;
INSERT INTO chain_pending(tbl, k1, k2) SELECT 'fixtures', id, NULL FROM fixtures ORDER BY id;
INSERT INTO chain_pending(tbl, k1, k2) SELECT 'lots', id, NULL FROM lots ORDER BY id;
INSERT INTO chain_pending(tbl, k1, k2) SELECT 'devices', id, NULL FROM devices ORDER BY id;
INSERT INTO chain_pending(tbl, k1, k2) SELECT 'runs', id, NULL FROM runs ORDER BY id;
INSERT INTO chain_pending(tbl, k1, k2) SELECT 'sweeps', id, NULL FROM sweeps ORDER BY id;
INSERT INTO chain_pending(tbl, k1, k2) SELECT 'points', sweep_id, seq FROM points ORDER BY sweep_id, seq;
INSERT INTO chain_pending(tbl, k1, k2) SELECT 'fixture_offsets', id, NULL FROM fixture_offsets ORDER BY id;
INSERT INTO chain_pending(tbl, k1, k2) SELECT 'estimates', sweep_id, estimator FROM estimates ORDER BY sweep_id, estimator;
INSERT INTO chain_pending(tbl, k1, k2) SELECT 'verdicts', sweep_id, NULL FROM verdicts ORDER BY sweep_id;
INSERT INTO chain_pending(tbl, k1, k2) SELECT 'audit', id, NULL FROM audit ORDER BY id;
INSERT INTO chain_pending(tbl, k1, k2) SELECT 'campaigns', id, NULL FROM campaigns ORDER BY id;
INSERT INTO chain_pending(tbl, k1, k2) SELECT 'campaign_runs', campaign_id, step FROM campaign_runs ORDER BY campaign_id, step;
INSERT INTO chain_pending(tbl, k1, k2) SELECT 'campaign_ends', campaign_id, NULL FROM campaign_ends ORDER BY campaign_id;
INSERT INTO chain_pending(tbl, k1, k2) SELECT 'determinations', id, NULL FROM determinations ORDER BY id;
INSERT INTO chain_pending(tbl, k1, k2) SELECT 'signatures', id, NULL FROM signatures ORDER BY id;
