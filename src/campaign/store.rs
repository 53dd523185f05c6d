//! The campaign store: one SQLite file (WAL journal, busy timeout, short
//! `BEGIN IMMEDIATE` write transactions, none held while a job runs). The
//! schema lives in `schema/NNN_*.sql`, applied in order by migrations
//! tracked in `PRAGMA user_version`, each in one transaction.
//!
//! Claims: a worker takes a pending job in one transaction, with a lease that
//! a heartbeat renews; it completes the job and writes its result in one
//! transaction guarded by its attempt id, so a worker whose lease was taken
//! over cannot overwrite the newer attempt.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use rusqlite::{params, Connection, OptionalExtension, TransactionBehavior};

use super::plan::Job;
use super::spec::CampaignSpec;
use crate::error::{Error, Result};
use crate::experiment::{model_version, Flag, Outcome, MODES};

/// The migrations, in order: migration `i` (1-based) brings `user_version` to `i`.
pub const MIGRATIONS: [(&str, &str); 5] = [
    ("001_tables.sql", include_str!("../../schema/001_tables.sql")),
    ("002_views.sql", include_str!("../../schema/002_views.sql")),
    ("003_slurm.sql", include_str!("../../schema/003_slurm.sql")),
    ("004_weights.sql", include_str!("../../schema/004_weights.sql")),
    (
        "005_discarded_iterations.sql",
        include_str!("../../schema/005_discarded_iterations.sql"),
    ),
];

/// How long SQLite waits for another writer before an operation fails.
const BUSY_TIMEOUT: Duration = Duration::from_secs(60);

/// Which jobs a command acts on.
#[derive(Debug, Clone, Default)]
pub struct Filter {
    /// Only this campaign's jobs.
    pub campaign: Option<String>,
    /// Only the slice `index` of `count` (by `shard_key % count`).
    pub shard: Option<(u32, u32)>,
}

impl Filter {
    /// The jobs of `campaign` (every job without one), unsharded.
    pub fn campaign(campaign: Option<String>) -> Self {
        Filter { campaign, shard: None }
    }

    /// The SQL condition on `jobs` aliased `j`, with its parameters.
    fn sql(&self) -> (String, Vec<rusqlite::types::Value>) {
        let mut cond = String::from("1");
        let mut args: Vec<rusqlite::types::Value> = Vec::new();
        if let Some(c) = &self.campaign {
            cond.push_str(" AND EXISTS (SELECT 1 FROM campaign_jobs cj WHERE cj.job_id = j.id AND cj.campaign = ?)");
            args.push(c.clone().into());
        }
        if let Some((i, n)) = self.shard {
            cond.push_str(" AND j.shard_key % ? = ?");
            args.push(i64::from(n).into());
            args.push(i64::from(i).into());
        }
        (cond, args)
    }
}

/// Jobs by state.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct Counts {
    /// Waiting.
    pub pending: usize,
    /// Claimed by a worker.
    pub running: usize,
    /// With a result.
    pub done: usize,
    /// Out of attempts.
    pub failed: usize,
}

impl Counts {
    /// All jobs.
    pub fn total(&self) -> usize {
        self.pending + self.running + self.done + self.failed
    }
}

/// What planning did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PlanReport {
    /// Jobs new to the store.
    pub added: usize,
    /// Jobs of the spec already in the store.
    pub existing: usize,
    /// Jobs of an earlier plan of the campaign that this one does not hold
    /// (planned at another model version, or by a spec since narrowed):
    /// no longer members of the campaign, kept in the store with their results.
    pub left: usize,
}

impl PlanReport {
    /// A line on the jobs that left the campaign, if any.
    pub fn left_note(&self) -> Option<String> {
        (self.left > 0).then(|| {
            format!(
                "{} jobs of an earlier plan (another model version, or a narrower spec now) left the campaign; \
                 they and their results stay in the store (SELECT * FROM jobs WHERE {})",
                self.left,
                stale_versions_sql()
            )
        })
    }
}

