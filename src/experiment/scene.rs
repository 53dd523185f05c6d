//! The shear cell as the solver sees it: one shared grain model per design
//! (condensed onto its outer boundary), each grain's frame and state, the top
//! platen as a rigid body, the bottom platen and the walls.

use std::sync::Arc;

use crate::error::Result;
use crate::fem::condensed::{BoundaryCompliance, RigidModes};
use crate::fem::{GrainModel, NewmarkState, Scheme, StepFactor};
use crate::geometry::{rotate_sc, CellLayout, Disk, GrainShape, Orientations, Point};
use crate::mesh::GrainMesh;

use super::params::{Mode, SimulationParams};

/// What every grain of a design shares: the model, its step factorisation
/// and its boundary compliance, and the outer loop's reference geometry.
pub struct DesignData {
    /// The FE model in the reference orientation.
    pub model: Arc<GrainModel>,
    /// The factorised effective matrix of the scheme.
    pub factor: Arc<StepFactor>,
    /// `S = B K_eff^-1 B^T` over the outer-boundary DOFs.
    pub compliance: Arc<BoundaryCompliance>,
    /// The grain's rigid-body modes (for the quasi-static regularisation).
    pub rigid: Arc<RigidModes>,
    /// Reference (local) positions of the outer loop's nodes (m).
    pub outer_ref: Vec<Point>,
    /// Polar angle of each outer-loop node in the reference frame, increasing.
    pub outer_angle: Vec<f64>,
    /// Tributary length of each outer-loop node (m).
    pub tributary_m: Vec<f64>,
    /// Mass of one grain (kg per metre of depth), from its mass matrix.
    pub mass_kg_m: f64,
    /// Dynamic mode, where the compression's time step differs from the
    /// shear's ([`SimulationParams::compression_dt_s`]): the design's data
    /// at the compression's step (the same model, its own factorisation
    /// and compliance). `None`: the compression uses these.
    pub compression: Option<Arc<DesignData>>,
    /// Dynamic mode: the design's data at half this time step, made when a
    /// step first needs to be cut back ([`DesignData::halved`]).
    halved: std::sync::OnceLock<std::result::Result<Arc<DesignData>, String>>,
}

impl DesignData {
    /// What identifies a design's data: two parameter sets with the same
    /// key share it (design, radius, mesh, element order, material, mass
    /// treatment and the scheme that the factorisation depends on).
    pub fn cache_key(params: &SimulationParams) -> String {
        serde_json::to_string(&(
            params.design,
            params.radius_m,
            params.mesh,
            params.order,
            params.material,
            params.mass,
            scheme(params),
            compression_scheme(params),
        ))
        .expect("parameters serialise")
    }

    /// Meshes, assembles, factorises and condenses the design of `params`.
    pub fn build(params: &SimulationParams) -> Result<Self> {
        let shape = GrainShape::new(params.design, params.radius_m)?;
        let mesh = GrainMesh::reference(&shape, &params.mesh)?;
        let model = GrainModel::with_mass(&mesh, params.order, &params.material, params.mass)?;
        let model = Arc::new(model);
        let mut data = Self::stepping(&model, scheme(params))?;
        let compression = compression_scheme(params);
        if compression != data.factor.scheme {
            data.compression = Some(Arc::new(Self::stepping(&model, compression)?));
        }
        Ok(data)
    }

    /// `model` factorised for `scheme`, and condensed.
    fn stepping(model: &Arc<GrainModel>, scheme: Scheme) -> Result<Self> {
        Self::from_parts(model.clone(), Arc::new(model.step_factor(scheme)?))
    }

    /// The data the compression and the shear of a run with `params` step
    /// with, in that order (the compression's: this design's own or its
    /// [`DesignData::compression`]); an error where either was factorised
    /// for other parameters.
    pub fn stages(self: &Arc<Self>, params: &SimulationParams) -> Result<(Arc<DesignData>, Arc<DesignData>)> {
        let check = |stage: &Arc<DesignData>, wanted: Scheme, what: &str| {
            if stage.factor.scheme == wanted {
                Ok(stage.clone())
            } else {
                Err(crate::error::Error::Numerical(format!(
                    "the design data were factorised for {:?}, {what} steps with {wanted:?}: build them from the run's parameters (DesignData::build)",
                    stage.factor.scheme
                )))
            }
        };
        let shear = check(self, scheme(params), "the shear")?;
        let compression = check(
            self.compression.as_ref().unwrap_or(self),
            compression_scheme(params),
            "the compression",
        )?;
        Ok((compression, shear))
    }

