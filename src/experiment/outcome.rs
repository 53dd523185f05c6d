//! The result of a run: `G` from the fit, the anisotropy, the validity
//! flags with their reasons, and the per-step record.

use crate::analysis::{anisotropy, fit_line};
use crate::contact::Master;
use crate::error::Result;
use crate::geometry::{polygon_self_intersects, Point};

use super::params::{Mode, SimulationParams};
use super::scene::Scene;
use super::solver::{ContactForce, StepReport, StepSolver};

/// Worst allowed penetration over the element size.
pub const PENETRATION_TOL_REL: f64 = 0.02;
/// Smallest `R^2` of the `G` fit accepted as sound.
pub const MIN_FIT_R2: f64 = 0.98;
/// Largest principal strain accepted as small strain.
pub const SMALL_STRAIN_LIMIT: f64 = 0.1;
/// Largest strain at which a compression goes on: beyond it the packing has
/// left the small-strain model so far that the run is stopped and flagged.
pub const COLLAPSE_STRAIN: f64 = 0.5;
/// Largest quasi-static regularisation moment, relative to `max |F_x| R`.
pub const REGULARISATION_MOMENT_REL: f64 = 1e-3;

/// Why a result is not sound.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Flag {
    /// An element's Jacobian became zero or negative.
    ElementInverted,
    /// A void boundary crosses itself (the model has no void self-contact).
    VoidSelfContact,
    /// A contact penetrated more than `PENETRATION_TOL_REL` of the element size.
    PenetrationExceeded,
    /// The `G` fit has `R^2 < MIN_FIT_R2`.
    PoorFit,
    /// The largest strain exceeds `SMALL_STRAIN_LIMIT`: beyond the model's small-strain assumption.
    BeyondSmallStrain,
    /// The compression did not reach equilibrium within the hold time.
    NotEquilibrated,
    /// The quasi-static regularisation applied a moment that is not small.
    RegularisationMoment,
    /// Fewer than two points to fit.
    NoFit,
    /// The top platen touched no grain at the end of the compression.
    LostContact,
    /// The run was stopped: a strain above 50 % or an inverted element, in
    /// compression (checked as it goes), or at a step that failed (also
    /// where a void boundary crosses itself there).
    Collapsed,
}

impl Flag {
    /// A sentence for the user.
    pub fn reason(&self) -> &'static str {
        match self {
            Flag::ElementInverted => "an element inverted",
            Flag::VoidSelfContact => "a void boundary crosses itself (no void self-contact in this model)",
            Flag::PenetrationExceeded => "contact penetration exceeded 2 % of the element size",
            Flag::PoorFit => "the line fit of F_x / Lx against gamma has R^2 < 0.98",
            Flag::BeyondSmallStrain => "the largest strain exceeds 10 %: beyond small strain",
            Flag::NotEquilibrated => "the compression did not reach equilibrium within the hold time",
            Flag::RegularisationMoment => "the quasi-static regularisation moment is not small against F_x R",
            Flag::NoFit => "too few points for the fit",
            Flag::LostContact => "the top platen touched no grain at the end of the compression",
            Flag::Collapsed => "the packing collapsed (a strain above 50 %, an inverted element, or at a step that failed a void crossing itself): stopped in compression, or at the step that failed",
        }
    }
}

/// Whether grain `g`'s deformed void boundary crosses itself (the model has
/// no void self-contact), in the grain's own frame (a crossing does not
/// depend on where the grain is placed).
pub fn void_crosses(model: &crate::fem::GrainModel, g: &crate::experiment::scene::Grain) -> bool {
    let void: Vec<Point> = model
        .space
        .void_loop
        .iter()
        .map(|&i| {
            let p = model.space.nodes[i];
            [p[0] + g.state.u[2 * i], p[1] + g.state.u[2 * i + 1]]
        })
        .collect();
    polygon_self_intersects(&void)
}

/// One row of the per-step record.
#[derive(Debug, Clone, serde::Serialize)]
pub struct StepRecord {
    /// `compression` or `shear`.
    pub stage: &'static str,
    /// Time (s) in dynamic mode; the load fraction during a quasi-static compression.
    pub t: f64,
    /// Shear strain.
    pub gamma: f64,
    /// Horizontal force driving the top platen (N/m).
    pub fx: f64,
    /// Vertical force of the driver on the top platen (N/m).
    pub fy: f64,
    /// Active node contacts.
    pub active_contacts: usize,
    /// Newton iterations.
    pub newton_iterations: usize,
    /// Worst penetration over element size.
    pub max_penetration_rel: f64,
    /// Kinetic energy (J/m).
    pub kinetic_energy: f64,
    /// Quasi-static: proximal solves of the increment.
    pub proximal_iterations: usize,
    /// Quasi-static: the regularisation's largest moment about a grain
    /// centre at the increment's last solve (N m / m).
    pub regularisation_moment: f64,
    /// Quasi-static: times the increment was halved after a failure.
    pub cuts: usize,
    /// Rounds made again with corrected contact states (all the
    /// increment's solves in quasi-static mode).
    pub rounds: usize,
}

