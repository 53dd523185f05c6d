//! `metagrain submit`: a campaign as a Slurm job array of shards and a
//! dependent merge job (see `campaign::slurm`).

use std::path::{Path, PathBuf};

use clap::Args;

use crate::campaign::slurm::{self, Layout, ScriptInput, SlurmSettings};
use crate::campaign::{expand, CampaignSpec, Filter, ProcessId, Store, Submission};
use crate::error::{Error, Result};
use crate::io::write_atomic;

/// `metagrain submit`.
#[derive(Debug, Args)]
pub struct SubmitArgs {
    /// A campaign spec (planned into --db first) or a campaign store.
    spec_or_db: PathBuf,
    /// The store a spec is planned into (default metagrain.sqlite); not with a store argument.
    #[arg(long, value_name = "FILE")]
    db: Option<PathBuf>,
    /// With a store argument: only this campaign's jobs (default: every job of the store).
    #[arg(long)]
    campaign: Option<String>,
    /// Split the jobs into N shards (by job id), one array task each.
    #[arg(long, value_name = "N")]
    shards: u32,
    /// At most M array tasks at once.
    #[arg(long, value_name = "M")]
    max_parallel: Option<u32>,
    /// Slurm partition.
    #[arg(long, value_name = "P")]
    partition: Option<String>,
    /// Time limit of each array task.
    #[arg(long, value_name = "HH:MM:SS")]
    time: Option<String>,
    /// Cores per array task (its `metagrain run --workers`).
    #[arg(long, value_name = "C", default_value_t = 1)]
    cpus_per_task: u32,
    /// Submit both jobs held: `scontrol release ID` starts them.
    #[arg(long)]
    hold: bool,
    /// Plan and write the scripts (under STORE.slurm/dry-run/) but submit nothing.
    #[arg(long)]
    dry_run: bool,
}

/// Whether `path` is an SQLite file (by its header).
fn is_store(path: &Path) -> bool {
    use std::io::Read;
    let mut head = [0u8; 16];
    std::fs::File::open(path)
        .and_then(|mut f| f.read_exact(&mut head))
        .is_ok_and(|()| &head == b"SQLite format 3\0")
}

fn absolute(p: &Path) -> Result<PathBuf> {
    std::fs::canonicalize(p).map_err(|e| Error::io(p, e))
}

