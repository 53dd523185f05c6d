//! The virtual shear experiment (PROTOCOL.md sections 3 to 5): compression
//! of the cell to the pressure `P`, then shear at constant volume to
//! `gamma_max`, in dynamic or quasi-static mode; the measurements and the
//! result. The one place where the physics meets a job's parameters.

mod anderson;
mod outcome;
mod params;
mod scene;
mod solver;

pub use outcome::{pair_forces, Body, Flag, Outcome, StepRecord};
pub use params::{LinearSolver, Mode, NewtonParams, NumericalSettings, Preset, Protocol, SimulationParams};
pub use scene::{scheme, DesignData, Grain, Scene};
pub use solver::{ContactForce, PlatenDrive, StepReport, StepSolver};

use solver::{IncrementLoad, RigidMotion, SLIP_COUPLING_MU};
use std::sync::Arc;
use std::time::Instant;

/// The versions of the model's numbers, a log kept in one sequence: each
/// change that alters a result for the same parameters takes the next
/// number, and each mode's version ([`model_version`]) is the last number
/// of a change that altered that mode's results. It is part of every job's
/// id, so that a store never mixes results of two versions under one id,
/// and a change to one mode leaves the other's jobs, ids and results as
/// they are. Up to 22 every entry was both modes' version.
/// 2: the damped top platen in compression, Newton tolerance 1e-7 h.
/// 3: frozen stick forces held within 1.5 mu lambda at mu >= 0.05 (results
/// at lower friction are unchanged from 2).
/// 4: Newton stops on the residual alone, takes full steps through
/// active-set changes (dynamic mode), freezes stick/slip states near the
/// solution; G moves within the Newton tolerance (1e-5 relative). The fit
/// counts a point on its threshold up to round-off (quasi-static G of the
/// donut 0.3024 -> 0.3064 MPa: the point at gamma = 0.005 now always in).
/// 5: a step's first linearisation keeps the last step's contacts closed
/// (39 peanuts: 4.8 -> 3.2 Newton iterations per step, G within 5e-5).
/// 6: quasi-static packings: the rigid modes' regularisation lowered at
/// each proximal repetition, a secant predictor for strain increments and
/// increments cut back on failure; the segment guess follows a master
/// grain's rigid rotation; C ordered by AMD on its column groups (dynamic
/// `G` unchanged to the printed digits).
/// 7: the warm-started first linearisation keeps the last step's stick/slip
/// states too; Newton solves for the boundary nodes near a contact alone
/// and detection visits the contacts found within `0.1 h` at the end of the
/// step before (checked by a detection over every node at convergence);
/// contacts in id order (dynamic `G` within 3e-6; quasi-static packings
/// take other equally converged paths, within their proximal tolerance).
/// 8: a dynamic step's right-hand side from the state's images `K u`,
/// `K v`, `M v`, `M a`, advanced by one product with `K` (trajectories
/// move within their round-off envelope, 1e-10 relative in 2000 steps;
/// `G` and Newton counts unchanged on 1, 5 and 39 peanuts); C assembled in
/// its elimination order; at friction of 0.05 and above, an increment
/// larger than 10 residuals (a nearly singular non-symmetric tangent) is
/// taken on the symmetric tangent instead.
/// 9: `K x` over the lower triangle of 2x2 node blocks, the grains' factor
/// analysed on its pattern put in AMD order beforehand (its solves permute
/// nothing), the hold's strain energy from the image `K u` (trajectories
/// move by round-off: five peanuts' `G` by 8e-12 relative); a sliding
/// contact's friction coupling folded into its normal column, and in
/// dynamic mode below mu = 0.05 in the tangent too (Cholesky of C's
/// symmetric part and one step of refinement): Newton converges
/// quadratically there (39 peanuts 3462 -> 2952 iterations), `G` unchanged
/// to the printed digits on 1, 5, 39 peanuts and at mu 0.5 and 0.9.
/// 10: at friction of 0.05 and above, C's LU factorisation eliminates its
/// columns in the order of AMD on the column groups' graph of `C^T C`
/// instead of faer's COLAMD (round-off: `G` of five N=4 grains at mu 0.5
/// and 0.9 and of 39 at mu 0.5 within 4e-11 relative, Newton counts
/// unchanged; below mu 0.05 nothing changed, bit for bit).
/// 11: quasi-static mode: the grains' deformation regularised by
/// `c0 = 1e5` instead of 1e7 (the rigid modes' schedule unchanged in
/// 1/s^2), the proximal repetitions far from equilibrium solved to 100
/// times the Newton tolerance (quasi-static `G` within 6e-4 at low
/// friction); at friction of 0.05 and above the repetitions of an
/// increment commit trial tangential forces, one backward-Euler step of
/// the friction law (quasi-static `G` of five grains at mu 0.5 and 0.9
/// moved by up to a factor 3, towards the slow dynamic runs' values);
/// quasi-static compressions check for a collapse at every increment, and
/// in either mode a compression step that fails on a collapsed packing
/// ends the run flagged `Collapsed` instead of failing it; dynamic runs
/// that do not collapse unchanged, bit for bit.
/// 12: the dynamic compression's platen dashpot is a fraction of critical
/// damping on the platen's mass plus half the grains' (the packing's
/// fundamental vertical mode) instead of the platen's alone: fewer hold
/// steps on tall packings (39 peanuts 595 -> 520 compression steps, 137
/// 1040 -> 685), and each packing settles in its equilibrium by another
/// path (`G` moved by 0.2 to 0.5 % on 39 and 137 grains, 1.8 % on five
/// peanuts, 4e-6 on one donut); quasi-static runs unchanged. A shear step
/// that fails on a collapsed packing ends the run flagged `Collapsed`
/// (with no `G`) instead of failing it.
/// 13: the penalty law's kink smoothed over a band of 1e-8 `h` instead of
/// 1e-7 (fewer third Newton iterations a step: 39 peanuts 2755 -> 2528,
/// 137 peanuts 5007 -> 4487; dynamic `G` within 1e-5 on 1, 5, 39 and 137
/// peanuts and 39 grains at mu 0.5; five peanuts quasi-static 3e-4); the
/// dynamic compression's equilibrium also asks for the packing's force on
/// the platen within `equilibrium_force_rel` (1e-4) of the load, so that a
/// ringing platen at a turning point (at rest for an instant) no longer
/// passes for one at rest.
/// 14: quasi-static mode mixes the Newton iterates of one active set
/// (Anderson mixing of depth 3, a mixed step that does not lower the
/// residual replaced by the plain Newton step): five peanuts 15148 ->
/// 11352 Newton iterations; quasi-static `G` moves within what the proximal
/// tolerance leaves (up to 6e-4); dynamic results unchanged bit for bit.
/// 15: a uniform angle is reduced modulo the design's symmetry period
/// `360 / N_lobe` before its grains are placed (the reference mesh rotated
/// by the reduced angle): angles a period apart are one simulation, one
/// job of a campaign, weighted by the angles it stands for. Uniform runs at
/// an angle of a period or more moved by the mesh's rotation (see the
/// README, "Orientations and symmetry"); every other run unchanged, bit for
/// bit. A step that fails where a grain's void crosses itself ends the run
/// flagged `Collapsed` instead of failing it (five grains of `N_lobe = 12`,
/// `A = 0.30`, quasi-static), as one on a collapsed packing did.
/// 16: a dynamic step's Newton iteration starts from the last step's
/// boundary increments (the boundary moving on at its velocity) instead of
/// the increments under the last contact forces held, and its first
/// linearisation no longer keeps the last step's contacts closed and their
/// stick/slip states: 39 peanuts 2528 -> 2163 Newton iterations, 39 grains
/// of `N_lobe = 4` at `mu_p = 0.5` 4165 -> 2165; `G` within 2e-5 at the
/// default friction, 2.3e-4 at 0.5 (another solution within the stick/slip
/// hysteresis). Quasi-static mode unchanged.
/// 17: a dynamic step's Newton increments after its first solve through
/// the factorisation of the contact matrix `C` made in an earlier
/// iteration of the step, bordered with the terms the active set gained
/// and lost since (a tangent a little off, solved exactly; a step on it
/// that contracts too little is made again on a fresh `C`): 39 peanuts
/// 2163 -> 2305 Newton iterations in 0.94 of the time, 39 grains of
/// `N_lobe = 4` at `mu_p = 0.5` in 0.83; `G` within 1e-5 (the same
/// converged steps within the Newton tolerance). Quasi-static mode
/// unchanged.
/// 18: below a friction of 0.05 the dynamic compression steps at twice the
/// shear's time step (`Protocol::compression_dt_factor`), with a second
/// factorisation of the design, at most 8e-5 s unless `dt` is longer: 39
/// peanuts 1036 -> 776 steps (compression 520 -> 260) in 0.79 of the time,
/// 137 peanuts 1705 -> 1305 in 0.85; `G` the same to six digits on 39
/// grains and to 6e-5 on 137 at the default friction (1 and 5 grains
/// within 5e-5). At and above 0.05 unchanged, and quasi-static mode and
/// runs at `dt = 8e-5 s`.
/// 19: the dynamic compression steps at four times the shear's time step
/// (at most 1.6e-4 s unless `dt` is longer) at every friction, by
/// Newmark's rule with numerical damping, `gamma_N = 0.6` and `beta_N =
/// 0.3025` (`Protocol::compression_gamma_n`); the shear steps as before
/// by average acceleration. 39 peanuts 776 -> 646 steps, 137 peanuts
/// 1305 -> 1105, 39 grains at mu_p 0.5 889 -> 614; `G` within 1.5e-4 on
/// every packing measured (README, "Compression time step and rule").
/// Above 10 kPa the compression's factor shrinks in proportion to the
/// pressure, to 1 (`COMPRESSION_DT_PRESSURE_PA`).
/// 20: the grains' batched solves (each step's contact-free increments and
/// the contact forces' responses) of packings of eight grains or more by
/// metagrain's own row-major solve with the grain factor
/// (`Cholesky::solve_rows_in_factor_order`: the batch's values of one row
/// contiguous, no fused multiply-add) instead of faer's column-major one:
/// round-off (its sums in another order), the same converged steps within
/// the Newton tolerance; 39 peanuts 2124 -> 2125 Newton iterations, 137
/// peanuts 4128 -> 4126, `G` within 3e-11 on 39 and 137 peanuts and on 39
/// grains of `N_lobe = 42` and of `N_lobe = 4` at `mu_p = 0.5`
/// (docs/performance-history.md, "Version 20 (2026-12-22): where it
/// stood"). Packings of fewer than eight grains are solved as before:
/// their runs unchanged, bit for bit.
/// 21: the dynamic compression's steps below `mu_p = 0.05` solved to ten
/// times the Newton tolerance (`COMPRESSION_NEWTON_FACTOR`): the
/// compressed packing moves within the looser tolerance, `G` by about
/// 1e-5 (39 peanuts 0.094431 MPa both, 137 peanuts +1.4e-5); high
/// friction and quasi-static mode unchanged, bit for bit.
/// 22: a batch of eight grains or more (39 and 137) solves a step's
/// increments as `du = L^-T (L^-1 r - L^-1 B^T f)`, one backward pass of
/// the difference, instead of `L^-T L^-1 r - L^-T L^-1 B^T f`; the free
/// increments' boundary values come from a backward pass over the outer
/// boundary's reach (the rounding of `du` differs in its last bits). A
/// job per design, seed 1, side by side with version 21: `G` within
/// 4.4e-8 relative on six 39-grain and five 137-grain designs, 1.8e-6 on
/// 137 donuts (a poor fit, `R^2` 0.58); six 137-grain jobs in 0.967 of
/// the time, six 39-grain ones in 0.944. One and five grains (a batch
/// solved by faer in place) and every quasi-static run of them unchanged,
/// bit for bit.
/// 23 (quasi-static mode only): below `mu_p = 0.05`, a round of a solve
/// that follows a correction of the contact states is solved to 1000
/// times the Newton tolerance, and to the tolerance once its states hold
/// (`LOOSE_ROUND` in the step solver): 39 peanuts from 44 736 and 6366
/// Newton iterations (counted, and in failed attempts) to 31 385 and
/// 6111, `G` the same to six digits (0.132439 MPa). Dynamic mode
/// unchanged, bit for bit: its version stays 22.
/// 24 (quasi-static mode only): below `mu_p = 0.05`, a solve holds its
/// contacts' geometry linearised until its contact states hold, then a
/// tight solve goes on with the exact geometry, a loose one ends there
/// (the step solver's `Linearised`): five peanuts from 10 232 and 826
/// Newton iterations to 6444 and 303, 39 peanuts from 31 385 and 6111 to
/// 25 111 and 3705; `G` within 5e-4 (39 peanuts 0.132439 -> 0.132423
/// MPa). Dynamic mode unchanged, bit for bit: its version stays 22.
/// 25 (quasi-static mode only): below `mu_p = 0.05`, an increment's first
/// solve measures the grains' rigid regularisation from the last
/// increment's translations (and the force-driven platen's from its last
/// move), scaled to this increment, instead of from no motion
/// (`advance`; the step solver's `RigidMotion`): 39 peanuts (seed 1) from
/// 25 111 and 3705 Newton iterations to 9440 and 642, at `theta = 0` from
/// 24 720 and 4600 to 10 196 and 1184, five peanuts from 6444 and 303 to
/// 3772 and 217, one peanut from 1975 and 12 to 1127 and 0. Each
/// increment still ends in equilibrium within the proximal tolerance, on
/// another path where the static problem's nearly free modes leave
/// equilibria apart: `G` of 39 peanuts 0.132423 -> 0.132437 MPa (seed 1),
/// of one peanut 0.280370 -> 0.280115, of five donuts 0.103033 ->
/// 0.102982; of the packings that yield, five peanuts 0.084633 ->
/// 0.084953 and 39 peanuts at `theta = 0` 0.10366 -> 0.10293 (a tenfold
/// tighter proximal tolerance moves each path's `G` by 2.5e-4 at most on
/// one and five peanuts and five donuts).
/// Friction of 0.05 and above (an increment one backward-Euler step of
/// the friction law) unchanged, bit for bit, and the dynamic mode: its
/// version stays 22.
/// 26 (quasi-static mode, frictionless only): at `mu_p = 0` the solves
/// keep the exact geometry instead of version 24's linearised phase,
/// which has no stick/slip states to settle there (the step solver's
/// `Linearised`): 39 peanuts (seed 1) from 23 050 and 19 874 Newton
/// iterations to 9985 and 2775 (113.9 against 31.9 s side by side), 39
/// donuts from 12 458 and 6514 to 9204 and 2627 (34.4 against 26.8 s); 137
/// peanuts, whose compression failed at version 25 (an increment cut four
/// times still unsettled after 400 proximal solves), run through in 23 441
/// and 22 395 (652.8 s); on small packings mixed: one peanut from 1265
/// and 918 to 1170 and 150, five peanuts from 3731 and 231 to 4358 and
/// 425, five donuts from 3411 and 124 to 4468 and 774.
/// `G` within 2e-5 (39 peanuts 0.132044 -> 0.132042 MPa, 39 donuts
/// 0.134354 -> 0.134353, five peanuts 0.084281 -> 0.084283). Every
/// nonzero friction unchanged, bit for bit, and the dynamic mode: its
/// version stays 22.
pub const DYNAMIC_MODEL_VERSION: u32 = 22;