/// The SQL condition on `jobs` of the jobs planned at another model
/// version than this code's for their mode.
pub fn stale_versions_sql() -> String {
    let each: Vec<String> = MODES
        .iter()
        .map(|m| format!("(mode = '{}' AND model_version != {})", m.kind(), model_version(m)))
        .collect();
    each.join(" OR ")
}

/// A job claimed by a worker.
#[derive(Debug, Clone)]
pub struct Claim {
    /// The attempt (the lease owner).
    pub attempt_id: String,
    /// The job.
    pub job_id: String,
    /// Its parameters (canonical JSON document).
    pub canonical: String,
}

/// This process, as recorded with its claims.
#[derive(Debug, Clone)]
pub struct ProcessId {
    /// Host name.
    pub host: String,
    /// Process id.
    pub pid: u32,
    /// The process's start time (clock ticks since boot, from /proc), so
    /// that a reused pid is not taken for a live owner.
    pub start: String,
}

impl ProcessId {
    /// This process.
    pub fn current() -> Self {
        let pid = std::process::id();
        ProcessId {
            host: hostname(),
            pid,
            start: process_start(pid).unwrap_or_else(|| "?".into()),
        }
    }
}

fn hostname() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|s| s.trim().to_string())
        .ok()
        .filter(|s| !s.is_empty())
        .or_else(|| std::env::var("HOSTNAME").ok())
        .unwrap_or_else(|| "localhost".into())
}

/// Field 22 of `/proc/PID/stat` (the start time), or `None` if no such process.
fn process_start(pid: u32) -> Option<String> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // The command name (field 2) is in parentheses and may hold spaces.
    let rest = &stat[stat.rfind(')')? + 1..];
    rest.split_whitespace().nth(19).map(str::to_string)
}

/// Whether the process that made a claim on this host is gone.
fn local_owner_gone(pid: i64, start: &str) -> bool {
    match u32::try_from(pid).ok().and_then(process_start) {
        None => true,
        Some(s) => start != "?" && s != start,
    }
}

/// Seconds since the Unix epoch.
pub fn now_s() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}

fn iso_now() -> String {
    // UTC date-time from the Unix time (civil-from-days, Howard Hinnant).
    let t = now_s() as i64;
    let (days, secs) = (t.div_euclid(86400), t.rem_euclid(86400));
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}Z",
        secs / 3600,
        secs / 60 % 60,
        secs % 60
    )
}

static ATTEMPT_COUNTER: AtomicU64 = AtomicU64::new(0);

/// Flags that make a result unusable for the ensembles: the run produced
/// no sound number. Others (a poor fit, beyond small strain, not
/// equilibrated, a regularisation moment) leave it usable and flagged.
pub const UNUSABLE_FLAGS: [Flag; 6] = [
    Flag::Collapsed,
    Flag::ElementInverted,
    Flag::VoidSelfContact,
    Flag::PenetrationExceeded,
    Flag::NoFit,
    Flag::LostContact,
];

/// An open campaign store.
pub struct Store {
    conn: Connection,
    path: PathBuf,
}

impl Store {
    /// Opens (creating if needed) the store at `path` and migrates it to the current schema.
    pub fn open(path: &Path) -> Result<Self> {
        Self::open_at_version(path, MIGRATIONS.len())
    }

    /// Opens an existing store; an error if there is none.
    pub fn open_existing(path: &Path) -> Result<Self> {
        if !path.exists() {
            return Err(Error::invalid(
                "--db",
                path.display(),
                "an existing campaign store (create one with `metagrain plan SPEC --db FILE`)",
            ));
        }
        Self::open(path)
    }