    /// From an existing model and factorisation (e.g. from a cache).
    pub fn from_parts(model: Arc<GrainModel>, factor: Arc<StepFactor>) -> Result<Self> {
        let s = &model.space;
        let outer_ref: Vec<Point> = s.outer_loop.iter().map(|&i| s.nodes[i]).collect();
        let mut outer_angle = Vec::with_capacity(outer_ref.len());
        let mut last = f64::NEG_INFINITY;
        for p in &outer_ref {
            let mut a = p[1].atan2(p[0]);
            while a < last {
                a += 2.0 * std::f64::consts::PI;
            }
            outer_angle.push(a);
            last = a;
        }
        let m = outer_ref.len();
        let dist = |a: Point, b: Point| (b[0] - a[0]).hypot(b[1] - a[1]);
        let tributary_m = (0..m)
            .map(|k| {
                0.5 * (dist(outer_ref[(k + m - 1) % m], outer_ref[k]) + dist(outer_ref[k], outer_ref[(k + 1) % m]))
            })
            .collect();
        let compliance = Arc::new(BoundaryCompliance::new(&factor, model.outer_dofs()));
        let mass_kg_m = model.mass_total_kg_m();
        let rigid = Arc::new(RigidModes::new(&model, &compliance.dofs)?);
        Ok(DesignData {
            model,
            factor,
            compliance,
            rigid,
            outer_ref,
            outer_angle,
            tributary_m,
            mass_kg_m,
            compression: None,
            halved: std::sync::OnceLock::new(),
        })
    }

    /// The design's data at half this time step (dynamic mode), factorised
    /// on first use and kept (several workers asking at once build it
    /// once); an error in quasi-static mode.
    pub fn halved(&self) -> Result<Arc<DesignData>> {
        let Scheme::Newmark { dt_s, damping, gamma_n } = self.factor.scheme else {
            return Err(crate::error::Error::Numerical(
                "a quasi-static increment has no time step to halve".into(),
            ));
        };
        self.halved
            .get_or_init(|| {
                let half = Scheme::Newmark {
                    dt_s: 0.5 * dt_s,
                    damping,
                    gamma_n,
                };
                Self::stepping(&self.model, half)
                    .map(Arc::new)
                    .map_err(|e| e.to_string())
            })
            .clone()
            .map_err(crate::error::Error::Numerical)
    }

    /// Number of outer-loop nodes.
    pub fn n_outer(&self) -> usize {
        self.outer_ref.len()
    }
}

/// The step scheme of a simulation's mode (the shear's: average
/// acceleration, the protocol's rule).
pub fn scheme(params: &SimulationParams) -> Scheme {
    match params.mode {
        Mode::Dynamic { dt_s } => Scheme::Newmark {
            dt_s,
            damping: params.damping,
            gamma_n: crate::fem::AVERAGE_ACCELERATION,
        },
        Mode::QuasiStatic {
            regularisation_per_s2, ..
        } => Scheme::QuasiStatic { regularisation_per_s2 },
    }
}

/// The step scheme of a simulation's compression: in dynamic mode at
/// [`SimulationParams::compression_dt_s`] with the rule of
/// [`SimulationParams::compression_gamma_n`].
pub fn compression_scheme(params: &SimulationParams) -> Scheme {
    match params.compression_dt_s() {
        Some(dt_s) => Scheme::Newmark {
            dt_s,
            damping: params.damping,
            gamma_n: params.compression_gamma_n(),
        },
        None => scheme(params),
    }
}

/// One grain of the cell.
#[derive(Clone)]
pub struct Grain {
    /// Centre in the undeformed cell (m).
    pub centre: Point,
    /// Orientation (radians).
    pub theta: f64,
    /// `theta.sin_cos()`, computed once.
    pub sin_cos: (f64, f64),
    /// Displacement, velocity, acceleration in the grain's own frame.
    pub state: NewmarkState,
    /// What the step solver prepared for the next step when it advanced
    /// the grain; `None` until then. Whoever changes `state` otherwise must
    /// reset it.
    pub prepared: Option<Prepared>,
}

