-- metagrain campaign store, migration 1: the tables.
-- Units: SI (Pa, m, s, N per metre of depth); amplitude_r is A / R.

CREATE TABLE campaigns (
    name        TEXT PRIMARY KEY,
    description TEXT NOT NULL,
    spec_json   TEXT NOT NULL,          -- the spec as last planned
    planned_at  TEXT NOT NULL           -- UTC, ISO 8601
);

-- One row per distinct simulation; a job may belong to several campaigns.
CREATE TABLE jobs (
    id            TEXT PRIMARY KEY,     -- 16 hex digits of SHA-256(canonical_json)
    lobes         INTEGER NOT NULL,     -- N_lobe (0: the reference donut)
    amplitude_r   REAL NOT NULL,        -- A / R
    columns       INTEGER NOT NULL,
    rows          INTEGER NOT NULL,
    n_grains      INTEGER NOT NULL,
    friction      REAL NOT NULL,        -- mu_p
    pressure_pa   REAL NOT NULL,        -- P
    orientation   TEXT NOT NULL CHECK (orientation IN ('uniform', 'random')),
    theta_deg     REAL,                 -- uniform protocol
    seed          INTEGER,              -- random protocol
    mode          TEXT NOT NULL CHECK (mode IN ('dynamic', 'quasi_static')),
    dt_s          REAL,                 -- dynamic mode
    mesh_size_m   REAL NOT NULL,
    element_order INTEGER NOT NULL,
    group_key     TEXT NOT NULL,        -- reference group: same parameters but design and angle/seed
    shard_key     INTEGER NOT NULL,     -- first 8 hex digits of id, for --shard I/N
    model_version INTEGER NOT NULL,
    params_json   TEXT NOT NULL,        -- canonical, complete parameters
    state         TEXT NOT NULL DEFAULT 'pending'
                  CHECK (state IN ('pending', 'running', 'done', 'failed')),
    attempts      INTEGER NOT NULL DEFAULT 0,
    lease_owner   TEXT,                 -- attempts.id holding the job while running
    lease_expires REAL,                 -- unix time (s)
    last_error    TEXT,
    created_at    TEXT NOT NULL
);

CREATE TABLE campaign_jobs (
    campaign TEXT NOT NULL REFERENCES campaigns(name),
    job_id   TEXT NOT NULL REFERENCES jobs(id),
    PRIMARY KEY (campaign, job_id)
);

CREATE TABLE attempts (
    id           TEXT PRIMARY KEY,      -- host:pid:start:counter
    job_id       TEXT NOT NULL REFERENCES jobs(id),
    worker       TEXT NOT NULL,
    host         TEXT NOT NULL,
    pid          INTEGER NOT NULL,
    pid_start    TEXT NOT NULL,         -- the process's start time (from /proc), to tell a reused pid
    started_at   REAL NOT NULL,         -- unix time (s)
    heartbeat_at REAL NOT NULL,
    ended_at     REAL,
    outcome      TEXT CHECK (outcome IN ('done', 'failed', 'released', 'abandoned', 'expired', 'superseded')),
    error        TEXT
);

CREATE TABLE results (
    job_id                    TEXT PRIMARY KEY REFERENCES jobs(id),
    attempt_id                TEXT NOT NULL,
    g_pa                      REAL,     -- NULL when there is no fit (a collapsed packing)
    fit_r2                    REAL,
    fit_points                INTEGER NOT NULL,
    anisotropy                REAL NOT NULL,   -- lambda_max - lambda_min at the end of shear
    anisotropy_contacts       INTEGER NOT NULL,
    compression_strain        REAL NOT NULL,
    max_strain                REAL NOT NULL,
    fx_before_shear           REAL NOT NULL,   -- N/m
    max_penetration_rel       REAL NOT NULL,   -- over the element size
    max_regularisation_moment REAL NOT NULL,   -- N m / m, quasi-static
    valid                     INTEGER NOT NULL, -- 1: no flag
    usable                    INTEGER NOT NULL, -- 1: G enters the ensembles (see README)
    flags                     TEXT NOT NULL,    -- JSON list of flag names
    steps                     INTEGER NOT NULL,
    newton_iterations         INTEGER NOT NULL,
    dofs_per_grain            INTEGER NOT NULL,
    wall_s                    REAL NOT NULL,
    setup_s                   REAL NOT NULL,
    steps_s                   REAL NOT NULL,
    code_version              TEXT NOT NULL,
    model_version             INTEGER NOT NULL,
    finished_at               REAL NOT NULL
);

CREATE TABLE curves (
    job_id              TEXT NOT NULL REFERENCES jobs(id),
    step                INTEGER NOT NULL,
    stage               TEXT NOT NULL,
    t                   REAL NOT NULL,
    gamma               REAL NOT NULL,
    fx                  REAL NOT NULL,   -- N/m
    fy                  REAL NOT NULL,   -- N/m
    active_contacts     INTEGER NOT NULL,
    newton_iterations   INTEGER NOT NULL,
    max_penetration_rel REAL NOT NULL,
    kinetic_energy      REAL NOT NULL,   -- J/m
    PRIMARY KEY (job_id, step)
);

CREATE INDEX jobs_state ON jobs(state, n_grains);
CREATE INDEX jobs_group ON jobs(group_key);
CREATE INDEX attempts_job ON attempts(job_id);
