//! The `metagrain` command line: each subcommand parses its arguments,
//! calls one library function and prints. Units at this edge: lengths in
//! millimetres, angles in degrees, `A` in units of `R`; SI inside.

mod bench_cmd;
mod campaign_cmds;
mod geometry_cmds;
mod simulate_cmd;
mod study_cmd;
mod submit_cmd;

use clap::{Parser, Subcommand};

/// metagrain: finite-element virtual shear experiments on 2D rubber metagrains.
///
/// Units on the command line: lengths in mm, angles in degrees, the design
/// amplitude A in units of the grain radius R (A = 0.16 means 0.16 R).
/// Results are reported in SI units (Pa, N per metre of depth).
#[derive(Debug, Parser)]
#[command(name = "metagrain", version, about, long_about)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Mesh one grain and print its quality summary.
    Mesh(geometry_cmds::MeshArgs),
    /// Draw the shear cell: every grain with its void, the platen disks, the walls.
    Cell(geometry_cmds::CellArgs),
    /// Run one virtual shear experiment and print G (compression to P, then shear to gamma_max).
    Simulate(Box<simulate_cmd::SimulateArgs>),
    /// Time the solver's pieces (medians of repeated runs) and print a table.
    Bench(bench_cmd::BenchArgs),
    /// Plan and run the embedded demo campaign into demo.sqlite and print its table (resumes if run again).
    Demo(campaign_cmds::DemoArgs),
    /// Expand a campaign spec into jobs in the store (`--dry-run`: count and cost only).
    Plan(campaign_cmds::PlanArgs),
    /// Run the store's pending jobs with a pool of workers; resumable, Ctrl-C stops cleanly.
    Run(campaign_cmds::RunArgs),
    /// Jobs by state per campaign, failures with their errors, rate and ETA.
    Status(campaign_cmds::StatusArgs),
    /// Mean G~ with error bars per design and system size (the `ensemble` view).
    Aggregate(campaign_cmds::AggregateArgs),
    /// Results (with G~) or per-step curves as CSV or JSON.
    Export(campaign_cmds::ExportArgs),
    /// Requeue the failed jobs.
    Retry(campaign_cmds::CampaignArg),
    /// Merge shard stores into one, idempotently.
    Merge(campaign_cmds::MergeArgs),
    /// Run a campaign on a Slurm cluster: one job array of shards and a dependent merge job.
    Submit(submit_cmd::SubmitArgs),
    /// Draw the figures of PROTOCOL.md section 7 from a store (SVG, PNG, CSV, index.html).
    Report(campaign_cmds::ReportArgs),
    /// Numerical studies: `study accuracy` varies one knob at a time and tabulates G.
    Study(study_cmd::StudyArgs),
    /// Rerun one job of a store and draw its deformed cell with the contact-force network (SVG).
    Picture(campaign_cmds::PictureArgs),
}

/// A command whose reader has gone (`metagrain plan ... | head -1`) ends as
/// any Unix filter does, quietly killed by SIGPIPE, instead of panicking in
/// `println!` (the Rust runtime ignores the signal, so the write fails). The
/// store is safe either way: its writes are transactions, and the claims of a
/// process that has stopped are released by the next `run`.
fn restore_default_sigpipe() {
    #[cfg(unix)]
    // SAFETY: called first thing in `main`, before any other thread exists;
    // SIG_DFL is a valid disposition for SIGPIPE.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

/// Runs the command line; returns the process exit code.
pub fn main() -> std::process::ExitCode {
    restore_default_sigpipe();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Mesh(a) => geometry_cmds::mesh(a),
        Command::Cell(a) => geometry_cmds::cell(a),
        Command::Bench(a) => bench_cmd::bench(a),
        Command::Simulate(a) => simulate_cmd::simulate_cmd(*a),
        Command::Demo(a) => campaign_cmds::demo(a),
        Command::Plan(a) => campaign_cmds::plan(a),
        Command::Run(a) => campaign_cmds::run_cmd(a),
        Command::Status(a) => campaign_cmds::status(a),
        Command::Aggregate(a) => campaign_cmds::aggregate(a),
        Command::Export(a) => campaign_cmds::export(a),
        Command::Retry(a) => campaign_cmds::retry(a),
        Command::Merge(a) => campaign_cmds::merge(a),
        Command::Submit(a) => submit_cmd::submit(a),
        Command::Report(a) => campaign_cmds::report(a),
        Command::Picture(a) => campaign_cmds::picture(a),
        Command::Study(a) => study_cmd::study(a),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::ExitCode::from(2)
        }
    }
}