/// A grain's next step, prepared when its last one completed.
#[derive(Debug, Clone)]
pub struct Prepared {
    /// The effective right-hand side under no contact force.
    pub rhs: Vec<f64>,
    /// The kinetic energy (J/m) of the grain's state.
    pub kinetic: f64,
    /// The state's images under the matrices (Newmark scheme only), from
    /// which the next right-hand side follows without a pass over them.
    pub images: Option<crate::fem::StateImages>,
}

impl Grain {
    /// The rigid rotation (rad) of the grain's outer boundary under the
    /// field `w` (its displacement, or with `dz` its boundary increments
    /// added, `2 n_outer` values; or its velocity or acceleration, for the
    /// rate): `sum X x w / sum |X|^2` over the outer nodes (`X` their
    /// reference positions, all in the grain's frame).
    pub fn boundary_rotation(design: &DesignData, w: &[f64], dz: Option<&[f64]>) -> f64 {
        let (mut num, mut den) = (0.0, 0.0);
        for (k, (x, &node)) in design.outer_ref.iter().zip(&design.model.space.outer_loop).enumerate() {
            let (mut wx, mut wy) = (w[2 * node], w[2 * node + 1]);
            if let Some(dz) = dz {
                wx += dz[2 * k];
                wy += dz[2 * k + 1];
            }
            num += x[0] * wy - x[1] * wx;
            den += x[0] * x[0] + x[1] * x[1];
        }
        num / den
    }

    /// Turns the grain's frame by `phi` (rad) with every node left where it
    /// is: the displacement is re-expressed in the turned frame, `u' =
    /// R(-phi) (X + u) - X`, so that the rotation `phi` it carried as the
    /// strain-free linear field `phi (-y, x)` (which stretches the outline
    /// by `phi^2 R / 2` and leaves the deformation unturned) is the
    /// frame's. The velocity and acceleration are re-expressed alike,
    /// every nodal vector turned by `-phi`, so that every node keeps its
    /// velocity and acceleration in the cell and the kinetic energy is
    /// unchanged (the mass matrix commutes with a turn of every nodal
    /// vector); a spin `omega` is kept to `O(phi^2)`. The prepared next
    /// step is dropped (it is made again from the state).
    ///
    /// Until session 23 the velocity and acceleration kept their rigid
    /// rates about the centre, measured on the outer boundary, unturned,
    /// and had only the rest turned. On a vibrating grain that rate is not
    /// the body's (the outer nodes are massless and carry the vibration),
    /// and the turns pumped energy: an undamped free peanut, deformed by a
    /// few per cent and spun at 20 rad/s, had 18 times its energy after
    /// 2000 steps with turns at 1e-3 rad, and 1.02 times at 1e-4; turned
    /// alike, 0.99976 and 0.99979 (the test
    /// `an_undamped_free_grain_keeps_its_energy_when_its_frame_turns`).
    pub fn turn_frame(&mut self, design: &DesignData, phi: f64) {
        let back = (-phi).sin_cos();
        let nodes = &design.model.space.nodes;
        let NewmarkState { u, v, a } = &mut self.state;
        crate::fem::turn_pairs(back, v);
        crate::fem::turn_pairs(back, a);
        for (i, x) in nodes.iter().enumerate() {
            let q = rotate_sc([x[0] + u[2 * i], x[1] + u[2 * i + 1]], back);
            u[2 * i] = q[0] - x[0];
            u[2 * i + 1] = q[1] - x[1];
        }
        self.theta += phi;
        self.sin_cos = self.theta.sin_cos();
        self.prepared = None;
    }

    /// Global position of outer-loop node `k` with the boundary increment `dz` (local, 2 values).
    #[inline]
    pub fn position(&self, design: &DesignData, k: usize, dz: [f64; 2]) -> Point {
        let d = design.model.space.outer_loop[k];
        let x = design.outer_ref[k];
        let p = [
            x[0] + self.state.u[2 * d] + dz[0],
            x[1] + self.state.u[2 * d + 1] + dz[1],
        ];
        let q = rotate_sc(p, self.sin_cos);
        [self.centre[0] + q[0], self.centre[1] + q[1]]
    }
}

/// The top platen: a rigid body of `c + 1` disks moving together.
#[derive(Debug, Clone)]
pub struct Platen {
    /// Horizontal displacement (m).
    pub x: f64,
    /// Vertical displacement (m), negative when compressed.
    pub y: f64,
    /// Vertical velocity (m/s).
    pub vy: f64,
    /// Vertical acceleration (m/s^2).
    pub ay: f64,
    /// Mass (kg per metre of depth).
    pub mass_kg_m: f64,
    /// Vertical dashpot of the force-driven platen (N s / m per metre of
    /// depth), set by the compression before each step.
    pub damping_n_s_m2: f64,
}