/// The quasi-static mode's model version (see [`DYNAMIC_MODEL_VERSION`]).
pub const QUASI_STATIC_MODEL_VERSION: u32 = 26;

/// The model version of a job in `mode`: the last version that changed
/// that mode's numbers (see [`DYNAMIC_MODEL_VERSION`]).
pub fn model_version(mode: &Mode) -> u32 {
    match mode {
        Mode::Dynamic { .. } => DYNAMIC_MODEL_VERSION,
        Mode::QuasiStatic { .. } => QUASI_STATIC_MODEL_VERSION,
    }
}

/// One mode of each kind, for what lists every mode's model version
/// (messages, SQL): `(mode.kind(), model_version(&mode))`.
pub const MODES: [Mode; 2] = [Mode::DYNAMIC, Mode::QUASI_STATIC];

use crate::error::Result;

/// Progress of a run, reported after every step, with the state reached
/// (for a progress bar, or for pictures of the cell as it deforms).
#[derive(Clone, Copy)]
pub struct Progress<'a> {
    /// `"compression"` or `"shear"`.
    pub stage: &'static str,
    /// Fraction of the stage done, 0 to 1.
    pub fraction: f64,
    /// Steps done so far.
    pub steps: usize,
    /// Newton iterations made so far, those of attempts that failed and
    /// were made again included ([`StepSolver::newton_iterations_made`]).
    pub newton_iterations: usize,
    /// Time (s; dynamic mode) or load fraction (quasi-static compression).
    pub t: f64,
    /// Shear strain.
    pub gamma: f64,
    /// The cell.
    pub scene: &'a Scene,
    /// The contacts and their forces at the end of the step.
    pub contacts: &'a [ContactForce],
}

