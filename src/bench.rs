//! `metagrain bench`: timings of the pieces of the solver, as medians of
//! repeated runs, with ratios measured in the same run.

use std::time::Instant;

use crate::error::Result;
use crate::fem::sparse::{self, Cholesky, SolveWorkspace, Variant};
use crate::fem::{Damping, ElementOrder, GrainModel, Material};
use crate::geometry::{Design, GrainShape};
use crate::mesh::{GrainMesh, MeshParams};

/// One row of the FE benchmark: one design, one element order.
#[derive(Debug, Clone, serde::Serialize)]
pub struct FemRow {
    /// Design label.
    pub design: String,
    /// Element order (1 or 2).
    pub order: u32,
    /// Degrees of freedom of one grain.
    pub dofs: usize,
    /// Non-zeros of the Cholesky factor.
    pub factor_nnz: usize,
    /// Meshing (s).
    pub mesh_s: f64,
    /// Assembly of K and M (s).
    pub assemble_s: f64,
    /// Symbolic analysis (s).
    pub symbolic_s: f64,
    /// Numeric supernodal factorisation of the Newmark matrix (s).
    pub factor_s: f64,
    /// The same with the simplicial variant (s).
    pub factor_simplicial_s: f64,
    /// One solve with the factorisation (s).
    pub solve_s: f64,
    /// [`BATCH`] solves at once by faer's column-major solve (s).
    pub batch_columns_s: f64,
    /// The same by the row-major solve the step loop makes
    /// ([`Cholesky::solve_rows_in_factor_order`]) (s).
    pub batch_rows_s: f64,
    /// [`BATCH`] solves of loads on the outer boundary alone, the forward
    /// pass over the boundary's reach and a full backward pass
    /// ([`Cholesky::solve_rows_from_reach`]), as the correction made them
    /// up to model version 21 (s).
    pub batch_loads_s: f64,
    /// A step's two batch solves as the step loop makes them since model
    /// version 22: the free increments' forward pass, their boundary
    /// values by a backward pass over the reach, the loads' forward pass
    /// over the reach, and one backward pass of the difference (s). Up to
    /// version 21 the same solves took [`FemRow::batch_rows_s`] plus
    /// [`FemRow::batch_loads_s`].
    pub step_solves_s: f64,
    /// The boundary's reach: its share of the factor's values.
    pub reach_share: f64,
    /// `K x` over both triangles in compressed columns (s).
    pub k_product_csc_s: f64,
    /// `K x` as the step loop makes it, over the lower triangle of node
    /// blocks (s).
    pub k_product_s: f64,
    /// A dynamic step's advance of one grain's state and images
    /// ([`crate::fem::GrainStepper::advance_with_images`]: `K du` and one
    /// element-wise pass), the pass compiled for the build's baseline
    /// (SSE2 on `x86-64`) (s).
    pub advance_portable_s: f64,
    /// The same with the pass at the widest vector width this CPU has, as
    /// the step loop runs it (s). One grain's state is in cache here; a
    /// packing's 39 are not.
    pub advance_s: f64,
}

/// Right-hand sides of the batched solves: a 39-grain packing's, padded
/// to whole groups of eight as the step loop pads them.
pub const BATCH: usize = 40;

/// The machine a benchmark ran on: the CPU's model name (from
/// `/proc/cpuinfo`; "unknown CPU" elsewhere) and the logical CPUs this
/// process may use. Timings are comparable only on the same machine: the
/// paper campaigns, the same jobs and numbers, took 2.06 hours on one of
/// this workplace's 2-core machines and 1.42 on another (README,
/// "Benchmarks").
pub fn machine() -> String {
    let model = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split_once(':'))
                .map(|(_, m)| m.trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".to_string());
    let cpus = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    format!("{model}, {cpus} logical CPUs")
}