/// The whole cell.
#[derive(Clone)]
pub struct Scene {
    /// Layout.
    pub layout: CellLayout,
    /// The design's shared data.
    pub design: Arc<DesignData>,
    /// Grains, in lattice order.
    pub grains: Vec<Grain>,
    /// Bottom platen disks (fixed).
    pub bottom: Vec<Disk>,
    /// Top platen disks in the undeformed position.
    pub top_ref: Vec<Disk>,
    /// The top platen's motion.
    pub platen: Platen,
}

impl Scene {
    /// Steps on with `design`'s data (the same model factorised for
    /// another time step): each grain's next right-hand side, prepared
    /// with the data before, is made again from its state. Returns the
    /// data before.
    pub fn switch_design(&mut self, design: Arc<DesignData>) -> Arc<DesignData> {
        for g in &mut self.grains {
            g.prepared = None;
        }
        std::mem::replace(&mut self.design, design)
    }

    /// The undeformed, unloaded cell.
    pub fn new(params: &SimulationParams, design: Arc<DesignData>) -> Result<Self> {
        let layout = params.layout()?;
        let orientations = Orientations::new(params.orientation, &params.design, layout.n_grains());
        let n = design.model.n_dofs();
        let grains = layout
            .grain_centres()
            .into_iter()
            .zip(orientations.0)
            .map(|(centre, theta)| Grain {
                centre,
                theta,
                sin_cos: theta.sin_cos(),
                state: NewmarkState::at_rest(n),
                prepared: None,
            })
            .collect();
        let r = params.radius_m;
        let mass = params
            .protocol
            .platen_mass_kg_m
            .unwrap_or(params.material.density_kg_m3 * std::f64::consts::PI * r * r * (layout.columns + 1) as f64);
        Ok(Scene {
            layout,
            grains,
            bottom: layout.bottom_platen(),
            top_ref: layout.top_platen(),
            platen: Platen {
                x: 0.0,
                y: 0.0,
                vy: 0.0,
                ay: 0.0,
                mass_kg_m: mass,
                damping_n_s_m2: 0.0,
            },
            design,
        })
    }