impl Progress<'_> {
    /// Whether this is the run's last report: the end of the shear.
    pub fn is_last(&self) -> bool {
        self.stage == "shear" && self.fraction >= 1.0
    }
}

/// Runs one simulation: builds the design's model (mesh, assembly,
/// factorisation, condensation), then compresses and shears.
pub fn simulate(params: &SimulationParams, progress: &mut dyn FnMut(Progress)) -> Result<Outcome> {
    params.validate()?;
    let start = Instant::now();
    let design = std::sync::Arc::new(DesignData::build(params)?);
    let setup_s = start.elapsed().as_secs_f64();
    let mut out = run_with(params, design, progress)?;
    out.setup_s = setup_s;
    out.wall_s = start.elapsed().as_secs_f64();
    Ok(out)
}

/// Runs one simulation with a design's data already built (e.g. shared
/// from a cache across jobs).
pub fn run_with(
    params: &SimulationParams,
    design: Arc<DesignData>,
    progress: &mut dyn FnMut(Progress),
) -> Result<Outcome> {
    params.validate()?;
    let start = Instant::now();
    // The compression steps with its own time step (and factorisation)
    // where it differs from the shear's.
    let (compression, design) = design.stages(params)?;
    let mut scene = Scene::new(params, compression)?;
    let mut solver = StepSolver::new();
    let mut records: Vec<StepRecord> = Vec::new();
    let mut flags: Vec<Flag> = Vec::new();
    let h0 = scene.layout.height_m();
    let p = params.protocol;
    let compression_params = params.for_compression();
    let (mut t, mut steps) = compress(
        &compression_params,
        &mut scene,
        &mut solver,
        &mut records,
        &mut flags,
        progress,
    )?;
    if !Arc::ptr_eq(&scene.design, &design) {
        // The shear's factorisation from here (the first shear step's
        // predictor is no increment: its platen is driven otherwise).
        scene.switch_design(design);
    }
    let compression_strain = -scene.platen.y / h0;
    if flags.contains(&Flag::Collapsed) {
        let fx = records.last().map(|r| r.fx).unwrap_or(0.0);
        return outcome::finish(
            params,
            &scene,
            &solver,
            records,
            flags,
            compression_strain,
            fx,
            &[0.0],
            &[fx],
            steps,
            start.elapsed().as_secs_f64(),
        );
    }
    if !solver
        .contacts
        .iter()
        .any(|c| matches!(c.contact.id.master, crate::contact::Master::TopDisk(_)))
    {
        flags.push(Flag::LostContact);
    }
    let fx_before_shear = records.last().map(|r| r.fx).unwrap_or(0.0);
    // Shear at constant volume.
    let h_shear = h0 + scene.platen.y;
    let total_dx = p.gamma_max * h_shear;
    // Platen displacement at shear step k. Dynamic: the speed rises from 0
    // to Vx by a smoothstep over `shear_ramp_s`, then stays at Vx.
    let (n_shear, x_of): (usize, Box<dyn Fn(usize) -> f64>) = match params.mode {
        Mode::Dynamic { dt_s } => {
            let (v, tr) = (p.shear_speed_m_s, p.shear_ramp_s);
            // x(t) for v(t) = Vx s(t / tr), s the smoothstep: x = Vx (t^3/tr^2 - t^4/(2 tr^3)) for t < tr.
            let x_t = move |t: f64| {
                if t < tr {
                    v * (t.powi(3) / (tr * tr) - t.powi(4) / (2.0 * tr.powi(3)))
                } else {
                    v * (t - 0.5 * tr)
                }
            };
            let t_end = total_dx / v + 0.5 * tr;
            let n = (t_end / dt_s).ceil() as usize;
            let scale = total_dx / x_t(n as f64 * dt_s);
            (n, Box::new(move |k| scale * x_t(k as f64 * dt_s)))
        }
        Mode::QuasiStatic {
            shear_increments: n, ..
        } => (n, Box::new(move |k| total_dx * k as f64 / n as f64)),
    };
    let dt_shear = match params.mode {
        Mode::Dynamic { dt_s } => dt_s,
        Mode::QuasiStatic { .. } => 0.0,
    };
    let (mut gammas, mut fxs) = (vec![0.0], vec![fx_before_shear]);
    for k in 1..=n_shear {
        t += dt_shear;
        let dx = x_of(k) - x_of(k - 1);
        let rep = match advance_cut(
            &mut solver,
            &mut scene,
            params,
            PlatenDrive::Prescribed { dx },
            0.0,
            &format!("shear step {k}"),
            0,
        ) {
            Ok(rep) => rep,
            // A shear step that fails on a packing already collapsed (a
            // strain above 50 % or an inverted element, the compression's
            // criterion, or a void crossing itself: [`broken`]) is the
            // collapse, not a numerical failure: the run
            // ends flagged, its record kept, with no `G` (a fit over a curve
            // that ends in a collapse is not the packing's modulus).
            Err(_) if broken(&scene) => {
                flags.push(Flag::Collapsed);
                // `fxs` starts with the force before shear: never empty.
                (gammas, fxs) = (vec![0.0], vec![fxs[fxs.len() - 1]]);
                break;
            }
            Err(e) => return Err(e),
        };
        steps += 1;
        let gamma = scene.platen.x / h_shear;
        gammas.push(gamma);
        fxs.push(rep.fx);
        let ke = if dt_shear > 0.0 { kinetic(&scene) } else { 0.0 };
        records.push(StepRecord::new("shear", t, gamma, &rep, ke));
        progress(Progress {
            stage: "shear",
            fraction: k as f64 / n_shear as f64,
            steps,
            newton_iterations: solver.newton_iterations_made(),
            t,
            gamma,
            scene: &scene,
            contacts: &solver.contacts,
        });
    }
    // The fit uses step-midpoint averages `(F_n + F_n+1) / 2`: average
    // acceleration (the trapezoidal rule) leaves heavily damped stiff modes
    // alternating at the Nyquist frequency, which these cancel; they are
    // second-order accurate like the scheme. Quasi-static increments have no
    // such mode and are fitted as they are.
    if matches!(params.mode, Mode::Dynamic { .. }) && gammas.len() > 2 {
        gammas = gammas.windows(2).map(|w| 0.5 * (w[0] + w[1])).collect();
        fxs = fxs.windows(2).map(|w| 0.5 * (w[0] + w[1])).collect();
    }
    outcome::finish(
        params,
        &scene,
        &solver,
        records,
        flags,
        compression_strain,
        fx_before_shear,
        &gammas,
        &fxs,
        steps,
        start.elapsed().as_secs_f64(),
    )
}

