-- metagrain campaign store, migration 5: the Newton iterations a run spent
-- on attempts that failed and were made again (a quasi-static solve retried
-- at a higher rigid regularisation, an increment or a step cut in halves),
-- which `newton_iterations` (the recorded steps' own) leaves out: a job's
-- whole Newton work is their sum. NULL for results stored before this
-- migration, which did not count them.

ALTER TABLE results ADD COLUMN discarded_newton_iterations INTEGER CHECK (discarded_newton_iterations >= 0);