    /// Current centre of top disk `k`.
    pub fn top_disk_centre(&self, k: usize, dy: f64) -> Point {
        let c = self.top_ref[k].centre;
        [c[0] + self.platen.x, c[1] + self.platen.y + dy]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fem::GrainStepper;
    use crate::geometry::Design;

    /// One coarse grain of `design`, at rest.
    fn one_grain(design: Design) -> Scene {
        let mut p = SimulationParams::new(design, 1, 1);
        p.mesh.size_m = 1e-3;
        Scene::new(&p, Arc::new(DesignData::build(&p).unwrap())).unwrap()
    }

    /// Every node's global position (m).
    fn positions(scene: &Scene) -> Vec<Point> {
        let g = &scene.grains[0];
        let u = &g.state.u;
        (scene.design.model.space.nodes.iter().enumerate())
            .map(|(i, x)| {
                let q = rotate_sc([x[0] + u[2 * i], x[1] + u[2 * i + 1]], g.sin_cos);
                [g.centre[0] + q[0], g.centre[1] + q[1]]
            })
            .collect()
    }

    /// The outer nodes' mean distance from the grain's centre, less its
    /// undeformed value (m).
    fn outline_stretch(scene: &Scene) -> f64 {
        let d = &scene.design;
        let u = &scene.grains[0].state.u;
        let n = d.outer_ref.len() as f64;
        (d.outer_ref.iter().zip(&d.model.space.outer_loop))
            .map(|(x, &node)| {
                let p = [x[0] + u[2 * node], x[1] + u[2 * node + 1]];
                (p[0].hypot(p[1]) - x[0].hypot(x[1])) / n
            })
            .sum()
    }

    #[test]
    fn turning_a_frame_leaves_every_node_where_it_is_and_keeps_the_spin() {
        let mut scene = one_grain(Design::new(2, 0.16).unwrap());
        let design = scene.design.clone();
        let (theta, omega, alpha) = (0.03, 7.0, -400.0);
        let g = &mut scene.grains[0];
        // A rigid rotation, a deformation of a few per cent, and a spin.
        for (i, x) in design.model.space.nodes.iter().enumerate() {
            let d = [0.02 * x[0] + 0.01 * x[1], 0.005 * x[0] - 0.03 * x[1]];
            g.state.u[2 * i] = -theta * x[1] + d[0];
            g.state.u[2 * i + 1] = theta * x[0] + d[1];
            g.state.v[2 * i] = -omega * x[1] + 0.1 * d[0] + 1e-3;
            g.state.v[2 * i + 1] = omega * x[0] + 0.1 * d[1];
            g.state.a[2 * i] = -alpha * x[1] + 10.0 * d[1];
            g.state.a[2 * i + 1] = alpha * x[0];
        }
        let before = positions(&scene);
        let g = &mut scene.grains[0];
        let phi = Grain::boundary_rotation(&design, &g.state.u, None);
        let rates = |g: &Grain| {
            (
                Grain::boundary_rotation(&design, &g.state.v, None),
                Grain::boundary_rotation(&design, &g.state.a, None),
            )
        };
        let (w0, a0) = rates(g);
        // The deformation's own rotation, (0.005 - 0.01) / 2, adds to theta.
        assert!((phi - (theta - 0.0025)).abs() < 1e-12, "the boundary's rotation {phi}");
        g.turn_frame(&design, phi);
        assert_eq!(g.theta, phi);
        assert!(g.prepared.is_none());
        let after = positions(&scene);
        let moved = before
            .iter()
            .zip(&after)
            .map(|(p, q)| (p[0] - q[0]).hypot(p[1] - q[1]))
            .fold(0.0, f64::max);
        assert!(moved < 1e-17, "a node moved by {moved:e} m");
        let g = &scene.grains[0];
        // The frame now carries the rotation: what is left in `u` is of the
        // order of the deformation's own rotation, not `theta`.
        let left = Grain::boundary_rotation(&design, &g.state.u, None);
        assert!(left.abs() < 0.02 * theta, "rotation left in u: {left}");
        // The spin and its rate are kept to `O(phi^2)` (every nodal vector
        // turned: `cos(phi) - 1 = -3.8e-4`, measured -3.76e-4).
        let (w1, a1) = rates(g);
        assert!((w1 - w0).abs() < 1e-3 * w0.abs(), "spin {w0} -> {w1}");
        assert!((a1 - a0).abs() < 1e-3 * a0.abs(), "spin rate {a0} -> {a1}");
    }

    #[test]
    fn a_spinning_free_grain_keeps_its_outline_when_its_frame_turns_with_it() {
        // A free donut spun at omega: in the linear model its rotation is
        // the strain-free field `theta (-y, x)`, so its outline stretches
        // as `R (sqrt(1 + theta^2) - 1)` exactly; turning its frame every
        // 1e-3 rad keeps it below `1e-5 R` (the turned stretch is a real
        // strain, which the grain then takes back elastically).
        let omega = 10.0;
        let stretch_after = |threshold: Option<f64>| -> (f64, f64, f64) {
            let mut scene = one_grain(Design::DONUT);
            let design = scene.design.clone();
            let g = &mut scene.grains[0];
            for (i, x) in design.model.space.nodes.iter().enumerate() {
                g.state.v[2 * i] = -omega * x[1];
                g.state.v[2 * i + 1] = omega * x[0];
            }
            let mut stepper = GrainStepper::new(&design.model, &design.factor);
            let zero = vec![0.0; design.model.n_dofs()];
            let Scheme::Newmark { .. } = design.factor.scheme else {
                unreachable!()
            };
            let dt = design.factor.scheme.newmark_rule().unwrap().dt;
            let steps = 500;
            for _ in 0..steps {
                let g = &mut scene.grains[0];
                stepper.step(&mut g.state, &zero);
                if let Some(t) = threshold {
                    let phi = Grain::boundary_rotation(&design, &g.state.u, None);
                    if phi.abs() > t {
                        g.turn_frame(&design, phi);
                    }
                }
            }
            let g = &scene.grains[0];
            let turned = g.theta + Grain::boundary_rotation(&design, &g.state.u, None);
            (outline_stretch(&scene), turned, omega * dt * steps as f64)
        };
        let r = 5e-3;
        let (fixed, turned, expected) = stretch_after(None);
        assert!(
            (turned - expected).abs() < 1e-9 * expected,
            "spun {turned} against {expected} rad"
        );
        let exact = r * ((1.0 + expected * expected).sqrt() - 1.0);
        assert!(
            (fixed - exact).abs() < 1e-6 * exact,
            "fixed frame: stretch {fixed:e} against {exact:e} m"
        );
        // Turning frames: each turn leaves the radial ringing it starts
        // (a real strain of `phi^2 / 2`) tilted by `phi` against the
        // current radius, which the linear kinematics then reads as a
        // little rotation: 3.9e-5 of the spin over 0.2 rad.
        let (co, turned, expected) = stretch_after(Some(1e-3));
        assert!(
            (turned - expected).abs() < 1e-4 * expected,
            "turning frames spun {turned} against {expected} rad"
        );
        // Each turn makes the stretch it carried (`phi^2 R / 2`, 3.6e-9 m at
        // 1.2e-3 rad a turn) a real strain, which the damping takes back in
        // about `beta` (1 ms, some eight turns): 4.3e-8 m stands, against
        // 9.9e-5 m in the fixed frame.
        assert!(
            co.abs() < 1e-5 * r && co.abs() < 1e-3 * fixed,
            "turning frames: stretch {co:e} m (fixed: {fixed:e})"
        );
    }

    #[test]
    fn an_undamped_free_grain_keeps_its_energy_when_its_frame_turns() {
        // A free peanut without damping, deformed by a few per cent and
        // spun at 20 rad/s, vibrating: Newmark's average acceleration keeps
        // `v^T M v / 2 + u^T K u / 2` exactly in a fixed frame, and a turn
        // of the frame that re-expresses the state (positions, velocities
        // and accelerations kept in the cell) must keep it too, but for
        // the outline's stretch `phi^2 R / 2` of each turn made a strain.
        // Measured: -2.4e-4 at 1e-3 rad a turn, -2.1e-4 at 1e-4, losses
        // (turning the rigid rates apart, as until session 23: +17.8 and
        // +2.2e-2).
        let mut p = SimulationParams::new(Design::new(2, 0.16).unwrap(), 1, 1);
        p.mesh.size_m = 1e-3;
        p.damping = crate::fem::Damping::NONE;
        let design = Arc::new(DesignData::build(&p).unwrap());
        let m = &design.model;
        let omega = 20.0;
        let run = |threshold: Option<f64>| -> (f64, f64) {
            let mut scene = Scene::new(&p, design.clone()).unwrap();
            let g = &mut scene.grains[0];
            for (i, x) in m.space.nodes.iter().enumerate() {
                g.state.u[2 * i] = 0.02 * x[0] + 0.01 * x[1];
                g.state.u[2 * i + 1] = 0.005 * x[0] - 0.03 * x[1];
                g.state.v[2 * i] = -omega * x[1];
                g.state.v[2 * i + 1] = omega * x[0];
            }
            let mut stepper = GrainStepper::new(m, &design.factor);
            let zero = vec![0.0; m.n_dofs()];
            let energy = |g: &Grain| m.kinetic_energy(&g.state.v) + m.strain_energy(&g.state.u);
            // The first 50 steps make the massless outer nodes consistent
            // with the rest (the energy they shed is not the test's).
            let (mut e0, mut theta0) = (0.0, 0.0);
            for k in 0..2050 {
                if k == 50 {
                    (e0, theta0) = (energy(g), g.theta);
                }
                stepper.step(&mut g.state, &zero);
                if let Some(t) = threshold {
                    let phi = Grain::boundary_rotation(&design, &g.state.u, None);
                    if phi.abs() > t {
                        g.turn_frame(&design, phi);
                    }
                }
            }
            (energy(g) / e0 - 1.0, g.theta - theta0)
        };
        let (fixed, _) = run(None);
        assert!(fixed.abs() < 1e-10, "fixed frame: energy changed by {fixed:e}");
        let spun = omega * 2000.0 * design.factor.scheme.newmark_rule().unwrap().dt;
        for threshold in [1e-3, 1e-4] {
            let (change, turned) = run(Some(threshold));
            // The frames followed the spin (1.68 rad against 1.6 from
            // omega t: the vibration carries angular momentum too).
            assert!(
                (turned - spun).abs() < 0.1 * spun,
                "frames turned by {turned} rad, the spin {spun} rad"
            );
            assert!(
                change.abs() < 1e-3,
                "turns every {threshold} rad: energy changed by {change:e}"
            );
        }
    }
}