/// The compression stage: the top platen pushed down by `P Lx` (ramped, then
/// held to equilibrium in dynamic mode; in load increments in quasi-static
/// mode). Appends to `records` and `flags`; returns the time reached and
/// the steps taken.
pub fn compress(
    params: &SimulationParams,
    scene: &mut Scene,
    solver: &mut StepSolver,
    records: &mut Vec<StepRecord>,
    flags: &mut Vec<Flag>,
    progress: &mut dyn FnMut(Progress),
) -> Result<(f64, usize)> {
    let mut steps = 0usize;
    let mut t = 0.0;
    let load = params.protocol.pressure_pa * scene.layout.width_m();
    let p = params.protocol;
    let smooth = |x: f64| {
        let x = x.clamp(0.0, 1.0);
        x * x * (3.0 - 2.0 * x)
    };
    // Dynamic: the smoothstep ramp, then the hold until equilibrium.
    // Quasi-static: equal load increments.
    let (n, dt) = match params.mode {
        Mode::Dynamic { dt_s } => (((p.ramp_s + p.hold_max_s) / dt_s).ceil() as usize, Some(dt_s)),
        Mode::QuasiStatic {
            compression_increments, ..
        } => (compression_increments, None),
    };
    let mut equilibrated = dt.is_none();
    let k_ref = params.material.youngs_pa * scene.layout.width_m() / scene.layout.height_m();
    let mut last_fy: f64 = 0.0;
    let mut last_force = 0.0;
    let modal_mass = platen_modal_mass(scene);
    for k in 1..=n {
        // The platen's dashpot follows the packing's secant stiffness
        // |F_y| / |dy| after the last step (at most E Lx / H, the cell as
        // solid rubber, and that before any), so that it stays near the
        // fraction of critical damping asked for as the packing stiffens.
        let k_sec = if scene.platen.y < 0.0 {
            (last_fy.abs() / -scene.platen.y).min(k_ref)
        } else {
            k_ref
        };
        scene.platen.damping_n_s_m2 = p.platen_damping_ratio * 2.0 * (k_sec * modal_mass).sqrt();
        let (load_fraction, fraction, label) = match dt {
            Some(dt) => {
                t = k as f64 * dt;
                let label = format!("compression step {k} (t = {t:.6} s)");
                (smooth(t / p.ramp_s), (t / (p.ramp_s + p.hold_max_s)).min(1.0), label)
            }
            None => {
                t = k as f64 / n as f64;
                (t, t, format!("compression increment {k}"))
            }
        };
        let force_y = -load * load_fraction;
        let rep = match advance_cut(
            solver,
            scene,
            params,
            PlatenDrive::Force { force_y },
            last_force,
            &label,
            0,
        ) {
            Ok(rep) => rep,
            // A step that fails on a packing already collapsed or with a
            // void crossing itself ([`broken`]; the collapse check below
            // runs every tenth dynamic step) is the collapse, not a
            // numerical failure (five grains of the extreme design failed
            // so in their tenth quasi-static load increment when those too
            // were checked every tenth).
            Err(_) if broken(scene) => {
                flags.push(Flag::Collapsed);
                return Ok((t, steps));
            }
            Err(e) => return Err(e),
        };
        last_force = force_y;
        steps += 1;
        let ke = if dt.is_some() { kinetic(scene) } else { 0.0 };
        records.push(StepRecord::new("compression", t, 0.0, &rep, ke));
        last_fy = rep.fy;
        progress(Progress {
            stage: "compression",
            fraction,
            steps,
            newton_iterations: solver.newton_iterations_made(),
            t,
            gamma: 0.0,
            scene,
            contacts: &solver.contacts,
        });
        // A packing that leaves the small-strain model by far (or inverts an
        // element) is stopped and flagged, not pushed on until Newton gives up.
        // Every tenth dynamic step; every quasi-static increment (each costs
        // hundreds of Newton iterations, the check one pass over the grains).
        if (k % 10 == 0 || dt.is_none()) && collapsed(scene) {
            flags.push(Flag::Collapsed);
            return Ok((t, steps));
        }
        // At rest and in balance; the strain energy (a pass over every
        // grain) only once the platen is.
        if dt.is_some()
            && t >= p.ramp_s
            && k % 5 == 0
            && (rep.fy - force_y).abs() <= p.equilibrium_force_rel * load
            && scene.platen.vy.abs() <= p.equilibrium_speed_m_s
            && ke <= p.equilibrium_kinetic_rel * strain(scene)
        {
            equilibrated = true;
            break;
        }
    }
    if !equilibrated {
        flags.push(Flag::NotEquilibrated);
    }
    Ok((t, steps))
}

