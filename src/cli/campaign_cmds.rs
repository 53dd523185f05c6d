//! `plan`, `run`, `status`, `aggregate`, `export`, `retry`, `merge`: the
//! campaign runner on the command line.

use std::path::PathBuf;

use clap::{Args, ValueEnum};

use crate::campaign::{
    ensemble, estimated_cost_s, expand, export_curves, export_results, grain_dofs, install_ctrlc, now_s, run,
    CampaignSpec, Filter, RunOptions, Store,
};
use crate::error::{Error, Result};
use crate::io::write_atomic;

/// The store file, shared by every campaign command.
#[derive(Debug, Args)]
pub struct DbArg {
    /// The campaign store (SQLite file).
    #[arg(long, value_name = "FILE", default_value = "metagrain.sqlite")]
    db: PathBuf,
}

/// `metagrain plan`.
#[derive(Debug, Args)]
pub struct PlanArgs {
    /// The campaign spec (JSON; see schema/campaign.schema.json).
    spec: PathBuf,
    #[command(flatten)]
    db: DbArg,
    /// Print what would be planned (first line: `N jobs`) and write nothing.
    #[arg(long)]
    dry_run: bool,
}

/// `metagrain run`.
#[derive(Debug, Args)]
pub struct RunArgs {
    #[command(flatten)]
    db: DbArg,
    /// Only this campaign's jobs.
    #[arg(long)]
    campaign: Option<String>,
    /// Worker threads (one job each); default: the available cores.
    #[arg(long)]
    workers: Option<usize>,
    /// Stop after claiming this many jobs.
    #[arg(long)]
    limit: Option<usize>,
    /// Run only the slice I of N (0-based) of the jobs, e.g. `--shard 0/4`.
    #[arg(long, value_name = "I/N")]
    shard: Option<String>,
    /// Attempts before a failing job is failed for good (a numerical failure, which repeats exactly on the same inputs, fails at its first)
    #[arg(long, default_value_t = 3)]
    max_attempts: usize,
    /// Lease of a claim in seconds (renewed by a heartbeat every third of it).
    #[arg(long, default_value_t = 120.0)]
    lease: f64,
    /// Print only errors and the summary.
    #[arg(long)]
    quiet: bool,
}

/// A campaign filter.
#[derive(Debug, Args)]
pub struct CampaignArg {
    #[command(flatten)]
    db: DbArg,
    /// Only this campaign.
    #[arg(long)]
    campaign: Option<String>,
}

/// `metagrain status`.
#[derive(Debug, Args)]
pub struct StatusArgs {
    #[command(flatten)]
    c: CampaignArg,
    /// Do not ask Slurm about the store's submissions.
    #[arg(long)]
    no_slurm: bool,
}

/// Output formats.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum Format {
    /// Aligned columns.
    Table,
    /// Comma-separated values with a header.
    Csv,
    /// A JSON array of objects.
    Json,
}

/// `metagrain aggregate`.
#[derive(Debug, Args)]
pub struct AggregateArgs {
    #[command(flatten)]
    c: CampaignArg,
    /// Output format.
    #[arg(long, value_enum, default_value = "table")]
    format: Format,
}

/// What `export` writes.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum What {
    /// One row per result, with its job's parameters and G~ (the job_g_tilde view).
    Results,
    /// The per-step records.
    Curves,
}

/// `metagrain export`.
#[derive(Debug, Args)]
pub struct ExportArgs {
    #[command(flatten)]
    c: CampaignArg,
    /// Results or curves.
    #[arg(long, value_enum, default_value = "results")]
    what: What,
    /// csv or json.
    #[arg(long, value_enum, default_value = "csv")]
    format: Format,
    /// Write to this file instead of standard output.
    #[arg(long)]
    out: Option<PathBuf>,
}

/// `metagrain merge`.
#[derive(Debug, Args)]
pub struct MergeArgs {
    /// Shard stores to merge.
    #[arg(required = true)]
    shards: Vec<PathBuf>,
    /// The store to merge them into (created if absent).
    #[arg(long, value_name = "FILE")]
    into: PathBuf,
}

/// `metagrain demo`.
#[derive(Debug, Args)]
pub struct DemoArgs {
    /// The store to run the demo campaign into.
    #[arg(long, value_name = "FILE", default_value = "demo.sqlite")]
    db: PathBuf,
    /// Worker threads; default: the available cores.
    #[arg(long)]
    workers: Option<usize>,
    /// A coarse smoke run of the same campaign (mesh 1 mm, shear to 1.2 %),
    /// planned as its own jobs: seconds instead of a minute, for tests.
    #[arg(long)]
    coarse: bool,
}