impl StepRecord {
    pub(super) fn new(stage: &'static str, t: f64, gamma: f64, r: &StepReport, ke: f64) -> Self {
        StepRecord {
            stage,
            t,
            gamma,
            fx: r.fx,
            fy: r.fy,
            active_contacts: r.active_contacts,
            newton_iterations: r.newton_iterations,
            max_penetration_rel: r.max_penetration_rel,
            kinetic_energy: ke,
            proximal_iterations: r.proximal_iterations,
            regularisation_moment: r.regularisation_moment,
            cuts: r.cuts,
            rounds: r.rounds,
        }
    }
}

/// The result of a simulation.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Outcome {
    /// Shear modulus `G = slope of F_x / Lx against gamma` (Pa).
    #[serde(rename = "G_pa")]
    pub g_pa: f64,
    /// `R^2` of that fit.
    pub fit_r2: f64,
    /// Points in the fit.
    pub fit_points: usize,
    /// `lambda_max - lambda_min` of the contact-force fabric at the end of shear.
    pub anisotropy: f64,
    /// Contacts (pairs of bodies) in the anisotropy.
    pub anisotropy_contacts: usize,
    /// Vertical compression of the cell at the start of shear, `-dy / H`.
    pub compression_strain: f64,
    /// Largest principal strain in any grain at the end of shear.
    pub max_strain: f64,
    /// `F_x` at the end of the compression (N/m): about zero.
    pub fx_before_shear: f64,
    /// Worst penetration over the element size in any step.
    pub max_penetration_rel: f64,
    /// Largest quasi-static regularisation moment (N m / m); 0 in dynamic mode.
    pub max_regularisation_moment: f64,
    /// Steps (increments) of the whole run.
    pub steps: usize,
    /// Newton iterations of the whole run (of its steps as recorded).
    pub newton_iterations: usize,
    /// Newton iterations of attempts that failed and were made again (a
    /// quasi-static solve retried at a higher rigid regularisation, an
    /// increment or a step cut in halves), not in `newton_iterations`.
    pub discarded_newton_iterations: usize,
    /// The model version that computed it, its mode's
    /// ([`crate::experiment::model_version`]).
    pub model_version: u32,
    /// Degrees of freedom per grain.
    pub dofs_per_grain: usize,
    /// Number of grains.
    pub n_grains: usize,
    /// Wall time of the whole run (s).
    pub wall_s: f64,
    /// Of which building the design's model (s).
    pub setup_s: f64,
    /// Of which the steps (s).
    pub steps_s: f64,
    /// No flag raised.
    pub valid: bool,
    /// Why the result is not sound (empty when it is).
    pub flags: Vec<Flag>,
    /// The per-step record.
    #[serde(skip)]
    pub curve: Vec<StepRecord>,
}

/// A body of the cell, for the pair forces.
#[derive(Debug, PartialEq, Eq, PartialOrd, Ord, Clone, Copy)]
pub enum Body {
    /// A grain, by index.
    Grain(u32),
    /// A platen disk or a wall.
    Other(Master),
}

/// The total contact force of each touching pair of bodies (one per pair,
/// PROTOCOL.md section 5), as `(a, b, force on a)` with `a < b`; only
/// grain pairs unless `with_boundaries`.
pub fn pair_forces(contacts: &[ContactForce], with_boundaries: bool) -> Vec<(Body, Body, Point)> {
    let mut pair_force: std::collections::BTreeMap<(Body, Body), Point> = Default::default();
    for c in contacts {
        let ct = &c.contact;
        let slave = ct.id.grain;
        let other = match ct.id.master {
            Master::Grain(j) => Body::Grain(j),
            m => Body::Other(m),
        };
        if !with_boundaries && matches!(other, Body::Other(_)) {
            continue;
        }
        // Force on the slave grain from this node contact, and its pair key
        // ordered so that both passes of a grain pair land together.
        let f = [
            c.lambda * ct.normal[0] - c.tau * ct.tangent[0],
            c.lambda * ct.normal[1] - c.tau * ct.tangent[1],
        ];
        let (key, sign) = if Body::Grain(slave) <= other {
            ((Body::Grain(slave), other), 1.0)
        } else {
            ((other, Body::Grain(slave)), -1.0)
        };
        let e = pair_force.entry(key).or_insert([0.0, 0.0]);
        e[0] += sign * f[0];
        e[1] += sign * f[1];
    }
    pair_force.into_iter().map(|((a, b), f)| (a, b, f)).collect()
}

