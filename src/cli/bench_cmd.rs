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
}

/// `metagrain bench`.
pub fn bench(a: BenchArgs) -> Result<()> {
    let rows = crate::bench::fem(a.repeat)?;
    println!(
        "grain FE model at the default mesh (0.5 mm), dt = 4e-5 s; medians of {} runs, one thread",
        a.repeat
    );
    println!(
        "{:<12} {:>5} {:>7} {:>9} {:>8} {:>9} {:>9} {:>9} {:>11} {:>7} {:>9}",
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
        "solve ms"
    );
    for r in &rows {
        println!(
            "{:<12} {:>5} {:>7} {:>9} {:>8.2} {:>9.2} {:>9.2} {:>9.2} {:>11.2} {:>7.2} {:>9.3}",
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
            r.solve_s * 1e3
        );
    }
    if let Some(p) = a.json {
        write_atomic(
            &p,
            serde_json::to_string_pretty(&rows).expect("rows serialise").as_bytes(),
        )?;
    }
    Ok(())
}