/// The demo campaign, embedded (campaigns/demo.json).
pub const DEMO_SPEC: &str = include_str!("../../campaigns/demo.json");

/// Plans the embedded demo campaign, runs it (resuming what an earlier
/// demo left) and prints the aggregated table.
pub fn demo(a: DemoArgs) -> Result<()> {
    let spec = if a.coarse {
        let mut v: serde_json::Value = serde_json::from_str(DEMO_SPEC).expect("the embedded demo is JSON");
        v["name"] = "demo-coarse".into();
        v["base"] = serde_json::json!({ "mesh": { "size_m": 1e-3 }, "protocol": { "gamma_max": 0.012 } });
        CampaignSpec::from_json(&v.to_string())?
    } else {
        CampaignSpec::from_json(DEMO_SPEC)?
    };
    let jobs = expand(&spec)?;
    let r = Store::open(&a.db)?.plan(&spec, &jobs)?;
    println!(
        "{} campaign: {} jobs ({} new) in {}; running on {} workers",
        spec.name,
        jobs.len(),
        r.added,
        a.db.display(),
        a.workers.unwrap_or_else(available_cores)
    );
    run_cmd(RunArgs {
        db: DbArg { db: a.db.clone() },
        campaign: Some(spec.name.clone()),
        workers: a.workers,
        limit: None,
        shard: None,
        max_attempts: 3,
        lease: 120.0,
        quiet: false,
    })?;
    println!();
    aggregate(AggregateArgs {
        c: CampaignArg {
            db: DbArg { db: a.db },
            campaign: Some(spec.name),
        },
        format: Format::Table,
    })
}

/// `metagrain report`.
#[derive(Debug, Args)]
pub struct ReportArgs {
    #[command(flatten)]
    db: DbArg,
    /// Directory for the figures (SVG, PNG, CSV) and index.html.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
}

/// `metagrain picture`.
#[derive(Debug, Args)]
pub struct PictureArgs {
    #[command(flatten)]
    db: DbArg,
    /// The job's id (16 hex digits; `metagrain export` lists them).
    #[arg(long)]
    job: String,
    /// The SVG file to write.
    #[arg(long, value_name = "FILE")]
    svg: PathBuf,
}

/// Reruns one job of a store (its exact parameters) and draws the deformed
/// cell with its force network at the end of shear.
pub fn picture(a: PictureArgs) -> Result<()> {
    let store = Store::open_existing(&a.db.db)?;
    let canonical: Option<String> = store
        .conn()
        .query_row("SELECT params_json FROM jobs WHERE id = ?1", [&a.job], |r| r.get(0))
        .ok();
    let Some(canonical) = canonical else {
        return Err(Error::invalid(
            "--job",
            &a.job,
            "the id of a job of the store (see `metagrain export`)",
        ));
    };
    let params = crate::campaign::Job::params_of(&a.job, &canonical)?;
    let caption = crate::report::caption(&format!("job {}: ", a.job), &params);
    let mut svg = None;
    let o = crate::experiment::simulate(&params, &mut |pr| {
        if pr.is_last() {
            svg = Some(crate::report::network_svg(pr.scene, pr.contacts, &caption));
        }
    })?;
    match svg {
        Some(text) => write_atomic(&a.svg, text.as_bytes())?,
        None => {
            return Err(Error::Numerical(format!(
                "job {} ended before the end of shear: {:?}",
                a.job, o.flags
            )))
        }
    }
    println!("{}: G = {:.6} MPa, drawn to {}", a.job, o.g_pa * 1e-6, a.svg.display());
    Ok(())
}

pub fn report(a: ReportArgs) -> Result<()> {
    let store = Store::open_existing(&a.db.db)?;
    let figs = crate::report::report(&store, &a.out)?;
    for f in &figs {
        println!("{:<32} {}", f.name, f.status.join("; "));
    }
    println!("{} figures in {} (open index.html)", figs.len(), a.out.display());
    Ok(())
}

/// Parses `I/N`.
pub fn parse_shard(s: &str) -> Result<(u32, u32)> {
    let bad = || Error::invalid("--shard", s, "I/N with 0 <= I < N, e.g. 0/4");
    let (i, n) = s.split_once('/').ok_or_else(bad)?;
    let (i, n): (u32, u32) = (
        i.trim().parse().map_err(|_| bad())?,
        n.trim().parse().map_err(|_| bad())?,
    );
    if n == 0 || i >= n {
        return Err(bad());
    }
    Ok((i, n))
}

