-- tiltbench lab database, schema version 6: the user who asked (audit) and
-- who started a run (runs), as the stations record them (their schema 9).
ALTER TABLE audit ADD COLUMN user_name TEXT NOT NULL DEFAULT '';
ALTER TABLE runs ADD COLUMN started_by TEXT NOT NULL DEFAULT '';