    /// Opens and migrates to schema version `version` only (for tests of migration).
    pub fn open_at_version(path: &Path, version: usize) -> Result<Self> {
        let conn = Connection::open(path).map_err(|e| Error::Store(format!("{}: {e}", path.display())))?;
        conn.busy_timeout(BUSY_TIMEOUT)?;
        conn.pragma_update(None, "journal_mode", "WAL")?;
        conn.pragma_update(None, "synchronous", "NORMAL")?;
        conn.pragma_update(None, "foreign_keys", "ON")?;
        let mut store = Store {
            conn,
            path: path.to_path_buf(),
        };
        store.migrate(version)?;
        Ok(store)
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The schema version.
    pub fn version(&self) -> Result<usize> {
        let v: i64 = self.conn.query_row("PRAGMA user_version", [], |r| r.get(0))?;
        Ok(v as usize)
    }

    fn migrate(&mut self, upto: usize) -> Result<()> {
        let current = self.version()?;
        if current > MIGRATIONS.len() {
            return Err(Error::Store(format!(
                "{} has schema version {current}, newer than this metagrain's {}: use a newer metagrain",
                self.path.display(),
                MIGRATIONS.len()
            )));
        }
        for (i, (name, sql)) in MIGRATIONS.iter().enumerate().take(upto).skip(current) {
            let tx = self.conn.transaction_with_behavior(TransactionBehavior::Immediate)?;
            // Another process may have migrated meanwhile.
            let v: i64 = tx.query_row("PRAGMA user_version", [], |r| r.get(0))?;
            if v as usize > i {
                continue;
            }
            tx.execute_batch(sql)
                .map_err(|e| Error::Store(format!("migration {name}: {e}")))?;
            tx.pragma_update(None, "user_version", (i + 1) as i64)?;
            tx.commit()?;
        }
        Ok(())
    }

    /// Read access for queries (views, exports).
    pub fn conn(&self) -> &Connection {
        &self.conn
    }

    /// Records the campaign and inserts its jobs; jobs already stored (same
    /// id) are kept as they are, with their states and results. Each job's
    /// membership of the campaign carries its [`Job::weight`] (set again by
    /// every plan, so that an extended spec's angles count). The campaign's
    /// members are the jobs of this plan: those of an earlier plan that it
    /// does not hold (another model version: job ids carry it; or a spec
    /// since narrowed) leave the campaign, so that its ensembles never mix
    /// two models, and stay in the store with their results.
    pub fn plan(&mut self, spec: &CampaignSpec, jobs: &[Job]) -> Result<PlanReport> {
        let tx = self.conn.transaction_with_behavior(TransactionBehavior::Immediate)?;
        tx.execute(
            "INSERT INTO campaigns (name, description, spec_json, planned_at) VALUES (?1, ?2, ?3, ?4)
             ON CONFLICT(name) DO UPDATE SET description = ?2, spec_json = ?3, planned_at = ?4",
            params![spec.name, spec.description, spec.raw.to_string(), iso_now()],
        )?;
        let mut added = 0;
        let created = iso_now();
        {
            let mut insert = tx.prepare(
                "INSERT OR IGNORE INTO jobs (id, lobes, amplitude_r, columns, rows, n_grains, friction, pressure_pa,
                   orientation, theta_deg, seed, mode, dt_s, mesh_size_m, element_order, group_key, shard_key,
                   model_version, params_json, created_at)
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14, ?15, ?16, ?17, ?18, ?19, ?20)",
            )?;
            let mut member = tx.prepare(
                "INSERT INTO campaign_jobs (campaign, job_id, weight) VALUES (?1, ?2, ?3)
                 ON CONFLICT (campaign, job_id) DO UPDATE SET weight = excluded.weight",
            )?;
            for j in jobs {
                let c = j.columns()?;
                let p = &j.params;
                added += insert.execute(params![
                    j.id,
                    c.lobes,
                    c.amplitude_r,
                    p.columns as i64,
                    p.rows as i64,
                    c.n_grains as i64,
                    p.contact.friction,
                    p.protocol.pressure_pa,
                    c.orientation,
                    c.theta_deg,
                    c.seed.map(|s| s as i64),
                    c.mode,
                    c.dt_s,
                    p.mesh.size_m,
                    c.element_order,
                    j.group_key,
                    i64::from(j.shard_key()),
                    model_version(&p.mode),
                    j.canonical,
                    created,
                ])?;
                member.execute(params![spec.name, j.id, j.weight])?;
            }
        }
        let members: Vec<String> = tx
            .prepare("SELECT job_id FROM campaign_jobs WHERE campaign = ?1")?
            .query_map([&spec.name], |r| r.get(0))?
            .collect::<std::result::Result<_, _>>()?;
        let planned: std::collections::HashSet<&str> = jobs.iter().map(|j| j.id.as_str()).collect();
        let mut left = 0;
        {
            let mut leave = tx.prepare("DELETE FROM campaign_jobs WHERE campaign = ?1 AND job_id = ?2")?;
            for id in members.iter().filter(|id| !planned.contains(id.as_str())) {
                left += leave.execute(params![spec.name, id])?;
            }
        }
        tx.commit()?;
        Ok(PlanReport {
            added,
            existing: jobs.len() - added,
            left,
        })
    }

    /// Counts of the jobs selected by `filter`, by state.
    pub fn counts(&self, filter: &Filter) -> Result<Counts> {
        let (cond, args) = filter.sql();
        let mut stmt = self.conn.prepare(&format!(
            "SELECT state, COUNT(*) FROM jobs j WHERE {cond} GROUP BY state"
        ))?;
        let mut c = Counts::default();
        let rows = stmt.query_map(rusqlite::params_from_iter(args), |r| {
            Ok((r.get::<_, String>(0)?, r.get::<_, i64>(1)? as usize))
        })?;
        for row in rows {
            let (s, n) = row?;
            match s.as_str() {
                "pending" => c.pending = n,
                "running" => c.running = n,
                "done" => c.done = n,
                _ => c.failed = n,
            }
        }
        Ok(c)
    }

    /// The shards `i` of `n` (by `shard_key % n`) that hold pending jobs
    /// selected by `filter`, ascending, with their pending counts; one query.
    pub fn pending_by_shard(&self, filter: &Filter, n: u32) -> Result<Vec<(u32, usize)>> {
        let (cond, mut args) = filter.sql();
        args.insert(0, i64::from(n).into());
        let mut stmt = self.conn.prepare(&format!(
            "SELECT j.shard_key % ?, COUNT(*) FROM jobs j WHERE j.state = 'pending' AND {cond} GROUP BY 1 ORDER BY 1"
        ))?;
        let rows = stmt.query_map(rusqlite::params_from_iter(args), |r| {
            Ok((r.get::<_, i64>(0)? as u32, r.get::<_, i64>(1)? as usize))
        })?;
        Ok(rows.collect::<std::result::Result<_, _>>()?)
    }

    /// Releases claims whose owner is gone: an expired lease anywhere, or a
    /// process of this host that no longer exists. Returns how many.
    pub fn recover(&mut self, me: &ProcessId) -> Result<usize> {
        let now = now_s();
        let tx = self.conn.transaction_with_behavior(TransactionBehavior::Immediate)?;
        let stale: Vec<(String, String, String, i64, String, f64)> = {
            let mut stmt = tx.prepare(
                "SELECT j.id, a.id, a.host, a.pid, a.pid_start, j.lease_expires
                 FROM jobs j JOIN attempts a ON a.id = j.lease_owner WHERE j.state = 'running'",
            )?;
            let rows = stmt.query_map([], |r| {
                Ok((r.get(0)?, r.get(1)?, r.get(2)?, r.get(3)?, r.get(4)?, r.get(5)?))
            })?;
            rows.collect::<std::result::Result<_, _>>()?
        };
        let mut released = 0;
        for (job, attempt, host, pid, start, expires) in stale {
            let outcome = if expires < now {
                "expired"
            } else if host == me.host && local_owner_gone(pid, &start) {
                "abandoned"
            } else {
                continue;
            };
            tx.execute(
                "UPDATE attempts SET ended_at = ?2, outcome = ?3, error = ?4 WHERE id = ?1 AND outcome IS NULL",
                params![
                    attempt,
                    now,
                    outcome,
                    format!("{outcome}: owner {host} pid {pid} stopped without finishing")
                ],
            )?;
            released += tx.execute(
                "UPDATE jobs SET state = 'pending', lease_owner = NULL, lease_expires = NULL
                 WHERE id = ?1 AND lease_owner = ?2",
                params![job, attempt],
            )?;
        }
        // A running job with no attempt row (never happens in one transaction, but be safe).
        released += tx.execute(
            "UPDATE jobs SET state = 'pending', lease_owner = NULL, lease_expires = NULL
             WHERE state = 'running' AND (lease_owner IS NULL OR lease_owner NOT IN (SELECT id FROM attempts))",
            [],
        )?;
        tx.commit()?;
        Ok(released)
    }

    /// Claims the next pending job of `filter` (the largest systems first,
    /// then by id), with a lease of `lease_s` seconds.
    pub fn claim(&mut self, me: &ProcessId, worker: &str, filter: &Filter, lease_s: f64) -> Result<Option<Claim>> {
        let (cond, args) = filter.sql();
        let tx = self.conn.transaction_with_behavior(TransactionBehavior::Immediate)?;
        let row: Option<(String, String)> = tx
            .query_row(
                &format!(
                    "SELECT j.id, j.params_json FROM jobs j WHERE j.state = 'pending' AND {cond}
                     ORDER BY j.n_grains DESC, j.id LIMIT 1"
                ),
                rusqlite::params_from_iter(args),
                |r| Ok((r.get(0)?, r.get(1)?)),
            )
            .optional()?;
        let Some((job_id, canonical)) = row else {
            return Ok(None);
        };
        let now = now_s();
        let attempt_id = format!(
            "{}:{}:{}:{}",
            me.host,
            me.pid,
            me.start,
            ATTEMPT_COUNTER.fetch_add(1, Ordering::Relaxed)
        );
        tx.execute(
            "INSERT INTO attempts (id, job_id, worker, host, pid, pid_start, started_at, heartbeat_at)
             VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?7)",
            params![attempt_id, job_id, worker, me.host, me.pid, me.start, now],
        )?;
        tx.execute(
            "UPDATE jobs SET state = 'running', attempts = attempts + 1, lease_owner = ?2, lease_expires = ?3
             WHERE id = ?1 AND state = 'pending'",
            params![job_id, attempt_id, now + lease_s],
        )?;
        tx.commit()?;
        Ok(Some(Claim {
            attempt_id,
            job_id,
            canonical,
        }))
    }

    /// Renews the leases of `attempts` (those still owning their job).
    pub fn heartbeat(&mut self, attempts: &[String], lease_s: f64) -> Result<()> {
        if attempts.is_empty() {
            return Ok(());
        }
        let now = now_s();
        let tx = self.conn.transaction_with_behavior(TransactionBehavior::Immediate)?;
        for a in attempts {
            tx.execute(
                "UPDATE jobs SET lease_expires = ?2 WHERE lease_owner = ?1 AND state = 'running'",
                params![a, now + lease_s],
            )?;
            tx.execute("UPDATE attempts SET heartbeat_at = ?2 WHERE id = ?1", params![a, now])?;
        }
        tx.commit()?;
        Ok(())
    }

    /// Completes a job with its result, in one transaction guarded by the
    /// attempt: `false` (and nothing written but the attempt's end) if the
    /// job is no longer this attempt's.
    pub fn complete(&mut self, claim: &Claim, o: &Outcome) -> Result<bool> {
        let now = now_s();
        let tx = self.conn.transaction_with_behavior(TransactionBehavior::Immediate)?;
        let owned = tx.execute(
            "UPDATE jobs SET state = 'done', lease_owner = NULL, lease_expires = NULL, last_error = NULL
             WHERE id = ?1 AND lease_owner = ?2 AND state = 'running'",
            params![claim.job_id, claim.attempt_id],
        )?;
        if owned == 0 {
            drop(tx);
            self.end_attempt(
                &claim.attempt_id,
                "superseded",
                Some("the lease was taken over; result discarded"),
            )?;
            return Ok(false);
        }
        let flags: Vec<&Flag> = o.flags.iter().collect();
        let usable = o.g_pa.is_finite() && !o.flags.iter().any(|f| UNUSABLE_FLAGS.contains(f));
        tx.execute(
            "INSERT INTO results (job_id, attempt_id, g_pa, fit_r2, fit_points, anisotropy, anisotropy_contacts,
               compression_strain, max_strain, fx_before_shear, max_penetration_rel, max_regularisation_moment,
               valid, usable, flags, steps, newton_iterations, dofs_per_grain, wall_s, setup_s, steps_s,
               code_version, model_version, finished_at, discarded_newton_iterations)
             VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14, ?15, ?16, ?17, ?18, ?19, ?20, ?21, ?22, ?23, ?24, ?25)",
            params![
                claim.job_id,
                claim.attempt_id,
                finite(o.g_pa),
                finite(o.fit_r2),
                o.fit_points as i64,
                o.anisotropy,
                o.anisotropy_contacts as i64,
                o.compression_strain,
                o.max_strain,
                o.fx_before_shear,
                o.max_penetration_rel,
                o.max_regularisation_moment,
                o.valid,
                usable,
                serde_json::to_string(&flags).expect("serialises"),
                o.steps as i64,
                o.newton_iterations as i64,
                o.dofs_per_grain as i64,
                o.wall_s,
                o.setup_s,
                o.steps_s,
                env!("CARGO_PKG_VERSION"),
                o.model_version,
                now,
                o.discarded_newton_iterations as i64,
            ],
        )?;
        {
            let mut curve = tx.prepare(
                "INSERT INTO curves (job_id, step, stage, t, gamma, fx, fy, active_contacts, newton_iterations,
                   max_penetration_rel, kinetic_energy) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11)",
            )?;
            for (k, r) in o.curve.iter().enumerate() {
                curve.execute(params![
                    claim.job_id,
                    k as i64,
                    r.stage,
                    r.t,
                    r.gamma,
                    r.fx,
                    r.fy,
                    r.active_contacts as i64,
                    r.newton_iterations as i64,
                    r.max_penetration_rel,
                    r.kinetic_energy
                ])?;
            }
        }
        tx.execute(
            "UPDATE attempts SET ended_at = ?2, outcome = 'done' WHERE id = ?1",
            params![claim.attempt_id, now],
        )?;
        tx.commit()?;
        Ok(true)
    }

    /// Records a failed attempt: the job goes back to pending while it has
    /// attempts left (of `max_attempts`), else to failed, with its error.
    pub fn fail(&mut self, claim: &Claim, error: &str, max_attempts: usize) -> Result<bool> {
        let tx = self.conn.transaction_with_behavior(TransactionBehavior::Immediate)?;
        let owned = tx.execute(
            "UPDATE jobs SET state = CASE WHEN attempts >= ?3 THEN 'failed' ELSE 'pending' END,
               lease_owner = NULL, lease_expires = NULL, last_error = ?4
             WHERE id = ?1 AND lease_owner = ?2 AND state = 'running'",
            params![claim.job_id, claim.attempt_id, max_attempts as i64, error],
        )?;
        tx.execute(
            "UPDATE attempts SET ended_at = COALESCE(ended_at, ?2), outcome = COALESCE(outcome, 'failed'), error = ?3
             WHERE id = ?1",
            params![claim.attempt_id, now_s(), error],
        )?;
        tx.commit()?;
        Ok(owned > 0)
    }

    /// Gives a claimed job back (stopped on request): pending again, the
    /// attempt not counted.
    pub fn release(&mut self, claim: &Claim) -> Result<()> {
        let tx = self.conn.transaction_with_behavior(TransactionBehavior::Immediate)?;
        tx.execute(
            "UPDATE jobs SET state = 'pending', attempts = MAX(attempts - 1, 0), lease_owner = NULL, lease_expires = NULL
             WHERE id = ?1 AND lease_owner = ?2 AND state = 'running'",
            params![claim.job_id, claim.attempt_id],
        )?;
        tx.execute(
            "UPDATE attempts SET ended_at = ?2, outcome = 'released', error = 'stopped on request'
             WHERE id = ?1 AND outcome IS NULL",
            params![claim.attempt_id, now_s()],
        )?;
        tx.commit()?;
        Ok(())
    }

    fn end_attempt(&mut self, attempt: &str, outcome: &str, error: Option<&str>) -> Result<()> {
        self.conn.execute(
            "UPDATE attempts SET ended_at = ?2, outcome = ?3, error = ?4 WHERE id = ?1 AND outcome IS NULL",
            params![attempt, now_s(), outcome, error],
        )?;
        Ok(())
    }

    /// Requeues the failed jobs of `filter` with their attempt counts reset.
    pub fn retry(&mut self, filter: &Filter) -> Result<usize> {
        let (cond, args) = filter.sql();
        let tx = self.conn.transaction_with_behavior(TransactionBehavior::Immediate)?;
        let n = tx.execute(
            &format!("UPDATE jobs SET state = 'pending', attempts = 0 WHERE state = 'failed' AND id IN (SELECT j.id FROM jobs j WHERE {cond})"),
            rusqlite::params_from_iter(args),
        )?;
        tx.commit()?;
        Ok(n)
    }

    /// Merges another store (a shard) into this one, idempotently: campaigns,
    /// jobs, memberships, attempts, results and curves not yet here are
    /// copied; a job with a result becomes done; one failed there and
    /// pending here becomes failed. Merging the same shard again changes nothing.
    pub fn merge_from(&mut self, shard: &Path) -> Result<Counts> {
        if !shard.exists() {
            return Err(Error::invalid("shard", shard.display(), "an existing shard store"));
        }
        // Bring the shard to the current schema first, so that its tables match.
        drop(Store::open(shard)?);
        self.conn
            .execute("ATTACH DATABASE ?1 AS shard", params![shard.to_string_lossy()])?;
        let result = (|| -> Result<Counts> {
            let tx = self.conn.transaction_with_behavior(TransactionBehavior::Immediate)?;
            tx.execute_batch(
                "INSERT OR IGNORE INTO campaigns SELECT * FROM shard.campaigns;
                 INSERT OR IGNORE INTO jobs SELECT * FROM shard.jobs;
                 INSERT OR IGNORE INTO campaign_jobs SELECT * FROM shard.campaign_jobs;
                 INSERT OR IGNORE INTO attempts SELECT * FROM shard.attempts;
                 INSERT OR IGNORE INTO results SELECT * FROM shard.results;
                 INSERT OR IGNORE INTO curves SELECT * FROM shard.curves;
                 UPDATE jobs SET state = 'done', lease_owner = NULL, lease_expires = NULL, last_error = NULL
                   WHERE state != 'done' AND id IN (SELECT job_id FROM results);
                 UPDATE jobs SET state = 'failed',
                   attempts = (SELECT s.attempts FROM shard.jobs s WHERE s.id = jobs.id),
                   last_error = (SELECT s.last_error FROM shard.jobs s WHERE s.id = jobs.id)
                   WHERE state = 'pending' AND id IN (SELECT id FROM shard.jobs WHERE state = 'failed');",
            )?;
            // An attempt left open in the shard (its process was killed) does
            // not hold a lease here: close it, so that it is not taken for live.
            tx.execute(
                "UPDATE attempts SET outcome = 'abandoned', ended_at = ?1,
                   error = 'abandoned: its process stopped without finishing (open in a merged shard)'
                 WHERE outcome IS NULL
                   AND id NOT IN (SELECT lease_owner FROM jobs WHERE state = 'running' AND lease_owner IS NOT NULL)",
                params![now_s()],
            )?;
            tx.commit()?;
            self.counts(&Filter::default())
        })();
        self.conn.execute("DETACH DATABASE shard", [])?;
        result
    }

    /// Writes a new store at `dst` (replacing any file there, atomically)
    /// holding the pending jobs selected by `filter`, with their campaigns
    /// and memberships and nothing else: the seed of a shard that runs
    /// elsewhere and comes back through [`Store::merge_from`]. Returns the
    /// number of jobs.
    pub fn write_subset(&self, dst: &Path, filter: &Filter) -> Result<usize> {
        let mut partial = dst.as_os_str().to_owned();
        partial.push(".partial");
        let partial = PathBuf::from(partial);
        remove_store_files(&partial)?;
        drop(Store::open(&partial)?);
        self.conn
            .execute("ATTACH DATABASE ?1 AS seed", params![partial.to_string_lossy()])?;
        let (cond, args) = filter.sql();
        let result = (|| -> Result<usize> {
            let n = self.conn.execute(
                &format!("INSERT INTO seed.jobs SELECT * FROM jobs j WHERE j.state = 'pending' AND {cond}"),
                rusqlite::params_from_iter(args),
            )?;
            self.conn.execute_batch(
                "INSERT INTO seed.campaigns SELECT * FROM campaigns
                   WHERE name IN (SELECT campaign FROM campaign_jobs WHERE job_id IN (SELECT id FROM seed.jobs));
                 INSERT INTO seed.campaign_jobs SELECT * FROM campaign_jobs
                   WHERE job_id IN (SELECT id FROM seed.jobs);",
            )?;
            Ok(n)
        })();
        self.conn.execute("DETACH DATABASE seed", [])?;
        let n = result?;
        // One self-contained file (no journal beside it), to be copied as is.
        let c = Connection::open(&partial)?;
        c.pragma_update(None, "journal_mode", "DELETE")?;
        drop(c);
        std::fs::rename(&partial, dst).map_err(|e| Error::Store(format!("{}: {e}", dst.display())))?;
        Ok(n)
    }

    /// Records a Slurm submission; returns its number.
    pub fn record_submission(&mut self, s: &Submission) -> Result<i64> {
        self.conn.execute(
            "INSERT INTO slurm_submissions (id, campaign, submitted_at, shard_count, tasks, jobs, array_job_id,
               merge_job_id, directory, command_line, code_version)
             VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11)",
            params![
                s.id,
                s.campaign,
                if s.submitted_at.is_empty() {
                    iso_now()
                } else {
                    s.submitted_at.clone()
                },
                s.shard_count,
                s.tasks,
                s.jobs,
                s.array_job_id,
                s.merge_job_id,
                s.directory,
                s.command_line,
                env!("CARGO_PKG_VERSION"),
            ],
        )?;
        Ok(s.id)
    }

    /// The number the next submission will take.
    pub fn next_submission_id(&self) -> Result<i64> {
        Ok(self
            .conn
            .query_row("SELECT COALESCE(MAX(id), 0) + 1 FROM slurm_submissions", [], |r| {
                r.get(0)
            })?)
    }

    /// The Slurm submissions of `campaign` (all when `None`), oldest first.
    pub fn submissions(&self, campaign: Option<&str>) -> Result<Vec<Submission>> {
        let mut stmt = self.conn.prepare(
            "SELECT id, campaign, submitted_at, shard_count, tasks, jobs, array_job_id, merge_job_id, directory,
               command_line FROM slurm_submissions WHERE ?1 IS NULL OR campaign IS ?1 ORDER BY id",
        )?;
        let rows = stmt.query_map([campaign], |r| {
            Ok(Submission {
                id: r.get(0)?,
                campaign: r.get(1)?,
                submitted_at: r.get(2)?,
                shard_count: r.get(3)?,
                tasks: r.get(4)?,
                jobs: r.get(5)?,
                array_job_id: r.get(6)?,
                merge_job_id: r.get(7)?,
                directory: r.get(8)?,
                command_line: r.get(9)?,
            })
        })?;
        Ok(rows.collect::<std::result::Result<_, _>>()?)
    }
}

/// A Slurm submission of a store's jobs (`metagrain submit`).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Submission {
    /// 1, 2, ...
    pub id: i64,
    /// The campaign submitted (`None`: every job of the store).
    pub campaign: Option<String>,
    /// UTC, ISO 8601 (empty: now, when recorded).
    pub submitted_at: String,
    /// N of `--shards`.
    pub shard_count: i64,
    /// The array indices submitted, as given to `--array` (without `%M`).
    pub tasks: String,
    /// Pending jobs handed to the array.
    pub jobs: i64,
    /// Slurm job id of the array.
    pub array_job_id: String,
    /// Slurm job id of the dependent merge job.
    pub merge_job_id: String,
    /// The submission folder.
    pub directory: String,
    /// The `metagrain submit` command line.
    pub command_line: String,
}

/// Removes a store file and its journal files, if present.
fn remove_store_files(path: &Path) -> Result<()> {
    for suffix in ["", "-wal", "-shm", "-journal"] {
        let mut p = path.as_os_str().to_owned();
        p.push(suffix);
        match std::fs::remove_file(PathBuf::from(p)) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => return Err(Error::Store(format!("{}: {e}", path.display()))),
        }
    }
    Ok(())
}

fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}