/// `N jobs`, with the sweep points they stand for when some stand for
/// several (uniform angles a symmetry period apart).
fn jobs_count(jobs: &[crate::campaign::Job]) -> String {
    let points: u64 = jobs.iter().map(|j| u64::from(j.weight)).sum();
    if points == jobs.len() as u64 {
        format!("{} jobs", jobs.len())
    } else {
        format!(
            "{} jobs ({points} sweep points: uniform angles a symmetry period apart are one job)",
            jobs.len()
        )
    }
}

pub fn plan(a: PlanArgs) -> Result<()> {
    let spec = CampaignSpec::from_file(&a.spec)?;
    let jobs = expand(&spec)?;
    if a.dry_run {
        // Each distinct grain (design, radius, mesh, order) meshed once for its DOFs.
        let mut dofs: std::collections::HashMap<String, usize> = Default::default();
        let mut by_size: std::collections::BTreeMap<usize, (usize, f64)> = Default::default();
        for j in &jobs {
            let p = &j.params;
            let key = serde_json::to_string(&(p.design, p.radius_m, p.mesh, p.order)).expect("serialises");
            let d = match dofs.get(&key) {
                Some(&d) => d,
                None => *dofs.entry(key).or_insert(grain_dofs(p)?),
            };
            let e = by_size.entry(p.layout()?.n_grains()).or_default();
            e.0 += 1;
            e.1 += estimated_cost_s(p, d);
        }
        let cost: f64 = by_size.values().map(|v| v.1).sum();
        println!("{}", jobs_count(&jobs));
        println!(
            "campaign {} ({} designs with the reference)",
            spec.name,
            spec.designs.len()
        );
        for (n, (count, c)) in &by_size {
            println!("  {n:>4} grains: {count:>6} jobs, about {} on one core", duration(*c));
        }
        println!(
            "estimated cost: {} on one core, {} on {} cores (priced on the paper campaigns run whole at model version 22, by size, DOFs and friction; a quasi-static job at its measured multiple of the dynamic one, version 25)",
            duration(cost),
            duration(cost / available_cores() as f64),
            available_cores()
        );
        return Ok(());
    }
    let mut store = Store::open(&a.db.db)?;
    let r = store.plan(&spec, &jobs)?;
    println!(
        "{} in campaign {}: {} added, {} already in {}",
        jobs_count(&jobs),
        spec.name,
        r.added,
        r.existing,
        a.db.db.display()
    );
    if let Some(note) = r.left_note() {
        println!("{note}");
    }
    Ok(())
}

/// A duration in s, min or h.
fn duration(s: f64) -> String {
    if s < 120.0 {
        format!("{s:.0} s")
    } else if s < 7200.0 {
        format!("{:.0} min", s / 60.0)
    } else {
        format!("{:.1} h", s / 3600.0)
    }
}

fn available_cores() -> usize {
    std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)
}

pub fn run_cmd(a: RunArgs) -> Result<()> {
    let shard = a.shard.as_deref().map(parse_shard).transpose()?;
    if !(a.lease.is_finite() && a.lease >= 0.3) {
        return Err(Error::invalid("--lease", a.lease, "a lease of at least 0.3 s"));
    }
    let opts = RunOptions {
        db: a.db.db,
        filter: Filter {
            campaign: a.campaign,
            shard,
        },
        workers: a.workers.unwrap_or_else(available_cores),
        limit: a.limit,
        max_attempts: a.max_attempts,
        lease_s: a.lease,
        quiet: a.quiet,
    };
    if let Some(c) = &opts.filter.campaign {
        check_campaign(&Store::open_existing(&opts.db)?, c)?;
    }
    install_ctrlc();
    let s = run(&opts)?;
    let c = s.counts;
    println!(
        "{}: {} completed here, {} failed attempts, {} released; store: {} done, {} failed, {} pending, {} running of {}",
        if s.stopped { "stopped" } else { "finished" },
        s.completed,
        s.failed_attempts,
        s.released,
        c.done,
        c.failed,
        c.pending,
        c.running,
        c.total()
    );
    if s.recovered > 0 {
        println!("released {} claims of processes that had stopped", s.recovered);
    }
    Ok(())
}