/// [`advance`], and a step or increment that fails is cut back: the
/// solver's history restored (and in quasi-static mode the scene), then
/// the step done as two halves (of the platen's displacement, or from the
/// last vertical force `from_force` to the new one), each cut again where
/// it fails. Quasi-static: at most `MAX_CUTS` times deep. Dynamic (version
/// 18): the halves step at half the time step, with the design's data at
/// that step ([`DesignData::halved`], made on first use), at most
/// `MAX_DYNAMIC_CUTS` times deep; a step that fails on a packing already
/// collapsed or with a void crossing itself ([`broken`]) is not cut (the
/// caller flags it). A failed dynamic step changes no grain's state or the
/// platen (they advance once a step has converged). The report is the
/// last half's, with the Newton iterations and cuts of all.
#[allow(clippy::too_many_arguments)]
fn advance_cut(
    solver: &mut StepSolver,
    scene: &mut Scene,
    params: &SimulationParams,
    drive: PlatenDrive,
    from_force: f64,
    label: &str,
    depth: usize,
) -> Result<StepReport> {
    let dynamic = matches!(params.mode, Mode::Dynamic { .. });
    // Quasi-static mode: the grains' states, for a failure to restore (a
    // failed dynamic step changes none; frames turn only at the end of a
    // step or increment that succeeded, so a failure leaves them).
    let states: Vec<crate::fem::NewmarkState> = if dynamic {
        Vec::new()
    } else {
        scene.grains.iter().map(|g| g.state.clone()).collect()
    };
    let platen = scene.platen.clone();
    let checkpoint = solver.checkpoint();
    let max_depth = if dynamic { MAX_DYNAMIC_CUTS } else { MAX_CUTS };
    #[cfg(test)]
    let injected = tests::INJECT_FAILURE.with(|f| {
        let n = f.get();
        f.set(n.saturating_sub(1));
        n > 0
    });
    #[cfg(not(test))]
    let injected = false;
    let attempt = if injected {
        Err(crate::error::Error::Numerical(
            "a step failure injected by a test".into(),
        ))
    } else {
        advance(solver, scene, params, drive, from_force, label)
    };
    match attempt {
        Ok(rep) => Ok(rep),
        Err(e) if depth >= max_depth || (dynamic && broken(scene)) => Err(e),
        Err(_) => {
            for (g, s) in scene.grains.iter_mut().zip(states) {
                g.state = s;
                g.prepared = None;
            }
            scene.platen = platen;
            solver.restore(checkpoint);
            let (first, second, mid) = match drive {
                PlatenDrive::Prescribed { dx } => (
                    PlatenDrive::Prescribed { dx: 0.5 * dx },
                    PlatenDrive::Prescribed { dx: 0.5 * dx },
                    0.0,
                ),
                PlatenDrive::Force { force_y } => {
                    let mid = 0.5 * (from_force + force_y);
                    (PlatenDrive::Force { force_y: mid }, drive, mid)
                }
            };
            // Dynamic: the halves with the data and the parameters at half
            // the time step, and the step's own back after them.
            let (full, halves) = match params.mode {
                Mode::Dynamic { dt_s } => {
                    let half = scene.design.halved()?;
                    let full = scene.switch_design(half);
                    let mut p = params.clone();
                    p.mode = Mode::Dynamic { dt_s: 0.5 * dt_s };
                    (Some(full), p)
                }
                Mode::QuasiStatic { .. } => (None, params.clone()),
            };
            let both = advance_cut(
                solver,
                scene,
                &halves,
                first,
                from_force,
                &format!("{label}, first half"),
                depth + 1,
            )
            .and_then(|a| {
                let mut b = advance_cut(
                    solver,
                    scene,
                    &halves,
                    second,
                    mid,
                    &format!("{label}, second half"),
                    depth + 1,
                )?;
                b.newton_iterations += a.newton_iterations;
                b.proximal_iterations += a.proximal_iterations;
                b.rounds += a.rounds;
                b.cuts += a.cuts + 1;
                Ok(b)
            });
            if let Some(full) = full {
                scene.switch_design(full);
            }
            both
        }
    }
}

/// How many times a quasi-static increment may be halved ([`advance_cut`]).
const MAX_CUTS: usize = 4;

/// How many times a dynamic step may be halved ([`advance_cut`]): twice,
/// to a quarter of the time step (a 39-grain packing at `mu_p = 0.9` whose
/// compression stepped at `2 dt` failed two shear steps that halves
/// completed).
const MAX_DYNAMIC_CUTS: usize = 2;

