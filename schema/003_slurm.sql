-- metagrain campaign store, migration 3: Slurm submissions (`metagrain submit`).
-- One row per submitted job array; the shard stores come back through the
-- inbox folder and are merged by the dependent merge job, so compute nodes
-- never write this file.

CREATE TABLE slurm_submissions (
    id            INTEGER PRIMARY KEY,  -- 1, 2, ...: the sub-NNNN folder
    campaign      TEXT,                 -- NULL: every job of the store
    submitted_at  TEXT NOT NULL,        -- UTC, ISO 8601
    shard_count   INTEGER NOT NULL,     -- N of --shards
    tasks         TEXT NOT NULL,        -- the array indices submitted, e.g. '0-2' or '1,4'
    jobs          INTEGER NOT NULL,     -- pending jobs handed to the array
    array_job_id  TEXT NOT NULL,        -- Slurm job id of the array
    merge_job_id  TEXT NOT NULL,        -- Slurm job id of the dependent merge
    directory     TEXT NOT NULL,        -- the submission folder (scripts, seeds)
    command_line  TEXT NOT NULL,        -- the metagrain submit command as typed
    code_version  TEXT NOT NULL
);