/// An error naming the store's campaigns unless `name` is one of them.
pub(super) fn check_campaign(store: &Store, name: &str) -> Result<()> {
    let n: i64 = store
        .conn()
        .query_row("SELECT COUNT(*) FROM campaigns WHERE name = ?1", [name], |r| r.get(0))?;
    if n == 0 {
        let names: Vec<String> = store
            .conn()
            .prepare("SELECT name FROM campaigns ORDER BY name")?
            .query_map([], |r| r.get(0))?
            .collect::<std::result::Result<_, _>>()?;
        return Err(Error::invalid(
            "--campaign",
            name,
            format!(
                "a campaign of the store: {}",
                if names.is_empty() {
                    "(none planned)".into()
                } else {
                    names.join(", ")
                }
            ),
        ));
    }
    Ok(())
}

pub fn status(s: StatusArgs) -> Result<()> {
    let a = s.c;
    let store = Store::open_existing(&a.db.db)?;
    if let Some(c) = &a.campaign {
        check_campaign(&store, c)?;
    }
    let mut stmt = store.conn().prepare(
        "SELECT campaign, jobs, pending, running, done, failed FROM campaign_status
         WHERE ?1 IS NULL OR campaign = ?1 ORDER BY campaign",
    )?;
    let rows: Vec<(String, i64, i64, i64, i64, i64)> = stmt
        .query_map([&a.campaign], |r| {
            Ok((r.get(0)?, r.get(1)?, r.get(2)?, r.get(3)?, r.get(4)?, r.get(5)?))
        })?
        .collect::<std::result::Result<_, _>>()?;
    println!(
        "{:<28} {:>7} {:>8} {:>8} {:>7} {:>7}  rate, ETA",
        "campaign", "jobs", "pending", "running", "done", "failed"
    );
    for (name, jobs, pending, running, done, failed) in rows {
        // Rate over the last hour of results of this campaign.
        let (recent, first): (i64, Option<f64>) = store.conn().query_row(
            "SELECT COUNT(*), MIN(r.finished_at) FROM results r JOIN campaign_jobs cj ON cj.job_id = r.job_id
             WHERE cj.campaign = ?1 AND r.finished_at > ?2",
            rusqlite::params![name, now_s() - 3600.0],
            |r| Ok((r.get(0)?, r.get(1)?)),
        )?;
        let rate = first.map(|f| recent as f64 / (now_s() - f).max(1.0));
        let eta = match rate {
            Some(r) if r > 0.0 && pending + running > 0 => format!(
                "{:.2} jobs/min, ETA {:.0} min",
                r * 60.0,
                (pending + running) as f64 / r / 60.0
            ),
            _ => "-".into(),
        };
        println!("{name:<28} {jobs:>7} {pending:>8} {running:>8} {done:>7} {failed:>7}  {eta}");
    }
    let mut stmt = store.conn().prepare(
        "SELECT j.id, j.lobes, j.amplitude_r, j.n_grains, j.attempts, j.last_error FROM jobs j
         WHERE j.state = 'failed' AND (?1 IS NULL OR EXISTS (SELECT 1 FROM campaign_jobs cj WHERE cj.job_id = j.id AND cj.campaign = ?1))
         ORDER BY j.id LIMIT 20",
    )?;
    let failed: Vec<(String, i64, f64, i64, i64, Option<String>)> = stmt
        .query_map([&a.campaign], |r| {
            Ok((r.get(0)?, r.get(1)?, r.get(2)?, r.get(3)?, r.get(4)?, r.get(5)?))
        })?
        .collect::<std::result::Result<_, _>>()?;
    if !failed.is_empty() {
        println!("\nfailed jobs (first 20; `metagrain retry` requeues them):");
        for (id, lobes, a, n, attempts, err) in failed {
            println!(
                "  {id} N_lobe={lobes} A={a} {n} grains, {attempts} attempts: {}",
                err.unwrap_or_default()
            );
        }
    }
    if !s.no_slurm {
        super::submit_cmd::print_submissions(&store, a.campaign.as_deref())?;
    }
    Ok(())
}

fn fmt_opt(x: Option<f64>, digits: usize) -> String {
    x.map_or("-".into(), |v| format!("{v:.digits$}"))
}