/// One step (dynamic) or one load or strain increment (quasi-static).
///
/// Quasi-static: the increment's solve carries the regularisation force
/// `c0 M (I - P) du + c M P du` (`P` the projector onto the grains' rigid
/// modes, see [`crate::fem::condensed::RigidModes`]); it is repeated from
/// the state reached, with the platen held (same force, no further
/// displacement), until that force, the residual of the unregularised
/// equilibrium, is below the proximal tolerance: the state is then the
/// unregularised equilibrium to that tolerance, and the moment the force
/// still applies at the last solve is kept in the report.
///
/// The grains' elastic modes, regularised by the factorised `c0`, converge
/// at the rate `c0 / (c0 + omega^2)` per repetition (`omega` their
/// frequencies, above about 1e6 1/s^2 for these grains), so in one or two
/// at the default `c0`. Their rigid modes, held by contact stiffness
/// alone, converge at the rate `c / (c + k_contact / m)`, slowly where
/// `k_contact` is small (a grain rolling, or held by slipping contacts:
/// five donuts crept at 0.998 per solve and failed after 400), so their
/// regularisation `c` follows its own schedule, set apart from `c0` by the
/// exact rank-3 update of the one factorisation: `RIGID_START` for the
/// increment's first solve, tenfold lower at each repetition down to
/// `RIGID_FLOOR`; a solve that fails is retried at a hundredfold `c` (a
/// failed solve changes nothing).
///
/// Friction of 0.05 and above: every solve of the increment commits its
/// contacts' elastic trial tangential forces, not the return-mapped ones
/// (below, where friction forces are small, committing trial forces moved
/// five peanuts' and five donuts' `G` by 4.3e-3 and 3.4e-3 and made a
/// half increment of the cut-back test cycle without settling), so each
/// solve's trial force is the one of the increment's whole slip (the last
/// committed trial plus this solve's slip), and the repetitions converge
/// to one backward-Euler step of the friction law over the increment; the
/// last solve's return-mapped forces are committed at the end. Until
/// version 11 each repetition committed its return-mapped forces, a step
/// of the friction law of its own, so the artificial path of the
/// repetitions entered the friction history: five N_lobe=2 grains at
/// mu 0.5 gave `G` 0.497 MPa (`R^2` 0.69) at version 10, 0.727 with the
/// fewer repetitions of version 11, 0.842 with this, against 0.851 from a
/// slow dynamic run (`beta = 1e-4 s`, `Vx = 0.01 m/s`); five N_lobe=8 at
/// mu 0.9: 0.233, 0.689, 0.691 against 0.694; one donut at mu 0.5:
/// 0.661 at version 10, 0.671 now, against 0.672 (five donuts at mu 0.5
/// differ by their compressions' paths, see the README).
///
/// A repetition whose last regularisation force is above `LOOSE_ABOVE`
/// times the proximal tolerance is solved to `LOOSE_NEWTON` times the
/// Newton tolerance: the next repetitions move the state by more than
/// the difference. The increment ends on a repetition solved to the full
/// tolerance. The report's Newton iterations count every solve of the
/// increment.
///
/// Below `SLIP_COUPLING_MU` the increment's first solve measures the
/// grains' rigid regularisation from the last increment's translations
/// (each grain's rigid coordinates of translation summed over its
/// solves; the force-driven platen's move alike), scaled by the ratio of
/// the two increments (`IncrementLoad::ratio`): `c M P (du - Phi t)`,
/// whose right-hand side `c M Phi t` moves the contact-free increment by
/// exactly `Phi t`, so the solve starts its proximal iteration where the
/// packing is heading (version 25; the repetitions measure from no
/// motion). No reference after a failed attempt (the solver's history is
/// restored without it), across a change of drive, or with the rotations
/// (nearly free at this friction: predicting them cost iterations and
/// moved `G` further).
///
/// Below `SLIP_COUPLING_MU` each solve holds its contacts' geometry
/// linearised until its contact states hold (the step solver's
/// `Linearised`): a loose repetition ends there, a tight one goes on with
/// the exact geometry to the tolerance, so that the increment ends in the
/// exact equilibrium.
fn advance(
    solver: &mut StepSolver,
    scene: &mut Scene,
    params: &SimulationParams,
    drive: PlatenDrive,
    from_force: f64,
    label: &str,
) -> Result<StepReport> {
    let Mode::QuasiStatic {
        proximal_tolerance_rel,
        max_proximal_iterations,
        ..
    } = params.mode
    else {
        return solver.step(scene, params, drive, label);
    };
    let p = params.protocol.pressure_pa;
    let tol = proximal_tolerance_rel * p * params.mesh.size_m;
    let tol_moment = proximal_tolerance_rel * p * scene.layout.width_m() * params.radius_m;
    // At friction of 0.05 and above the increment is one backward-Euler
    // step of the friction law (the solves commit trial forces, see above).
    let backward_euler = params.contact.friction >= SLIP_COUPLING_MU;
    let hold = match drive {
        PlatenDrive::Force { .. } => drive,
        PlatenDrive::Prescribed { .. } => PlatenDrive::Prescribed { dx: 0.0 },
    };
    // One solve at the rigid regularisation `c` and the Newton tolerance
    // `scale` times the parameters', retried at a hundredfold `c` while it
    // fails, up to `RIGID_CEILING` (a failed solve changes nothing);
    // returns the report and the `c` it took.
    let solve =
        |solver: &mut StepSolver, scene: &mut Scene, mut c: f64, scale: f64, drive: PlatenDrive, label: &str| {
            solver.newton_tolerance_scale = scale;
            solver.commit_trial = backward_euler;
            let out = loop {
                solver.rigid_regularisation = Some(c);
                match solver.step(scene, params, drive, label) {
                    Ok(r) => break Ok((r, c)),
                    Err(e) if c >= RIGID_CEILING => break Err(e),
                    Err(_) => {
                        c = (c * RIGID_RETRY).min(RIGID_CEILING);
                    }
                }
            };
            solver.newton_tolerance_scale = 1.0;
            solver.commit_trial = false;
            out
        };
    // The increment starts from the last one's boundary increments (a
    // secant predictor: consecutive strain increments deform the packing
    // alike), not from the platen's new penetration alone, where a first
    // linearisation threw 39 grains by 0.1 m.
    let last_increment = solver.qs_increment.take();
    if matches!(drive, PlatenDrive::Prescribed { .. }) {
        solver.qs_predictor = last_increment;
    }
    solver.qs_increment = Some(Vec::new());
    // Below SLIP_COUPLING_MU, the first solve's rigid reference: the last
    // increment's translations of the grains and move of the platen,
    // scaled to this increment.
    let load = match drive {
        PlatenDrive::Prescribed { dx } => IncrementLoad::Displacement(dx),
        PlatenDrive::Force { force_y } => IncrementLoad::Force(force_y - from_force),
    };
    let predict = solver.predict_rigid && !backward_euler;
    let last_rigid = solver.qs_rigid_increment.take().filter(|_| predict);
    solver.qs_rigid_reference = last_rigid.and_then(|m| load.ratio(m.load).map(|r| m.scaled(r)));
    solver.qs_rigid_increment = predict.then(|| RigidMotion::zero(scene.grains.len(), load));
    let first = solve(solver, scene, RIGID_START, LOOSE_NEWTON, drive, label);
    solver.qs_rigid_reference = None;
    let (mut rep, mut c) = first?;
    let mut tight = false;
    let (mut newton, mut rounds) = (rep.newton_iterations, rep.rounds);
    let mut history = vec![rep.regularisation_force];
    for it in 1.. {
        let settled = rep.regularisation_force <= tol && rep.regularisation_moment <= tol_moment;
        if settled && tight {
            break;
        }
        if it > max_proximal_iterations {
            let tail: Vec<String> = history.iter().rev().take(8).rev().map(|d| format!("{d:.3e}")).collect();
            return Err(crate::error::Error::Numerical(format!(
                "quasi-static increment did not settle at {label}: after {max_proximal_iterations} proximal solves the regularisation force is {:.3e} N/m at its largest node (tolerance {tol:.3e} N/m; last values [{}]) and its moment {:.3e} N m/m (tolerance {tol_moment:.3e}); the rigid modes' regularisation is at {c:.3e} 1/s^2; raise the iteration limit or lower the regularisation `c`",
                rep.regularisation_force,
                tail.join(", "),
                rep.regularisation_moment
            )));
        }
        tight = rep.regularisation_force <= LOOSE_ABOVE * tol && rep.regularisation_moment <= LOOSE_ABOVE * tol_moment;
        let scale = if tight { 1.0 } else { LOOSE_NEWTON };
        let c_next = (c * RIGID_REDUCTION).max(RIGID_FLOOR);
        (rep, c) = solve(
            solver,
            scene,
            c_next,
            scale,
            hold,
            &format!("{label}, proximal solve {it}"),
        )?;
        newton += rep.newton_iterations;
        rounds += rep.rounds;
        history.push(rep.regularisation_force);
        rep.proximal_iterations = it;
    }
    rep.newton_iterations = newton;
    rep.rounds = rounds;
    // The increment's tangential forces are the last solve's return-mapped ones.
    if backward_euler {
        solver.commit_friction_forces();
    }
    if let Some(threshold) = params.corotation_threshold_rad {
        solver.turn_frames(scene, threshold);
    }
    Ok(rep)
}

/// The rigid modes' regularisation `c` (1/s^2) of a quasi-static
/// increment's first solve ([`advance`]): it moves the platen (or the
/// load) from the last equilibrium, and at 1e7 a grain pushed by the
/// platen's new penetration moved millimetres in Newton's first
/// linearisation (five donuts failed on their eighth shear increment).
const RIGID_START: f64 = 1e8;
/// Each repetition lowers the rigid modes' regularisation by this factor...
const RIGID_REDUCTION: f64 = 0.1;
/// ... down to this (1/s^2).
const RIGID_FLOOR: f64 = 10.0;
/// A solve that fails is retried at this multiple of its regularisation...
const RIGID_RETRY: f64 = 100.0;
/// ... up to this (1/s^2), where its failure is the run's.
const RIGID_CEILING: f64 = 1e10;
/// A quasi-static repetition is solved loosely while the last
/// regularisation force (or moment) is above this multiple of the
/// proximal tolerance ...
const LOOSE_ABOVE: f64 = 100.0;
/// ... to this multiple of the Newton tolerance.
const LOOSE_NEWTON: f64 = 100.0;

