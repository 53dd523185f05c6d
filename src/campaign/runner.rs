//! The worker pool: threads that claim jobs from the store, run the solver
//! (one job per thread, each single-threaded, so `--workers` is the number
//! of cores used), heartbeat their leases and write results; a design's
//! model and factorisation are built once per process and shared by every
//! job of that design.

use std::collections::{BTreeSet, HashMap};
use std::io::IsTerminal;
use std::panic::{catch_unwind, resume_unwind, AssertUnwindSafe};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, OnceLock};
use std::time::{Duration, Instant};

use super::store::{Claim, Counts, Filter, ProcessId, Store};
use crate::error::{Error, Result};
use crate::experiment::{run_with, DesignData, Outcome, SimulationParams};

/// How a `run` goes.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// The store.
    pub db: PathBuf,
    /// Which jobs.
    pub filter: Filter,
    /// Worker threads.
    pub workers: usize,
    /// Stop claiming after this many jobs (all workers together).
    pub limit: Option<usize>,
    /// Attempts before a job is failed for good (a numerical failure, which
    /// repeats exactly, fails at its first).
    pub max_attempts: usize,
    /// Lease length (s); the heartbeat renews it every third of it.
    pub lease_s: f64,
    /// Print nothing but errors.
    pub quiet: bool,
}

impl Default for RunOptions {
    fn default() -> Self {
        RunOptions {
            db: PathBuf::from("metagrain.sqlite"),
            filter: Filter::default(),
            workers: 1,
            limit: None,
            max_attempts: 3,
            lease_s: 120.0,
            quiet: false,
        }
    }
}

/// What a `run` did.
#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
pub struct RunSummary {
    /// Jobs this process completed.
    pub completed: usize,
    /// Attempts of this process that failed.
    pub failed_attempts: usize,
    /// Jobs released (stopped on request).
    pub released: usize,
    /// Claims of dead processes released at the start.
    pub recovered: usize,
    /// The store's counts at the end.
    pub counts: Counts,
    /// Whether the run was stopped on request.
    pub stopped: bool,
}

/// Set by Ctrl-C: stop claiming, and stop the jobs in flight (they are released).
pub static STOP: AtomicBool = AtomicBool::new(false);

/// The payload with which a job in flight unwinds when stopped.
struct Stopped;

type DesignSlot = Arc<OnceLock<std::result::Result<Arc<DesignData>, String>>>;

/// Designs built in this process, by [`DesignData::cache_key`].
#[derive(Default)]
pub struct DesignCache {
    slots: Mutex<HashMap<String, DesignSlot>>,
    built: AtomicUsize,
}

impl DesignCache {
    /// The design data for `params`, built on first use (once, even when
    /// several workers ask at the same time).
    pub fn get(&self, params: &SimulationParams) -> Result<Arc<DesignData>> {
        let slot = {
            let mut m = self.slots.lock().expect("design cache lock");
            m.entry(DesignData::cache_key(params)).or_default().clone()
        };
        slot.get_or_init(|| {
            self.built.fetch_add(1, Ordering::Relaxed);
            DesignData::build(params).map(Arc::new).map_err(|e| e.to_string())
        })
        .clone()
        .map_err(Error::Numerical)
    }

    /// How many designs were built.
    pub fn built(&self) -> usize {
        self.built.load(Ordering::Relaxed)
    }
}

/// Test hook: `METAGRAIN_FAULT=panic@THETA,error@THETA,...` makes every
/// job of uniform orientation `THETA` degrees panic or fail, so that the
/// runner's handling of both can be tested on real processes.
fn injected_fault(params: &SimulationParams) -> Option<&'static str> {
    let spec = std::env::var("METAGRAIN_FAULT").ok()?;
    let crate::geometry::OrientationProtocol::Uniform { theta_deg } = params.orientation else {
        return None;
    };
    spec.split(',').find_map(|item| {
        let (kind, theta) = item.split_once('@')?;
        if theta.trim().parse::<f64>().ok()? != theta_deg {
            return None;
        }
        match kind.trim() {
            "panic" => Some("panic"),
            "error" => Some("error"),
            _ => None,
        }
    })
}

/// One job: parse, build (or reuse) the design, run; a stop request
/// unwinds out of the solver's progress callback.
fn execute(claim: &Claim, cache: &DesignCache) -> Result<Outcome> {
    let params = super::plan::Job::params_of(&claim.job_id, &claim.canonical)?;
    match injected_fault(&params) {
        Some("panic") => panic!("injected fault (METAGRAIN_FAULT) in job {}", claim.job_id),
        Some(_) => {
            return Err(Error::Numerical(format!(
                "injected fault (METAGRAIN_FAULT) in job {}",
                claim.job_id
            )))
        }
        None => {}
    }
    params.validate()?;
    let start = Instant::now();
    let design = cache.get(&params)?;
    let setup_s = start.elapsed().as_secs_f64();
    let mut out = run_with(&params, design, &mut |_| {
        if STOP.load(Ordering::Relaxed) {
            resume_unwind(Box::new(Stopped));
        }
    })?;
    out.setup_s = setup_s;
    out.wall_s = start.elapsed().as_secs_f64();
    Ok(out)
}