pub fn aggregate(a: AggregateArgs) -> Result<()> {
    let store = Store::open_existing(&a.c.db.db)?;
    let filter = Filter::campaign(a.c.campaign);
    if let Some(c) = &filter.campaign {
        check_campaign(&store, c)?;
    }
    let rows = ensemble(&store, &filter)?;
    match a.format {
        Format::Json => println!("{}", serde_json::to_string_pretty(&rows).expect("serialises")),
        Format::Csv => {
            println!("campaign,n_grains,columns,rows,orientation,friction,pressure_pa,mode,mesh_size_m,element_order,amplitude_r,lobes,n,n_valid,n_jobs,g_tilde_mean,g_tilde_sd,g_tilde_sem,g_mean_pa,anisotropy_mean");
            for r in &rows {
                println!(
                    "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
                    r.campaign,
                    r.n_grains,
                    r.columns,
                    r.rows,
                    r.orientation,
                    r.friction,
                    r.pressure_pa,
                    r.mode,
                    r.mesh_size_m,
                    r.element_order,
                    r.amplitude_r,
                    r.lobes,
                    r.n,
                    r.n_valid,
                    r.n_jobs,
                    r.g_tilde_mean,
                    r.g_tilde_sd.map_or(String::new(), |v| v.to_string()),
                    r.g_tilde_sem.map_or(String::new(), |v| v.to_string()),
                    r.g_mean_pa,
                    r.anisotropy_mean
                );
            }
        }
        Format::Table => {
            println!(
                "{:<20} {:>6} {:<8} {:>6} {:>5} {:>4} {:>5} {:>9} {:>8} {:>8} {:>10} {:>8}",
                "campaign", "grains", "orient.", "mu", "A", "N", "n", "<G~>", "sd", "sem", "<G> MPa", "aniso."
            );
            for r in &rows {
                println!(
                    "{:<20} {:>6} {:<8} {:>6} {:>5} {:>4} {:>5} {:>9.4} {:>8} {:>8} {:>10.5} {:>8.4}",
                    r.campaign,
                    r.n_grains,
                    r.orientation,
                    r.friction,
                    r.amplitude_r,
                    r.lobes,
                    format!("{}/{}", r.n_valid, r.n),
                    r.g_tilde_mean,
                    fmt_opt(r.g_tilde_sd, 4),
                    fmt_opt(r.g_tilde_sem, 4),
                    r.g_mean_pa * 1e-6,
                    r.anisotropy_mean
                );
            }
            if rows.is_empty() {
                println!("(no results yet: `metagrain run` computes them)");
            } else {
                println!(
                    "n: valid/usable sweep points (uniform angles a symmetry period apart are one job, counted for each); \
                     sd: spread over the orientations (the error bar); SQL: SELECT * FROM ensemble"
                );
            }
        }
    }
    Ok(())
}

pub fn export(a: ExportArgs) -> Result<()> {
    let store = Store::open_existing(&a.c.db.db)?;
    let filter = Filter::campaign(a.c.campaign);
    let (names, rows) = match a.what {
        What::Results => export_results(&store, &filter)?,
        What::Curves => export_curves(&store, &filter)?,
    };
    let text = match a.format {
        Format::Json => {
            let objs: Vec<serde_json::Map<String, serde_json::Value>> = rows
                .into_iter()
                .map(|r| names.iter().cloned().zip(r).collect())
                .collect();
            serde_json::to_string_pretty(&objs).expect("serialises") + "\n"
        }
        Format::Csv | Format::Table => {
            let mut s = names.join(",") + "\n";
            for r in rows {
                let cells: Vec<String> = r
                    .into_iter()
                    .map(|v| match v {
                        serde_json::Value::Null => String::new(),
                        serde_json::Value::String(t) => crate::io::csv_field(&t).into_owned(),
                        other => other.to_string(),
                    })
                    .collect();
                s.push_str(&cells.join(","));
                s.push('\n');
            }
            s
        }
    };
    match a.out {
        Some(p) => write_atomic(&p, text.as_bytes()),
        None => {
            print!("{text}");
            Ok(())
        }
    }
}

pub fn retry(a: CampaignArg) -> Result<()> {
    let mut store = Store::open_existing(&a.db.db)?;
    if let Some(c) = &a.campaign {
        check_campaign(&store, c)?;
    }
    let n = store.retry(&Filter::campaign(a.campaign))?;
    println!("{n} failed jobs requeued");
    Ok(())
}

pub fn merge(a: MergeArgs) -> Result<()> {
    for s in &a.shards {
        if !s.exists() {
            return Err(Error::invalid("shard", s.display(), "an existing shard store"));
        }
    }
    let mut store = Store::open(&a.into)?;
    let mut c = Default::default();
    for s in &a.shards {
        c = store.merge_from(s)?;
        println!("merged {}", s.display());
    }
    let c: crate::campaign::Counts = c;
    println!(
        "{}: {} done, {} failed, {} pending, {} running of {}",
        a.into.display(),
        c.done,
        c.failed,
        c.pending,
        c.running,
        c.total()
    );
    Ok(())
}