/// A cell compressed to `P` and not sheared, with its solver (contacts and
/// their forces): for looking at the packing, and for tests.
pub fn compressed(params: &SimulationParams) -> Result<(Scene, StepSolver, Vec<Flag>)> {
    params.validate()?;
    let mut scene = Scene::new(params, std::sync::Arc::new(DesignData::build(params)?))?;
    let mut solver = StepSolver::new();
    let (mut records, mut flags) = (Vec::new(), Vec::new());
    compress(params, &mut scene, &mut solver, &mut records, &mut flags, &mut |_| {})?;
    Ok((scene, solver, flags))
}

/// Whether a step that failed did so on a packing the model no longer
/// describes: [`collapsed`], or a grain whose void boundary crosses itself
/// (without void self-contact such a grain has lost its wall's stiffness,
/// and a quasi-static increment cannot settle: five grains of `N_lobe =
/// 12`, `A = 0.30` failed so at shear step 15 up to version 23, where
/// their dynamic run goes on, flagged). Then the run ends flagged
/// `Collapsed` instead of failing.
fn broken(scene: &Scene) -> bool {
    #[cfg(test)]
    if tests::FORCE_BROKEN.with(std::cell::Cell::get) {
        return true;
    }
    collapsed(scene)
        || scene
            .grains
            .iter()
            .any(|g| outcome::void_crosses(&scene.design.model, g))
}

/// Whether any grain has a strain above `COLLAPSE_STRAIN` or an inverted element.
fn collapsed(scene: &Scene) -> bool {
    let m = &scene.design.model;
    scene.grains.iter().any(|g| {
        let (ratio, strain) = m.deformation_extremes(&g.state.u);
        ratio <= 0.0 || strain.is_nan() || strain > outcome::COLLAPSE_STRAIN
    })
}

/// The mass (kg/m) of the packing's fundamental vertical mode as the top
/// platen sees it: the platen's own mass plus half the grains' (a uniform
/// column on a fixed base, in its first mode `sin(pi y / 2H)`, has the
/// modal mass `m / 2` at its free end). The platen's dashpot is a fraction
/// of critical damping on it; up to version 11 it took the platen's mass
/// alone, which left the mode of a tall packing, whose mass is mostly the
/// grains' (39 grains: 3.6 times the platen's, 137: 7.3), underdamped.
fn platen_modal_mass(scene: &Scene) -> f64 {
    scene.platen.mass_kg_m + 0.5 * scene.design.mass_kg_m * scene.grains.len() as f64
}

/// Kinetic energy of all grains (J/m).
fn kinetic(scene: &Scene) -> f64 {
    let m = &scene.design.model;
    (scene.grains.iter())
        .map(|g| {
            g.prepared
                .as_ref()
                .map_or_else(|| m.kinetic_energy(&g.state.v), |p| p.kinetic)
        })
        .sum::<f64>()
        + 0.5 * scene.platen.mass_kg_m * scene.platen.vy * scene.platen.vy
}