/// Median of `repeats` timings of `f` (s).
pub fn median_time(repeats: usize, mut f: impl FnMut()) -> f64 {
    let mut t: Vec<f64> = (0..repeats.max(1))
        .map(|_| {
            let s = Instant::now();
            f();
            s.elapsed().as_secs_f64()
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[t.len() / 2]
}

/// The FE benchmark: the donut and `A = 0.30, N_lobe = 42` at the default
/// mesh, both element orders, protocol `dt` and damping.
pub fn fem(repeats: usize) -> Result<Vec<FemRow>> {
    let mut rows = Vec::new();
    for design in [Design::DONUT, Design::new(42, 0.30)?] {
        let shape = GrainShape::with_default_radius(design);
        let params = MeshParams::default();
        let mut mesh = None;
        let mesh_s = median_time(repeats, || mesh = Some(GrainMesh::reference(&shape, &params)));
        let mesh = mesh.expect("ran")?;
        for order in [ElementOrder::Linear, ElementOrder::Quadratic] {
            let mat = Material::default();
            let mut model = None;
            let assemble_s = median_time(repeats, || model = Some(GrainModel::new(&mesh, order, &mat)));
            let model = model.expect("ran")?;
            let (dt, d) = (4e-5, Damping::default());
            let lower = model.combination_lower(1.0 + 2.0 * d.beta_s / dt, 4.0 / (dt * dt));
            let symbolic_s = median_time(repeats, || {
                let _ = sparse::analyse(&lower);
            });
            let factor_s = median_time(repeats, || {
                let _ = model.newmark_factor(dt, d);
            });
            let simplicial = sparse::analyse_variant(&lower, Variant::Simplicial)?;
            let factor_simplicial_s = median_time(repeats, || {
                let _ = Cholesky::factorize(simplicial.clone(), &lower);
            });
            let factor = model.newmark_factor(dt, d)?;
            let mut ws = SolveWorkspace::new(&factor.cholesky, 1);
            let b: Vec<f64> = (0..model.n_dofs()).map(|i| (i % 7) as f64).collect();
            let mut x = b.clone();
            let solve_s = median_time(repeats * 4, || {
                x.copy_from_slice(&b);
                factor.cholesky.solve_in_place(&mut x, &mut ws);
            });
            let chol = &factor.cholesky;
            let many: Vec<f64> = (0..model.n_dofs() * BATCH).map(|i| (i % 7) as f64).collect();
            let mut xs = many.clone();
            let mut ws_many = SolveWorkspace::new(chol, BATCH);
            let batch_columns_s = median_time(repeats * 2, || {
                xs.copy_from_slice(&many);
                chol.solve_many_in_factor_order(&mut xs, BATCH, &mut ws_many);
            });
            let batch_rows_s = median_time(repeats * 2, || {
                xs.copy_from_slice(&many);
                chol.solve_rows_in_factor_order(&mut xs, BATCH);
            });
            let outer = model.outer_dofs();
            let reach = chol.reach(&outer);
            let mut loads = vec![0.0; model.n_dofs() * BATCH];
            for (j, &d) in outer.iter().enumerate() {
                let i = chol.factor_position(d);
                for c in 0..BATCH {
                    loads[i * BATCH + c] = ((j + c) % 7) as f64 - 3.0;
                }
            }
            let batch_loads_s = median_time(repeats * 2, || {
                xs.copy_from_slice(&loads);
                chol.solve_rows_from_reach(&mut xs, BATCH, &reach);
            });
            let mut part = vec![0.0; model.n_dofs() * BATCH];
            let step_solves_s = median_time(repeats * 2, || {
                xs.copy_from_slice(&many);
                chol.forward_rows(&mut xs, BATCH, None);
                let rows = |r: &std::ops::Range<usize>| r.start * BATCH..r.end * BATCH;
                for r in reach.rows() {
                    part[rows(r)].copy_from_slice(&xs[rows(r)]);
                }
                chol.backward_rows(&mut part, BATCH, Some(&reach));
                for r in reach.rows() {
                    part[rows(r)].copy_from_slice(&loads[rows(r)]);
                }
                chol.forward_rows(&mut part, BATCH, Some(&reach));
                for r in reach.rows() {
                    xs[rows(r)].iter_mut().zip(&part[rows(r)]).for_each(|(a, l)| *a -= l);
                }
                chol.backward_rows(&mut xs, BATCH, None);
            });
            let (advance_portable_s, advance_s) = time_advance(&model, &factor, repeats * 20);
            let mut y = vec![0.0; model.n_dofs()];
            let k_product_csc_s = median_time(repeats * 20, || sparse::matvec(model.stiffness(), &b, &mut y));
            let k_product_s = median_time(repeats * 20, || model.stiffness_product(&b, &mut y));
            rows.push(FemRow {
                design: design.label(),
                order: order.as_int(),
                dofs: model.n_dofs(),
                factor_nnz: factor.cholesky.factor_nnz(),
                mesh_s,
                assemble_s,
                symbolic_s,
                factor_s,
                factor_simplicial_s,
                solve_s,
                batch_columns_s,
                batch_rows_s,
                batch_loads_s,
                step_solves_s,
                reach_share: reach.value_share(),
                k_product_csc_s,
                k_product_s,
                advance_portable_s,
                advance_s,
            });
        }
    }
    Ok(rows)
}

/// Medians of `repeats` advances of a grain's state and images
/// ([`crate::fem::GrainStepper::advance_with_images_at`]) at the baseline
/// width and at the widest, interleaved (s).
fn time_advance(model: &GrainModel, factor: &crate::fem::StepFactor, repeats: usize) -> (f64, f64) {
    use crate::fem::simd::Width;
    let n = model.n_dofs();
    let field = |scale: f64, k: usize| -> Vec<f64> { (0..n).map(|i| scale * ((i * k) % 11) as f64).collect() };
    let mut state = crate::fem::NewmarkState {
        u: field(1e-6, 3),
        v: field(1e-3, 5),
        a: field(1.0, 7),
    };
    let rule = factor.scheme.newmark_rule().expect("a Newmark factor");
    let mut images = crate::fem::StateImages::of(model, &state, &rule);
    let mut stepper = crate::fem::GrainStepper::new(model, factor);
    // An increment that keeps the state bounded over the repetitions: the
    // rates alternate under average acceleration.
    let du = field(1e-12, 2);
    let mut r = field(1e-3, 9);
    let (mut portable, mut widest) = (Vec::new(), Vec::new());
    for _ in 0..repeats.max(1) {
        for (width, times) in [(Width::Portable, &mut portable), (Width::widest(), &mut widest)] {
            let s = Instant::now();
            stepper.advance_with_images_at(width, &mut state, &mut images, &du, &mut r, None);
            times.push(s.elapsed().as_secs_f64());
        }
    }
    let median = |t: &mut Vec<f64>| {
        t.sort_by(f64::total_cmp);
        t[t.len() / 2]
    };
    (median(&mut portable), median(&mut widest))
}

/// One row of the simulation benchmark.
#[derive(Debug, Clone, serde::Serialize)]
pub struct SimulateRow {
    /// Number of grains.
    pub grains: usize,
    /// Design label.
    pub design: String,
    /// `dynamic` or `quasi_static`.
    pub mode: String,
    /// `condensed` or `direct`.
    pub solver: String,
    /// DOFs per grain.
    pub dofs_per_grain: usize,
    /// Steps of the run.
    pub steps: usize,
    /// Mean Newton iterations per step (of the recorded steps).
    pub newton_per_step: f64,
    /// Mean Newton iterations per step of the attempts that failed and
    /// were made again ([`crate::experiment::Outcome::discarded_newton_iterations`]).
    pub discarded_per_step: f64,
    /// Wall time of the whole run, median (s).
    pub wall_s: f64,
    /// Time per step, median run (ms).
    pub step_ms: f64,
    /// G of the run (Pa).
    pub g_pa: f64,
    /// Direct wall time over condensed wall time, same size and mode, measured in the same run.
    pub speedup: Option<f64>,
    /// Why there is no run (a refused size, or the failure's diagnostic).
    pub skipped: Option<String>,
}

/// One run of the simulation benchmark as it ends (for progress: a
/// direct run of 39 or 137 grains takes hours).
pub struct SimulateRun<'a> {
    pub grains: usize,
    /// `dynamic` or `quasi_static`.
    pub mode: &'a str,
    /// `condensed` or `direct`.
    pub solver: &'a str,
    /// This run's number, from 1, and how many the row takes.
    pub run: usize,
    pub runs: usize,
    pub outcome: &'a crate::experiment::Outcome,
}

/// `metagrain simulate` at the protocol defaults for each named size in
/// `grains` (peanuts, uniform theta = 0), in each mode (`quasi_static`
/// adds the quasi-static mode) and with each linear solver, `repeats` runs
/// each, the solvers' runs interleaved so that both see the same machine;
/// `progress` is told of each run as it ends.
pub fn simulate(
    grains: &[usize],
    quasi_static: bool,
    solvers: &[crate::experiment::LinearSolver],
    repeats: usize,
    progress: &mut dyn FnMut(&SimulateRun),
) -> Result<Vec<SimulateRow>> {
    use crate::experiment::{simulate, LinearSolver, Mode, SimulationParams};
    use crate::geometry::CellLayout;
    let solver_name = |s: LinearSolver| match s {
        LinearSolver::Condensed => "condensed",
        LinearSolver::Direct => "direct",
    };
    let mut rows = Vec::new();
    let modes: Vec<Mode> = if quasi_static {
        vec![SimulationParams::new(Design::peanut(), 1, 1).mode, Mode::QUASI_STATIC]
    } else {
        vec![SimulationParams::new(Design::peanut(), 1, 1).mode]
    };
    for &n in grains {
        let layout = CellLayout::named(n, crate::geometry::DEFAULT_RADIUS_M)?;
        for &mode in &modes {
            let mut p = SimulationParams::new(Design::peanut(), layout.columns, layout.rows);
            p.mode = mode;
            let mode_name = match mode {
                Mode::Dynamic { .. } => "dynamic",
                Mode::QuasiStatic { .. } => "quasi_static",
            };
            let label = p.design.label();
            let mut runs: Vec<Vec<crate::experiment::Outcome>> = vec![Vec::new(); solvers.len()];
            let mut skipped = None;
            let repeats = repeats.max(1);
            'repeat: for run in 1..=repeats {
                for (k, &solver) in solvers.iter().enumerate() {
                    p.newton.linear_solver = solver;
                    match simulate(&p, &mut |_| {}) {
                        Ok(o) => {
                            progress(&SimulateRun {
                                grains: n,
                                mode: mode_name,
                                solver: solver_name(solver),
                                run,
                                runs: repeats,
                                outcome: &o,
                            });
                            runs[k].push(o);
                        }
                        // A refused size or a run that fails (with its
                        // diagnostic) is a row that says why, not the end
                        // of the benchmark.
                        Err(e) => {
                            skipped = Some(e.to_string());
                            break 'repeat;
                        }
                    }
                }
            }
            let mut condensed_wall = None;
            for (k, &solver) in solvers.iter().enumerate() {
                let mut rs = std::mem::take(&mut runs[k]);
                rs.sort_by(|a, b| a.wall_s.total_cmp(&b.wall_s));
                // The median run; none when the size was refused or failed.
                let o = rs.get(rs.len() / 2);
                if let (LinearSolver::Condensed, Some(o)) = (solver, o) {
                    condensed_wall = Some(o.wall_s);
                }
                let per_step = |x: f64| o.map_or(0.0, |o| x / o.steps.max(1) as f64);
                rows.push(SimulateRow {
                    grains: n,
                    design: label.clone(),
                    mode: mode_name.into(),
                    solver: solver_name(solver).into(),
                    dofs_per_grain: o.map_or(0, |o| o.dofs_per_grain),
                    steps: o.map_or(0, |o| o.steps),
                    newton_per_step: per_step(o.map_or(0.0, |o| o.newton_iterations as f64)),
                    discarded_per_step: per_step(o.map_or(0.0, |o| o.discarded_newton_iterations as f64)),
                    wall_s: o.map_or(0.0, |o| o.wall_s),
                    step_ms: per_step(o.map_or(0.0, |o| 1e3 * o.steps_s)),
                    g_pa: o.map_or(f64::NAN, |o| o.g_pa),
                    speedup: match (solver, condensed_wall, o) {
                        (LinearSolver::Direct, Some(c), Some(o)) => Some(o.wall_s / c),
                        _ => None,
                    },
                    skipped: if o.is_none() { skipped.clone() } else { None },
                });
            }
        }
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::experiment::LinearSolver;

    /// The simulation benchmark tells of every run as it ends, in order,
    /// and its row is the median of those runs.
    #[test]
    fn the_simulation_benchmark_reports_each_run() {
        let mut seen: Vec<(usize, String, String, usize, usize, f64)> = Vec::new();
        let rows = simulate(&[1], false, &[LinearSolver::Condensed], 3, &mut |r| {
            seen.push((
                r.grains,
                r.mode.into(),
                r.solver.into(),
                r.run,
                r.runs,
                r.outcome.wall_s,
            ));
        })
        .unwrap();
        let runs: Vec<usize> = seen.iter().map(|s| s.3).collect();
        assert_eq!(runs, [1, 2, 3]);
        assert!(seen
            .iter()
            .all(|s| s.0 == 1 && s.1 == "dynamic" && s.2 == "condensed" && s.4 == 3));
        let mut walls: Vec<f64> = seen.iter().map(|s| s.5).collect();
        walls.sort_by(f64::total_cmp);
        assert_eq!(rows.len(), 1);
        assert_eq!(rows[0].wall_s, walls[1]);
    }
}