fn panic_message(p: &(dyn std::any::Any + Send)) -> String {
    if let Some(s) = p.downcast_ref::<&str>() {
        s.to_string()
    } else if let Some(s) = p.downcast_ref::<String>() {
        s.clone()
    } else {
        "(no message)".into()
    }
}

/// Runs the pending jobs of `opts.filter` until none is left pending or
/// running (waiting for other processes' jobs to finish or their leases to
/// expire), or until `limit` jobs were claimed, or Ctrl-C.
pub fn run(opts: &RunOptions) -> Result<RunSummary> {
    if opts.workers == 0 || opts.workers > 1024 {
        return Err(Error::invalid("--workers", opts.workers, "1 to 1024 worker threads"));
    }
    if opts.max_attempts == 0 {
        return Err(Error::invalid("--max-attempts", 0, "at least 1"));
    }
    let me = ProcessId::current();
    let mut store = Store::open_existing(&opts.db)?;
    let recovered = store.recover(&me)?;
    let start_counts = store.counts(&opts.filter)?;
    drop(store);
    let cache = DesignCache::default();
    let in_flight: Mutex<BTreeSet<String>> = Mutex::new(BTreeSet::new());
    let claimed = AtomicUsize::new(0);
    let completed = AtomicUsize::new(0);
    let failed = AtomicUsize::new(0);
    let released = AtomicUsize::new(0);
    let finished = AtomicBool::new(false);
    let progress = Progress::new(start_counts, opts.quiet);
    let first_error: Mutex<Option<Error>> = Mutex::new(None);

    std::thread::scope(|s| {
        // Heartbeat: renews the leases of the jobs in flight.
        s.spawn(|| {
            let mut hb = match Store::open_existing(&opts.db) {
                Ok(st) => st,
                Err(e) => {
                    *first_error.lock().unwrap() = Some(e);
                    return;
                }
            };
            let period = Duration::from_secs_f64((opts.lease_s / 3.0).max(0.05));
            let mut last = Instant::now();
            while !finished.load(Ordering::Relaxed) {
                std::thread::sleep(Duration::from_millis(50));
                if last.elapsed() < period {
                    continue;
                }
                last = Instant::now();
                let ids: Vec<String> = in_flight.lock().unwrap().iter().cloned().collect();
                if let Err(e) = hb.heartbeat(&ids, opts.lease_s) {
                    eprintln!("metagrain: heartbeat failed: {e}");
                }
            }
        });
        let workers: Vec<_> = (0..opts.workers)
            .map(|w| {
                let (me, cache, in_flight, claimed, completed, failed, released, progress, first_error) = (
                    &me,
                    &cache,
                    &in_flight,
                    &claimed,
                    &completed,
                    &failed,
                    &released,
                    &progress,
                    &first_error,
                );
                s.spawn(move || -> Result<()> {
                    let worker = format!("w{w}");
                    let mut store = Store::open_existing(&opts.db)?;
                    loop {
                        if STOP.load(Ordering::Relaxed) {
                            return Ok(());
                        }
                        if first_error.lock().unwrap().is_some() {
                            return Ok(());
                        }
                        if let Some(limit) = opts.limit {
                            if claimed.fetch_add(1, Ordering::SeqCst) >= limit {
                                return Ok(());
                            }
                        }
                        let Some(claim) = store.claim(me, &worker, &opts.filter, opts.lease_s)? else {
                            if opts.limit.is_some() {
                                claimed.fetch_sub(1, Ordering::SeqCst);
                            }
                            // Nothing pending: wait for jobs running elsewhere.
                            let c = store.counts(&opts.filter)?;
                            if c.pending == 0 && c.running == 0 {
                                return Ok(());
                            }
                            if c.pending == 0 {
                                std::thread::sleep(Duration::from_millis(500));
                                store.recover(me)?;
                            }
                            continue;
                        };
                        in_flight.lock().unwrap().insert(claim.attempt_id.clone());
                        let t0 = Instant::now();
                        let outcome = catch_unwind(AssertUnwindSafe(|| execute(&claim, cache)));
                        in_flight.lock().unwrap().remove(&claim.attempt_id);
                        match outcome {
                            Ok(Ok(o)) => {
                                if store.complete(&claim, &o)? {
                                    completed.fetch_add(1, Ordering::Relaxed);
                                    progress.done(&claim.job_id, Some(&o), None, t0.elapsed().as_secs_f64());
                                }
                            }
                            Ok(Err(e)) => {
                                failed.fetch_add(1, Ordering::Relaxed);
                                let msg = e.to_string();
                                // A numerical failure (a Newton diagnostic, a
                                // collapse the solver cannot pass) repeats
                                // exactly on the same inputs: it fails at once
                                // instead of costing its attempts again.
                                let attempts = if matches!(e, Error::Numerical(_)) {
                                    1
                                } else {
                                    opts.max_attempts
                                };
                                store.fail(&claim, &msg, attempts)?;
                                progress.done(&claim.job_id, None, Some(&msg), t0.elapsed().as_secs_f64());
                            }
                            Err(p) if p.is::<Stopped>() => {
                                store.release(&claim)?;
                                released.fetch_add(1, Ordering::Relaxed);
                            }
                            Err(p) => {
                                failed.fetch_add(1, Ordering::Relaxed);
                                let msg = format!("panic: {}", panic_message(p.as_ref()));
                                store.fail(&claim, &msg, opts.max_attempts)?;
                                progress.done(&claim.job_id, None, Some(&msg), t0.elapsed().as_secs_f64());
                            }
                        }
                    }
                })
            })
            .collect();
        for w in workers {
            match w.join() {
                Ok(Ok(())) => {}
                Ok(Err(e)) => {
                    first_error.lock().unwrap().get_or_insert(e);
                }
                Err(p) => {
                    first_error
                        .lock()
                        .unwrap()
                        .get_or_insert(Error::Store(format!("worker panicked: {}", panic_message(p.as_ref()))));
                }
            }
        }
        finished.store(true, Ordering::Relaxed);
    });
    progress.finish();
    if let Some(e) = first_error.into_inner().unwrap() {
        return Err(e);
    }
    let store = Store::open_existing(&opts.db)?;
    Ok(RunSummary {
        completed: completed.into_inner(),
        failed_attempts: failed.into_inner(),
        released: released.into_inner(),
        recovered,
        counts: store.counts(&opts.filter)?,
        stopped: STOP.load(Ordering::Relaxed),
    })
}

