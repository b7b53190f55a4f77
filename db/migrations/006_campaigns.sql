-- tiltbench schema version 6: campaigns, the runs of one set of devices at
-- several orientations (0/180 and 90/270 reversal pairs, the misalignment
-- vector from four), the operator remounting the devices between runs.
--
-- Append-only like the rest of the record: a campaign, each run it began
-- (campaign_runs, in step order), and at most one end (campaign_ends). Its
-- state is derived: ended → that end's state; else running while a service
-- runs it, interrupted when none does (resume continues it).
CREATE TABLE campaigns (
  id               INTEGER PRIMARY KEY,
  station_id       INTEGER NOT NULL REFERENCES stations(id),
  orientations     TEXT NOT NULL,   -- the orientations in sweep order, deg, space-separated: "0 90 180 270"
  request_json     TEXT NOT NULL,   -- devices, lot, part, profile, operator, verdict: what every run is started with
  created_utc      TEXT NOT NULL
);
CREATE TABLE campaign_runs (
  campaign_id      INTEGER NOT NULL REFERENCES campaigns(id),
  step             INTEGER NOT NULL CHECK (step >= 0),  -- index into orientations
  run_id           INTEGER NOT NULL UNIQUE REFERENCES runs(id),
  PRIMARY KEY (campaign_id, step)
);
CREATE TABLE campaign_ends (
  campaign_id      INTEGER PRIMARY KEY REFERENCES campaigns(id),
  state            TEXT NOT NULL CHECK (state IN ('completed', 'aborted', 'failed')),
  reason           TEXT NOT NULL DEFAULT '',
  time_utc         TEXT NOT NULL
);
CREATE TRIGGER campaigns_append_only_u BEFORE UPDATE ON campaigns
  BEGIN SELECT RAISE(ABORT, 'campaigns are append-only'); END;
CREATE TRIGGER campaigns_append_only_d BEFORE DELETE ON campaigns
  BEGIN SELECT RAISE(ABORT, 'campaigns are append-only'); END;
CREATE TRIGGER campaign_runs_append_only_u BEFORE UPDATE ON campaign_runs
  BEGIN SELECT RAISE(ABORT, 'a campaign''s runs are append-only'); END;
CREATE TRIGGER campaign_runs_append_only_d BEFORE DELETE ON campaign_runs
  BEGIN SELECT RAISE(ABORT, 'a campaign''s runs are append-only'); END;
CREATE TRIGGER campaign_ends_append_only_u BEFORE UPDATE ON campaign_ends
  BEGIN SELECT RAISE(ABORT, 'a campaign ends once'); END;
CREATE TRIGGER campaign_ends_append_only_d BEFORE DELETE ON campaign_ends
  BEGIN SELECT RAISE(ABORT, 'a campaign ends once'); END;