/// Strain energy of all grains (J/m): `u . (K u) / 2` from the state's
/// image `K u` where the grain carries one (no pass over `K`).
fn strain(scene: &Scene) -> f64 {
    let m = &scene.design.model;
    (scene.grains.iter())
        .map(|g| match g.prepared.as_ref().and_then(|p| p.images.as_ref()) {
            Some(img) => 0.5 * g.state.u.iter().zip(&img.ku).map(|(u, k)| u * k).sum::<f64>(),
            None => m.strain_energy(&g.state.u),
        })
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Design;
    use std::cell::Cell;

    thread_local! {
        /// Makes the next so many [`advance_cut`] attempts fail before they start.
        pub(super) static INJECT_FAILURE: Cell<usize> = const { Cell::new(0) };
        /// Makes [`broken`] find every packing broken.
        pub(super) static FORCE_BROKEN: Cell<bool> = const { Cell::new(false) };
    }

    /// A shear step that fails on a broken packing ends the run flagged
    /// `Collapsed`, with its records up to there and no `G`; on a sound
    /// packing the same failure is the run's error. Both modes, one coarse
    /// peanut, every attempt of the third shear step (its cut-backs too)
    /// made to fail, the packing made to look broken or not.
    #[test]
    fn a_shear_step_failed_on_a_broken_packing_ends_the_run_collapsed() {
        for mode in [Mode::DYNAMIC, Mode::quasi_static(10)] {
            for broken in [true, false] {
                let mut p = SimulationParams::new(Design::new(2, 0.16).unwrap(), 1, 1);
                p.mesh.size_m = 1e-3;
                p.mode = mode;
                let mut shear_steps = 0;
                let run = simulate(&p, &mut |pr| {
                    if pr.stage == "shear" {
                        shear_steps += 1;
                        if shear_steps == 2 {
                            INJECT_FAILURE.set(usize::MAX);
                            FORCE_BROKEN.set(broken);
                        }
                    }
                });
                INJECT_FAILURE.set(0);
                FORCE_BROKEN.set(false);
                let what = format!("{}, broken {broken}", mode.kind());
                if !broken {
                    let e = run.err().unwrap_or_else(|| panic!("{what}: the failure is the run's"));
                    assert!(e.to_string().contains("injected"), "{what}: {e}");
                    continue;
                }
                let o = run.unwrap_or_else(|e| panic!("{what}: {e}"));
                assert!(o.flags.contains(&Flag::Collapsed), "{what}: {:?}", o.flags);
                assert!(o.g_pa.is_nan() && !o.valid, "{what}: G = {}", o.g_pa);
                let sheared = o.curve.iter().filter(|r| r.stage == "shear").count();
                assert_eq!(sheared, 2, "{what}: the shear's records up to the failed step");
            }
        }
    }

    /// Five coarse peanuts after `k` compression steps at the shear's data.
    fn compressed(p: &SimulationParams, design: &Arc<DesignData>, k: usize) -> (Scene, StepSolver) {
        let mut scene = Scene::new(p, design.clone()).unwrap();
        let mut solver = StepSolver::new();
        let load = p.protocol.pressure_pa * scene.layout.width_m();
        for i in 1..=k {
            let force_y = -load * i as f64 / k as f64;
            let from = -load * (i - 1) as f64 / k as f64;
            advance_cut(
                &mut solver,
                &mut scene,
                p,
                PlatenDrive::Force { force_y },
                from,
                "step",
                0,
            )
            .unwrap();
        }
        (scene, solver)
    }

    /// Five peanuts on a coarse mesh (1 mm), quasi-statically: 10 load and
    /// 10 strain increments (the solver's tests use them too).
    pub(super) fn five_peanuts_quasi_static() -> SimulationParams {
        let mut p = SimulationParams::new(Design::new(2, 0.16).unwrap(), 2, 3);
        p.mesh.size_m = 1e-3;
        p.mode = Mode::QuasiStatic {
            compression_increments: 10,
            shear_increments: 10,
            regularisation_per_s2: 1e5,
            proximal_tolerance_rel: 1e-5,
            max_proximal_iterations: 400,
        };
        p
    }

    /// The Newton iterations of attempts that fail are made (and counted
    /// by the solver, through the restores of the cut-backs) though no
    /// report counts them: a quasi-static increment whose solves may take
    /// two iterations each fails after every retry and cut, and leaves its
    /// iterations in `newton_iterations_made` alone.
    #[test]
    fn the_iterations_of_failed_attempts_are_counted_apart() {
        let mut p = five_peanuts_quasi_static();
        let (mut scene, mut solver, flags) = super::compressed(&p).unwrap();
        assert!(flags.is_empty(), "{flags:?}");
        let made = solver.newton_iterations_made();
        assert!(made > 0);
        p.newton.max_iterations = 2;
        let dx = 0.01 * scene.layout.height_m() / 10.0;
        let drive = PlatenDrive::Prescribed { dx };
        assert!(advance_cut(&mut solver, &mut scene, &p, drive, 0.0, "shear", 0).is_err());
        let failed = solver.newton_iterations_made() - made;
        // The increment, then its first half, MAX_CUTS deep, each tried its
        // first solve at RIGID_START and again at RIGID_CEILING (a
        // hundredfold higher), two iterations each.
        let solves = 1 + (RIGID_CEILING / RIGID_START).log(RIGID_RETRY).round() as usize;
        assert_eq!(
            failed,
            (MAX_CUTS + 1) * solves * 2,
            "iterations made by the failed attempts"
        );
    }

    #[test]
    fn a_failed_dynamic_step_is_made_again_as_two_steps_at_half_the_time_step() {
        let mut p = SimulationParams::new(Design::new(2, 0.16).unwrap(), 2, 3);
        p.mesh.size_m = 1e-3;
        let (_, design) = Arc::new(DesignData::build(&p).unwrap()).stages(&p).unwrap();
        let half = design.halved().unwrap();
        assert!(Arc::ptr_eq(&half, &design.halved().unwrap()), "made once, then kept");
        let Mode::Dynamic { dt_s } = p.mode else { unreachable!() };
        assert_eq!(
            half.factor.scheme,
            scheme(&SimulationParams {
                mode: Mode::Dynamic { dt_s: 0.5 * dt_s },
                ..p.clone()
            })
        );
        let load = p.protocol.pressure_pa * 2.0 * 2.0 * p.radius_m;
        let (from, to) = (-0.5 * load, -0.6 * load);
        // A: the step fails once and is cut back.
        let (mut a, mut sa) = compressed(&p, &design, 10);
        INJECT_FAILURE.with(|f| f.set(1));
        let ra = advance_cut(&mut sa, &mut a, &p, PlatenDrive::Force { force_y: to }, from, "cut", 0).unwrap();
        assert_eq!(ra.cuts, 1);
        assert!(
            Arc::ptr_eq(&a.design, &design),
            "the step's own data back after the halves"
        );
        // B: the same two half steps by hand.
        let (mut b, mut sb) = compressed(&p, &design, 10);
        b.switch_design(half.clone());
        let hp = SimulationParams {
            mode: Mode::Dynamic { dt_s: 0.5 * dt_s },
            ..p.clone()
        };
        let mid = 0.5 * (from + to);
        let r1 = advance(&mut sb, &mut b, &hp, PlatenDrive::Force { force_y: mid }, from, "first").unwrap();
        let r2 = advance(&mut sb, &mut b, &hp, PlatenDrive::Force { force_y: to }, mid, "second").unwrap();
        b.switch_design(design.clone());
        assert_eq!(ra.newton_iterations, r1.newton_iterations + r2.newton_iterations);
        assert_eq!(sa.newton_iterations_made(), sb.newton_iterations_made());
        assert_eq!((ra.fx, ra.fy), (r2.fx, r2.fy));
        assert_eq!((a.platen.y, a.platen.vy), (b.platen.y, b.platen.vy));
        for (ga, gb) in a.grains.iter().zip(&b.grains) {
            assert_eq!(
                (&ga.state.u, &ga.state.v, &ga.state.a),
                (&gb.state.u, &gb.state.v, &gb.state.a)
            );
        }
        // And the next step, at the full step again, the same on both.
        let next = |solver: &mut StepSolver, scene: &mut Scene| {
            let drive = PlatenDrive::Force { force_y: -0.7 * load };
            advance_cut(solver, scene, &p, drive, to, "next", 0).unwrap()
        };
        let (na, nb) = (next(&mut sa, &mut a), next(&mut sb, &mut b));
        assert_eq!(
            (na.fx, na.fy, na.newton_iterations),
            (nb.fx, nb.fy, nb.newton_iterations)
        );
        assert!(a.platen.y < 0.0 && ra.cuts == 1 && na.cuts == 0);
    }

    #[test]
    fn quasi_static_frames_turn_with_the_grains_at_the_ends_of_increments() {
        // One peanut rolled between the platens at mu_p = 0.5 (pressed
        // between the walls too, so it rolls and slips). With co-rotational
        // frames every increment ends with the frame turned to the
        // boundary's rotation: what is left in `u` is within the
        // threshold. Freed of the linear rotation's stretch (`theta^2 R /
        // 2` pressed into the platens and walls), the grain rolls further
        // and the platen's force is a little lower. Measured over 3 % of
        // shear: 0.0214 rad against 0.0190 in the fixed frame, and `F_x`
        // 222.9 against 227.0 N/m.
        let mut p = SimulationParams::new(Design::new(2, 0.16).unwrap(), 1, 1);
        p.mesh.size_m = 1e-3;
        p.contact.friction = 0.5;
        p.mode = Mode::QuasiStatic {
            compression_increments: 10,
            shear_increments: 20,
            regularisation_per_s2: 1e5,
            proximal_tolerance_rel: 1e-5,
            max_proximal_iterations: 400,
        };
        let threshold = 1e-4;
        let shear = |corotation: Option<f64>| {
            let mut p = p.clone();
            p.corotation_threshold_rad = corotation;
            let (mut scene, mut solver, flags) = super::compressed(&p).unwrap();
            assert!(flags.is_empty(), "{flags:?}");
            let theta0 = scene.grains[0].theta;
            let dx = 0.03 * scene.layout.height_m() / 20.0;
            let mut fx = 0.0;
            for k in 0..20 {
                let drive = PlatenDrive::Prescribed { dx };
                fx = advance_cut(&mut solver, &mut scene, &p, drive, 0.0, "shear", 0)
                    .unwrap()
                    .fx;
                let left = Grain::boundary_rotation(&scene.design, &scene.grains[0].state.u, None);
                if corotation.is_some() {
                    assert!(left.abs() <= threshold, "increment {k}: {left} rad left in u");
                }
            }
            let g = &scene.grains[0];
            let turned = g.theta - theta0 + Grain::boundary_rotation(&scene.design, &g.state.u, None);
            (fx, turned, g.theta - theta0)
        };
        let (fixed, turned_fixed, frame_fixed) = shear(None);
        let (co, turned, frame) = shear(Some(threshold));
        assert_eq!(frame_fixed, 0.0);
        assert!(frame.abs() > 100.0 * threshold, "the frame turned by {frame} rad");
        assert!(
            turned * turned_fixed > 0.0
                && turned.abs() > turned_fixed.abs()
                && turned.abs() < 1.25 * turned_fixed.abs(),
            "rolled {turned} rad against the fixed frame's {turned_fixed}"
        );
        assert!(
            co < fixed && co > 0.97 * fixed,
            "F_x {co} against the fixed frame's {fixed} N/m"
        );
    }
}