/// Progress: an indicatif bar on a terminal, a log line per job otherwise.
struct Progress {
    bar: Option<indicatif::ProgressBar>,
    total: usize,
    done: AtomicUsize,
    failures: AtomicUsize,
    start: Instant,
    quiet: bool,
}

impl Progress {
    fn new(c: Counts, quiet: bool) -> Self {
        let total = c.total();
        let bar = (!quiet && std::io::stderr().is_terminal()).then(|| {
            let b = indicatif::ProgressBar::new(total as u64);
            b.set_style(
                indicatif::ProgressStyle::with_template(
                    "{elapsed_precise} [{bar:40}] {pos}/{len} jobs, {msg} ({per_sec}, ETA {eta})",
                )
                .expect("template")
                .progress_chars("=> "),
            );
            b.set_position((c.done + c.failed) as u64);
            b.set_message(format!("{} failed", c.failed));
            b
        });
        Progress {
            bar,
            total,
            done: AtomicUsize::new(c.done + c.failed),
            failures: AtomicUsize::new(c.failed),
            start: Instant::now(),
            quiet,
        }
    }

    fn done(&self, job: &str, o: Option<&Outcome>, error: Option<&str>, wall_s: f64) {
        let n = self.done.fetch_add(1, Ordering::Relaxed) + 1;
        if error.is_some() {
            self.failures.fetch_add(1, Ordering::Relaxed);
        }
        let failures = self.failures.load(Ordering::Relaxed);
        if let Some(b) = &self.bar {
            b.set_position(n as u64);
            b.set_message(format!("{failures} failed"));
            if let Some(e) = error {
                b.println(format!("job {job} failed: {e}"));
            }
        } else if !self.quiet {
            let rate = n as f64 / self.start.elapsed().as_secs_f64().max(1e-9);
            match (o, error) {
                (Some(o), _) => eprintln!(
                    "[{n}/{}] job {job}: G = {:.6} MPa{} ({wall_s:.2} s; {rate:.2} jobs/s)",
                    self.total,
                    o.g_pa * 1e-6,
                    if o.valid { "" } else { " (flagged)" }
                ),
                (_, Some(e)) => eprintln!("[{n}/{}] job {job} failed: {e}", self.total),
                _ => {}
            }
        }
    }

    fn finish(&self) {
        if let Some(b) = &self.bar {
            b.finish();
        }
    }
}

/// Installs the Ctrl-C handler: the first stops claiming and releases the
/// jobs in flight; a second exits at once (the claims are then released by
/// the next `run`, which finds their process gone).
pub fn install_ctrlc() {
    let _ = ctrlc::set_handler(|| {
        if STOP.swap(true, Ordering::SeqCst) {
            eprintln!("metagrain: stopping now");
            std::process::exit(130);
        }
        eprintln!("metagrain: stopping: releasing the jobs in flight (Ctrl-C again to quit at once)");
    });
}
