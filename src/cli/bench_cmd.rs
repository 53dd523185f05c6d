//! `metagrain bench`.

use std::path::PathBuf;

use clap::Args;

use crate::error::Result;
use crate::io::write_atomic;

/// Arguments of `metagrain bench`.
#[derive(Debug, Args)]
pub struct BenchArgs {
    /// Runs per timing; the median is reported.
    #[arg(long, default_value_t = 5)]
    repeat: usize,
    /// Also write the rows as JSON to FILE.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
    /// Also time `simulate` (peanuts, protocol defaults) on these named
    /// sizes, comma separated (e.g. 1,5,39; a 39-grain run takes about 5 s
    /// with the condensed solver and about 20 minutes with the direct one).
    #[arg(long, value_delimiter = ',', value_name = "SIZES")]
    simulate: Vec<usize>,
    /// With --simulate: the linear solvers to time, comma separated
    /// (condensed, direct); with both, the table gives direct / condensed.
    #[arg(long, value_delimiter = ',', value_name = "SOLVERS", default_value = "condensed")]
    solvers: Vec<super::simulate_cmd::SolverArg>,
    /// With --simulate: the quasi-static mode too (slow on packings: 39
    /// grains take about 35 s a run, 137 grains about 7 minutes).
    #[arg(long)]
    quasi_static: bool,
}

/// `metagrain bench`.
pub fn bench(a: BenchArgs) -> Result<()> {
    let machine = crate::bench::machine();
    println!("machine: {machine}");
    let rows = crate::bench::fem(a.repeat)?;
    println!(
        "grain FE model at the default mesh (0.5 mm), dt = 4e-5 s; medians of {} runs, one thread",
        a.repeat
    );
    println!(
        "{:<12} {:>5} {:>7} {:>9} {:>8} {:>9} {:>9} {:>9} {:>11} {:>7} {:>9} {:>9} {:>9} {:>6} {:>10} {:>6} {:>11} {:>6} {:>6} {:>10} {:>10} {:>6} {:>9} {:>9} {:>6}",
        "design",
        "order",
        "DOFs",
        "L nnz",
        "mesh ms",
        "assem ms",
        "symb ms",
        "factor ms",
        "simplic. ms",
        "ratio",
        "solve ms",
        "40 col ms",
        "40 row ms",
        "ratio",
        "40 load ms",
        "ratio",
        "40 step ms",
        "v21/v22",
        "reach",
        "Kx csc us",
        "Kx blk us",
        "ratio",
        "adv sse us",
        "adv us",
        "ratio"
    );
    for r in &rows {
        println!(
            "{:<12} {:>5} {:>7} {:>9} {:>8.2} {:>9.2} {:>9.2} {:>9.2} {:>11.2} {:>7.2} {:>9.3} {:>9.2} {:>9.2} {:>6.2} {:>10.2} {:>6.2} {:>11.2} {:>6.2} {:>6.2} {:>10.1} {:>10.1} {:>6.2} {:>9.1} {:>9.1} {:>6.2}",
            r.design,
            r.order,
            r.dofs,
            r.factor_nnz,
            r.mesh_s * 1e3,
            r.assemble_s * 1e3,
            r.symbolic_s * 1e3,
            r.factor_s * 1e3,
            r.factor_simplicial_s * 1e3,
            r.factor_simplicial_s / r.factor_s,
            r.solve_s * 1e3,
            r.batch_columns_s * 1e3,
            r.batch_rows_s * 1e3,
            r.batch_columns_s / r.batch_rows_s,
            r.batch_loads_s * 1e3,
            r.batch_rows_s / r.batch_loads_s,
            r.step_solves_s * 1e3,
            (r.batch_rows_s + r.batch_loads_s) / r.step_solves_s,
            r.reach_share,
            r.k_product_csc_s * 1e6,
            r.k_product_s * 1e6,
            r.k_product_csc_s / r.k_product_s,
            r.advance_portable_s * 1e6,
            r.advance_s * 1e6,
            r.advance_portable_s / r.advance_s
        );
    }
    let solvers: Vec<crate::experiment::LinearSolver> = a.solvers.iter().map(|s| s.solver()).collect();
    // A line on stderr as each run ends: a direct run takes hours.
    let mut run_line = |r: &crate::bench::SimulateRun| {
        let o = r.outcome;
        eprintln!(
            "bench: {} grains, {}, {}, run {} of {}: {:.1} s, {} + {} Newton iterations, G {:.6} MPa",
            r.grains,
            r.mode,
            r.solver,
            r.run,
            r.runs,
            o.wall_s,
            o.newton_iterations,
            o.discarded_newton_iterations,
            o.g_pa * 1e-6
        );
    };
    let sim = crate::bench::simulate(&a.simulate, a.quasi_static, &solvers, a.repeat.min(3), &mut run_line)?;
    if !sim.is_empty() {
        println!();
        println!(
            "simulate, peanuts (N=2, A=0.16), protocol defaults; median of {} runs, solvers interleaved",
            a.repeat.min(3)
        );
        println!(
            "{:>6} {:<12} {:<9} {:>8} {:>7} {:>12} {:>10} {:>9} {:>10} {:>10} {:>13}",
            "grains",
            "mode",
            "solver",
            "DOFs/gr",
            "steps",
            "Newton/step",
            "+discarded",
            "wall s",
            "ms/step",
            "G MPa",
            "direct/cond."
        );
        for r in &sim {
            if let Some(why) = &r.skipped {
                println!("{:>6} {:<12} {:<9} skipped: {why}", r.grains, r.mode, r.solver);
                continue;
            }
            println!(
                "{:>6} {:<12} {:<9} {:>8} {:>7} {:>12.2} {:>10.2} {:>9.2} {:>10.2} {:>10.5} {:>13}",
                r.grains,
                r.mode,
                r.solver,
                r.dofs_per_grain,
                r.steps,
                r.newton_per_step,
                r.discarded_per_step,
                r.wall_s,
                r.step_ms,
                r.g_pa * 1e-6,
                r.speedup.map_or("-".into(), |x| format!("{x:.1}"))
            );
        }
    }
    if let Some(p) = a.json {
        let v = serde_json::json!({ "machine": machine, "fem": rows, "simulate": sim });
        write_atomic(&p, serde_json::to_string_pretty(&v).expect("rows serialise").as_bytes())?;
    }
    Ok(())
}
