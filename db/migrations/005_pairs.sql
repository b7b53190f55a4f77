-- tiltbench schema version 5: one fixture offset per reversal pair, judged;
-- estimates that say whether they inform and whether an offset was applied.
--
-- Before version 5 a pair stored one fixture offset per device (eight offsets
-- for one fixture from one pair of runs, however far apart) and the fixture
-- kept the last. From version 5 a pair stores one: the weighted mean of its
-- devices' offsets with the chi-squared test of their agreement; an
-- inconsistent pair (p < 0.01) is kept in the history, flagged, and never
-- becomes the fixture's offset. The rows made before keep their values; their
-- run and partner run are filled in from their sweeps, their test is NULL
-- (never made).
ALTER TABLE fixture_offsets ADD COLUMN run_id INTEGER REFERENCES runs(id);
ALTER TABLE fixture_offsets ADD COLUMN partner_run_id INTEGER REFERENCES runs(id);
ALTER TABLE fixture_offsets ADD COLUMN devices INTEGER;   -- how many devices' offsets it combines
ALTER TABLE fixture_offsets ADD COLUMN chi2 REAL;         -- Σ wᵢ (fᵢ − f̄)²
ALTER TABLE fixture_offsets ADD COLUMN dof INTEGER;       -- devices − 1
ALTER TABLE fixture_offsets ADD COLUMN p_value REAL;      -- P(χ²_dof ≥ chi2)
ALTER TABLE fixture_offsets ADD COLUMN consistent INTEGER CHECK (consistent IN (0, 1));  -- NULL: not tested
DROP TRIGGER fixture_offsets_append_only_u;
UPDATE fixture_offsets SET
  run_id = (SELECT s.run_id FROM sweeps s WHERE s.id = fixture_offsets.sweep_id),
  partner_run_id = (SELECT s.run_id FROM sweeps s WHERE s.id = fixture_offsets.partner_sweep_id),
  devices = 1;
CREATE TRIGGER fixture_offsets_append_only_u BEFORE UPDATE ON fixture_offsets
  BEGIN SELECT RAISE(ABORT, 'fixture offsets are append-only: a measured offset never changes'); END;
CREATE INDEX fixture_offsets_run ON fixture_offsets(run_id);

-- informative: 0 when the estimate's uncertainty is no better than a uniform
-- guess over the zone it searched (half-width/√3); such an estimate never
-- judges a verdict. NULL: not assessed (made before version 5).
ALTER TABLE estimates ADD COLUMN informative INTEGER CHECK (informative IN (0, 1));
-- Space-separated flags on the result ("pair_inconsistent", ...).
ALTER TABLE estimates ADD COLUMN flags TEXT NOT NULL DEFAULT '';
-- The fixture offset subtracted from this estimate (NULL: none applied).
ALTER TABLE estimates ADD COLUMN fixture_offset_id INTEGER REFERENCES fixture_offsets(id);
ALTER TABLE estimates ADD COLUMN fixture_offset_deg REAL;

-- Why a verdict is what it is when it has no value to judge ("the pair is inconsistent ...").
ALTER TABLE verdicts ADD COLUMN reason TEXT NOT NULL DEFAULT '';
-- The part's verdict rule: 'simple' (|E| <= limit) or 'guard_band' (|E| + U <= limit), and the expanded
-- uncertainty U of the result's budget (NULL: no budget, before version 5).
ALTER TABLE verdicts ADD COLUMN rule TEXT NOT NULL DEFAULT 'simple' CHECK (rule IN ('simple', 'guard_band'));
ALTER TABLE verdicts ADD COLUMN expanded_uncertainty_deg REAL;