pub fn submit(a: SubmitArgs) -> Result<()> {
    let settings = SlurmSettings {
        shards: a.shards,
        max_parallel: a.max_parallel,
        partition: a.partition.clone(),
        time: a.time.clone(),
        cpus_per_task: a.cpus_per_task,
        hold: a.hold,
    };
    settings.validate()?;
    if !a.spec_or_db.exists() {
        return Err(Error::invalid(
            "SPEC_OR_DB",
            a.spec_or_db.display(),
            "an existing campaign spec (JSON) or campaign store (SQLite)",
        ));
    }
    if !a.dry_run && !slurm::have("sbatch") {
        return Err(Error::invalid(
            "submit",
            "sbatch not found on PATH",
            "a Slurm login node (or --dry-run to write the scripts only)",
        ));
    }
    if !a.dry_run {
        slurm::controller_answers()?;
    }
    // The store and the campaign, planning a spec first.
    let (db, campaign) = if is_store(&a.spec_or_db) {
        if let Some(db) = &a.db {
            return Err(Error::invalid(
                "--db",
                db.display(),
                "no --db when SPEC_OR_DB is already a store",
            ));
        }
        (a.spec_or_db.clone(), a.campaign.clone())
    } else {
        if let Some(c) = &a.campaign {
            return Err(Error::invalid(
                "--campaign",
                c,
                "no --campaign with a spec (its name is the campaign)",
            ));
        }
        let spec = CampaignSpec::from_file(&a.spec_or_db)?;
        let jobs = expand(&spec)?;
        let db = a.db.clone().unwrap_or_else(|| PathBuf::from("metagrain.sqlite"));
        let r = Store::open(&db)?.plan(&spec, &jobs)?;
        println!(
            "planned {} jobs of campaign {} into {} ({} new)",
            jobs.len(),
            spec.name,
            db.display(),
            r.added
        );
        if let Some(note) = r.left_note() {
            println!("{note}");
        }
        (db, Some(spec.name))
    };
    let db = absolute(&db)?;
    let mut store = Store::open_existing(&db)?;
    if let Some(c) = &campaign {
        super::campaign_cmds::check_campaign(&store, c)?;
    }

    // No second submission beside a live one: its merge would race ours.
    if !a.dry_run {
        if let Some(last) = store.submissions(campaign.as_deref())?.last() {
            for id in [&last.array_job_id, &last.merge_job_id] {
                if let Some(states) = slurm::job_states(id) {
                    if slurm::any_active(&states) {
                        return Err(Error::invalid(
                            "submit",
                            format!("submission {} (job {id}: {})", last.id, slurm::summarize(Some(&states))),
                            format!(
                                "no live submission of this campaign: wait for it or `scancel {} {}`",
                                last.array_job_id, last.merge_job_id
                            ),
                        ));
                    }
                }
            }
        }
    }

    // Fold in what earlier submissions delivered (idempotent), release dead local claims.
    let root_layout = Layout::new(&db, None);
    let delivered = root_layout.inbox_shards()?;
    for s in &delivered {
        store.merge_from(s)?;
    }
    if !delivered.is_empty() {
        println!(
            "merged {} finished shards from {}",
            delivered.len(),
            root_layout.inbox.display()
        );
    }
    store.recover(&ProcessId::current())?;

    // The shards that still have pending jobs.
    let pending = store.pending_by_shard(&Filter::campaign(campaign.clone()), settings.shards)?;
    let tasks: Vec<u32> = pending.iter().map(|&(i, _)| i).collect();
    let jobs: usize = pending.iter().map(|&(_, n)| n).sum();
    let all = store.counts(&Filter::campaign(campaign.clone()))?;
    let what = campaign
        .as_deref()
        .map_or("the store".to_string(), |c| format!("campaign {c}"));
    if tasks.is_empty() {
        println!(
            "nothing to submit: {what} has {} done, {} failed, {} running, 0 pending of {}{}",
            all.done,
            all.failed,
            all.running,
            all.total(),
            if all.failed > 0 {
                " (`metagrain retry` requeues the failed)"
            } else {
                ""
            }
        );
        return Ok(());
    }
    if all.running > 0 {
        println!(
            "note: {} jobs of {what} are running outside Slurm (a local `metagrain run`): they are not submitted",
            all.running
        );
    }

    let id = if a.dry_run { 0 } else { store.next_submission_id()? };
    let layout = Layout::new(&db, (!a.dry_run).then_some(id));
    layout.create()?;
    for &i in &tasks {
        store.write_subset(
            &layout.seed(i),
            &Filter {
                campaign: campaign.clone(),
                shard: Some((i, settings.shards)),
            },
        )?;
    }
    let metagrain = std::env::current_exe().map_err(|e| Error::Store(format!("the metagrain executable: {e}")))?;
    let command_line = slurm::shell_line(&std::env::args().collect::<Vec<_>>());
    let input = ScriptInput {
        metagrain: &metagrain,
        db: &db,
        campaign: campaign.as_deref(),
        layout: &layout,
        id,
        tasks: &tasks,
        jobs,
        settings: &settings,
        command_line: &command_line,
    };
    let array_path = layout.submission.join("array.sbatch");
    write_atomic(&array_path, slurm::array_script(&input).as_bytes())?;
    let array_args = slurm::array_sbatch_args(&input);
    println!(
        "{} pending jobs of {what} in {} shard tasks ({} of {}), scripts in {}",
        jobs,
        tasks.len(),
        slurm::task_ranges(&tasks),
        settings.shards,
        layout.submission.display()
    );
    if a.dry_run {
        let merge_path = layout.submission.join("merge.sbatch");
        write_atomic(&merge_path, slurm::merge_script(&input, "ARRAY_JOB_ID").as_bytes())?;
        println!("dry run: nothing submitted. The commands would be:");
        println!("  sbatch {}", slurm::shell_line(&array_args));
        println!(
            "  sbatch {}",
            slurm::shell_line(&slurm::merge_sbatch_args(&input, "ARRAY_JOB_ID"))
        );
        return Ok(());
    }
    let array_job = slurm::sbatch(&array_args)?;
    let merge_path = layout.submission.join("merge.sbatch");
    write_atomic(&merge_path, slurm::merge_script(&input, &array_job).as_bytes())?;
    let merge = slurm::sbatch(&slurm::merge_sbatch_args(&input, &array_job));
    let merge_job = merge.as_ref().map(String::clone).unwrap_or_default();
    store.record_submission(&Submission {
        id,
        campaign: campaign.clone(),
        submitted_at: String::new(),
        shard_count: i64::from(settings.shards),
        tasks: slurm::task_ranges(&tasks),
        jobs: jobs as i64,
        array_job_id: array_job.clone(),
        merge_job_id: merge_job.clone(),
        directory: layout.submission.display().to_string(),
        command_line,
    })?;
    if let Err(e) = merge {
        return Err(Error::Slurm(format!(
            "the array job {array_job} is submitted but its merge job is not ({e}); when it ends, merge by hand: \
             metagrain merge {}/*.sqlite --into {}",
            slurm::shell_quote(&layout.inbox.to_string_lossy()),
            slurm::shell_quote(&db.to_string_lossy())
        )));
    }
    println!(
        "submission {id}: array job {array_job} (tasks {}), merge job {merge_job} after it{}",
        slurm::task_ranges(&tasks),
        if settings.hold {
            "; both held: scontrol release them"
        } else {
            ""
        }
    );
    println!(
        "follow it with: metagrain status --db {}",
        slurm::shell_quote(&db.to_string_lossy())
    );
    Ok(())
}

/// The Slurm lines of `metagrain status`: the latest submissions and their jobs' states.
pub fn print_submissions(store: &Store, campaign: Option<&str>) -> Result<()> {
    let subs = store.submissions(campaign)?;
    if subs.is_empty() {
        return Ok(());
    }
    println!("\nSlurm submissions (latest last):");
    for s in subs.iter().skip(subs.len().saturating_sub(3)) {
        let arr = slurm::job_states(&s.array_job_id);
        let mer = slurm::job_states(&s.merge_job_id);
        println!(
            "  {} at {}: {} jobs in shards {} of {}; array {}: {}; merge {}: {}",
            s.id,
            s.submitted_at,
            s.jobs,
            s.tasks,
            s.shard_count,
            s.array_job_id,
            slurm::summarize(arr.as_deref()),
            s.merge_job_id,
            slurm::summarize(mer.as_deref()),
        );
    }
    Ok(())
}
