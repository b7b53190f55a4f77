-- tiltbench schema version 8: determinations (issue 27), the unit of judgement.
--
-- A device's verdict belongs to a determination: the measurement plan that
-- produced it (a single sweep, a reversal pair, a two-axis campaign), the
-- sweeps it used, the quantity judged with its standard uncertainty u, its
-- expanded U and coverage factor k, the decision rule, and a state:
--   pass, fail     decided by the rule against the part's limit;
--   no_verdict     the data cannot decide (an inconsistent pair, a value
--                  within U of a guarded limit, swept without a verdict):
--                  `reason` says what to do;
--   pending        waiting for the rest of its plan (a partner, a campaign's
--                  other orientations);
--   review         an engineer must look (a retest far from the device's
--                  history); POST /api/v1/determinations/{id}/review answers.
-- Sweeps are its evidence. Append-only: a later determination supersedes an
-- earlier one of the same device in the same lot (`supersedes`), never edits
-- it. A lot's member is each device's latest determination in the lot (the
-- highest id); its earlier decided ones are its retests.
CREATE TABLE determinations (
  id                       INTEGER PRIMARY KEY,
  device_id                INTEGER NOT NULL REFERENCES devices(id),
  lot_id                   INTEGER NOT NULL REFERENCES lots(id),
  part_number              TEXT NOT NULL,
  kind                     TEXT NOT NULL CHECK (kind IN ('single', 'reversal', 'two_axis')),
  state                    TEXT NOT NULL CHECK (state IN ('pass', 'fail', 'no_verdict', 'pending', 'review')),
  reason                   TEXT NOT NULL DEFAULT '',
  -- E: the misalignment in the tilt plane at 0 deg (E_x); E_y: across it;
  -- magnitude: sqrt(E_x^2 + E_y^2); max_component: the larger |E_x|, |E_y|.
  quantity                 TEXT NOT NULL CHECK (quantity IN ('E', 'E_y', 'magnitude', 'max_component')),
  value_deg                REAL,
  u_deg                    REAL,
  expanded_u_deg           REAL,
  k                        REAL,
  limit_deg                REAL,
  rule                     TEXT NOT NULL CHECK (rule IN ('simple', 'guard_band', 'none')),
  -- P(|true value| > limit | value, u) under a normal model, for a pass.
  false_accept_probability REAL,
  estimator                TEXT NOT NULL DEFAULT '',   -- whose estimates it used (sine_fit, reversal of sine_fit, ...)
  sweep_ids                TEXT NOT NULL,              -- its sweeps, space-separated, in the order swept
  sweep_id                 INTEGER NOT NULL REFERENCES sweeps(id),  -- the sweep holding the judged estimate
  run_id                   INTEGER NOT NULL REFERENCES runs(id),    -- the run whose analysis made it
  supersedes               INTEGER REFERENCES determinations(id),
  detail_json              TEXT NOT NULL DEFAULT '{}', -- components, suspects, the review's answer
  decided_utc              TEXT NOT NULL
);
CREATE INDEX determinations_lot ON determinations(lot_id, device_id, id);
CREATE INDEX determinations_device ON determinations(device_id, id);
CREATE INDEX determinations_run ON determinations(run_id);

CREATE TRIGGER determinations_append_only_u BEFORE UPDATE ON determinations
  BEGIN SELECT RAISE(ABORT, 'determinations are append-only: a new one supersedes, none changes'); END;
CREATE TRIGGER determinations_append_only_d BEFORE DELETE ON determinations
  BEGIN SELECT RAISE(ABORT, 'determinations are append-only: a determination is never deleted'); END;
CREATE TRIGGER determinations_no_replace BEFORE INSERT ON determinations
  WHEN EXISTS (SELECT 1 FROM determinations WHERE id = NEW.id)
  BEGIN SELECT RAISE(ABORT, 'determinations are append-only: that determination exists already'); END;
CREATE TRIGGER determinations_outbox AFTER INSERT ON determinations WHEN (SELECT enabled FROM replication)
  BEGIN INSERT INTO outbox(tbl, k1) VALUES ('determinations', NEW.id); END;

-- The records made before version 8 restate their sweeps' verdicts as they
-- were: one determination per completed sweep of a lot that is not the first
-- half of a pair, in the order swept. A sweep of a campaign was judged on
-- its own, not on the campaign's plan: it is put to review, never restated
-- as a pass.
INSERT INTO determinations(device_id, lot_id, part_number, kind, state, reason, quantity, value_deg, u_deg,
                           expanded_u_deg, limit_deg, rule, estimator, sweep_ids, sweep_id, run_id, supersedes,
                           detail_json, decided_utc)
  SELECT s.device_id, r.lot_id, r.part_number,
         CASE WHEN s.partner_sweep_id IS NULL THEN 'single' ELSE 'reversal' END,
         CASE WHEN cr.run_id IS NOT NULL THEN 'review'
              WHEN v.sweep_id IS NULL OR v.misalignment_deg IS NULL THEN 'no_verdict'
              WHEN v.pass THEN 'pass' ELSE 'fail' END,
         CASE WHEN cr.run_id IS NOT NULL THEN 'judged before schema 8 on one sweep of campaign ' || cr.campaign_id ||
                   ' (at ' || s.orientation_deg || ' deg), not on the campaign''s plan: review it or sweep the campaign again'
              WHEN v.sweep_id IS NULL THEN 'swept without a verdict'
              WHEN v.misalignment_deg IS NULL THEN CASE WHEN v.reason = '' THEN 'the judging estimate failed' ELSE v.reason END
              ELSE '' END,
         CASE WHEN s.orientation_deg IN (90, 270) THEN 'E_y' ELSE 'E' END,
         v.misalignment_deg, e.uncertainty_deg, v.expanded_uncertainty_deg, v.limit_deg,
         CASE WHEN v.sweep_id IS NULL THEN 'none' ELSE v.rule END,
         COALESCE(v.estimator, ''),
         CASE WHEN s.partner_sweep_id IS NULL THEN CAST(s.id AS TEXT) ELSE s.partner_sweep_id || ' ' || s.id END,
         s.id, s.run_id, NULL,
         '{"migrated":"restated from the sweep''s verdict by schema 8"}',
         COALESCE(v.decided_utc, s.finished_utc, s.started_utc)
  FROM sweeps s JOIN runs r ON r.id = s.run_id
  LEFT JOIN verdicts v ON v.sweep_id = s.id
  LEFT JOIN estimates e ON e.sweep_id = s.id AND e.estimator = v.estimator
  LEFT JOIN campaign_runs cr ON cr.run_id = s.run_id
  WHERE s.status = 'completed' AND r.lot_id IS NOT NULL
    AND NOT EXISTS (SELECT 1 FROM sweeps p WHERE p.partner_sweep_id = s.id AND p.status = 'completed')
  ORDER BY s.started_utc, s.id;
