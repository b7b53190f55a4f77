-- tiltbench schema version 3: each run records how many points its profile
-- plans, so that a sweep whose points are all in but whose analysis was cut
-- off (a crash, a full disk) is known as such and can be analysed again
-- without the config that made it. NULL on runs made before version 3.
ALTER TABLE runs ADD COLUMN points_planned INTEGER CHECK (points_planned IS NULL OR points_planned >= 0);