#[allow(clippy::too_many_arguments)]
pub(super) fn finish(
    params: &SimulationParams,
    scene: &Scene,
    solver: &StepSolver,
    curve: Vec<StepRecord>,
    mut flags: Vec<Flag>,
    compression_strain: f64,
    fx_before_shear: f64,
    gammas: &[f64],
    fxs: &[f64],
    steps: usize,
    steps_s: f64,
) -> Result<Outcome> {
    let lx = scene.layout.width_m();
    let counted: usize = curve.iter().map(|r| r.newton_iterations).sum();
    debug_assert!(
        solver.newton_iterations_made() >= counted,
        "the records count iterations the solver did not make"
    );
    let per_length: Vec<f64> = fxs.iter().map(|f| f / lx).collect();
    let fit = fit_line(gammas, &per_length, params.protocol.fit_gamma_min);
    let (g_pa, fit_r2, fit_points) = match fit {
        Some(f) => (f.slope, f.r2, f.points),
        None => {
            flags.push(Flag::NoFit);
            (f64::NAN, f64::NAN, 0)
        }
    };
    if fit.is_some_and(|f| f.r2.is_nan() || f.r2 < MIN_FIT_R2) {
        flags.push(Flag::PoorFit);
    }
    // Anisotropy: one total force per touching pair of bodies.
    let pairs = pair_forces(&solver.contacts, params.anisotropy_with_boundaries);
    let forces: Vec<Point> = pairs.iter().map(|p| p.2).collect();
    let model = &scene.design.model;
    let mut max_strain: f64 = 0.0;
    for g in &scene.grains {
        let (ratio, strain) = model.deformation_extremes(&g.state.u);
        if ratio <= 0.0 {
            if !flags.contains(&Flag::ElementInverted) {
                flags.push(Flag::ElementInverted);
            }
            continue;
        }
        max_strain = max_strain.max(strain);
        if void_crosses(model, g) && !flags.contains(&Flag::VoidSelfContact) {
            flags.push(Flag::VoidSelfContact);
        }
    }
    if max_strain > SMALL_STRAIN_LIMIT {
        flags.push(Flag::BeyondSmallStrain);
    }
    let max_pen = curve.iter().map(|r| r.max_penetration_rel).fold(0.0, f64::max);
    if max_pen > PENETRATION_TOL_REL {
        flags.push(Flag::PenetrationExceeded);
    }
    let fx_max = fxs.iter().fold(0.0f64, |m, f| m.max(f.abs()));
    let max_moment = curve.iter().map(|r| r.regularisation_moment).fold(0.0, f64::max);
    if matches!(params.mode, Mode::QuasiStatic { .. })
        && max_moment > REGULARISATION_MOMENT_REL * fx_max * params.radius_m
    {
        flags.push(Flag::RegularisationMoment);
    }
    Ok(Outcome {
        g_pa,
        fit_r2,
        fit_points,
        anisotropy: anisotropy(&forces),
        anisotropy_contacts: forces.len(),
        compression_strain,
        max_strain,
        fx_before_shear,
        max_penetration_rel: max_pen,
        max_regularisation_moment: max_moment,
        steps,
        newton_iterations: counted,
        discarded_newton_iterations: solver.newton_iterations_made().saturating_sub(counted),
        model_version: super::model_version(&params.mode),
        dofs_per_grain: model.n_dofs(),
        n_grains: scene.grains.len(),
        wall_s: steps_s,
        setup_s: 0.0,
        steps_s,
        valid: flags.is_empty(),
        flags,
        curve,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::experiment::{DesignData, Scene, SimulationParams};
    use crate::geometry::Design;

    #[test]
    fn a_void_folded_through_itself_is_found_crossing() {
        let mut p = SimulationParams::new(Design::new(12, 0.30).unwrap(), 1, 1);
        p.mesh.size_m = 1e-3;
        let mut scene = Scene::new(&p, std::sync::Arc::new(DesignData::build(&p).unwrap())).unwrap();
        let model = scene.design.model.clone();
        assert!(!void_crosses(&model, &scene.grains[0]), "the undeformed void");
        // One void node pushed through the void to just beyond its far side.
        let lp = &model.space.void_loop;
        let (a, b) = (lp[0], lp[lp.len() / 2]);
        let (pa, pb) = (model.space.nodes[a], model.space.nodes[b]);
        let g = &mut scene.grains[0];
        g.state.u[2 * a] = 1.05 * pb[0] - pa[0];
        g.state.u[2 * a + 1] = 1.05 * pb[1] - pa[1];
        assert!(void_crosses(&model, g), "the folded void");
        // A small displacement of the same node does not cross anything.
        g.state.u[2 * a] = 0.01 * (pb[0] - pa[0]);
        g.state.u[2 * a + 1] = 0.01 * (pb[1] - pa[1]);
        assert!(!void_crosses(&model, g));
    }
}
