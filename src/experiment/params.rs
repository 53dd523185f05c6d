//! Every parameter of one virtual shear experiment, with the protocol's
//! defaults (PROTOCOL.md sections 1 to 5). SI units.

use crate::contact::ContactParams;
use crate::error::{Error, Result};
use crate::fem::{Damping, ElementOrder, MassTreatment, Material};
use crate::geometry::{CellLayout, Design, OrientationProtocol, DEFAULT_RADIUS_M};
use crate::mesh::MeshParams;

/// Dynamic (Newmark) or quasi-static loading.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum Mode {
    /// Implicit dynamics, Newmark average acceleration, time step `dt_s` (s).
    Dynamic {
        /// Time step (s). Default 4e-5.
        dt_s: f64,
    },
    /// Quasi-static load and strain increments.
    QuasiStatic {
        /// Load increments of the compression. Default 20.
        compression_increments: usize,
        /// Strain increments of the shear to `gamma_max`. Default 60.
        shear_increments: usize,
        /// Pseudo-inertia `c0` (1/s^2) that regularises the grains'
        /// deformation: each solve adds `c0 M du` to a grain (its rigid-body
        /// modes get their own regularisation, lowered from solve to solve
        /// by a rank-3 update of the one factorisation of `K + c0 M`). The
        /// solves of an increment are repeated from the state reached (a
        /// proximal point iteration) until `du` vanishes, and with it the
        /// regularisation force: the converged increment is the
        /// unregularised equilibrium. Default 1e5, well below the grains'
        /// elastic `omega^2` (above about 1e6 1/s^2), so their deformation
        /// settles in a solve or two (at version 10's 1e7 it took several:
        /// 39 peanuts needed 14 % more Newton iterations); the rank-3
        /// update to a rigid `c` far above `c0`
        /// loses about `c / c0` times the round-off (2e-7 relative at
        /// `c = 1e10`, the schedule's ceiling, tested).
        regularisation_per_s2: f64,
        /// The proximal iteration has converged when the regularisation
        /// force left at the last solve (the equilibrium residual of the
        /// unregularised problem), at its largest node or on the platen, is
        /// below this fraction of `P h`, the pressure's force on one
        /// element edge, and its moment about any grain centre below this
        /// fraction of `P Lx R`. Default 1e-5.
        proximal_tolerance_rel: f64,
        /// Proximal solves per increment before the run fails. Default 400.
        max_proximal_iterations: usize,
    },
}

impl Mode {
    /// The default quasi-static mode with `shear_increments` strain increments.
    pub fn quasi_static(shear_increments: usize) -> Mode {
        match Mode::QUASI_STATIC {
            Mode::QuasiStatic {
                compression_increments,
                regularisation_per_s2,
                proximal_tolerance_rel,
                max_proximal_iterations,
                ..
            } => Mode::QuasiStatic {
                compression_increments,
                shear_increments,
                regularisation_per_s2,
                proximal_tolerance_rel,
                max_proximal_iterations,
            },
            dynamic => dynamic,
        }
    }

    /// The mode's name, as its JSON `kind` and the store's `jobs.mode`
    /// spell it: `"dynamic"` or `"quasi_static"`.
    pub fn kind(&self) -> &'static str {
        match self {
            Mode::Dynamic { .. } => "dynamic",
            Mode::QuasiStatic { .. } => "quasi_static",
        }
    }

    /// The protocol's dynamic mode, `dt = 4e-5 s`.
    pub const DYNAMIC: Mode = Mode::Dynamic { dt_s: 4e-5 };
    /// The default quasi-static mode.
    pub const QUASI_STATIC: Mode = Mode::QuasiStatic {
        compression_increments: 20,
        shear_increments: 60,
        regularisation_per_s2: 1e5,
        proximal_tolerance_rel: 1e-5,
        max_proximal_iterations: 400,
    };
}

/// The loading protocol (PROTOCOL.md section 3).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Protocol {
    /// Confining pressure `P` (Pa): the top platen is pushed down by `P Lx`
    /// (N per metre of depth). Default 10 kPa.
    pub pressure_pa: f64,
    /// Duration of the smooth (smoothstep) ramp of the compression force (s). Default 5 ms.
    pub ramp_s: f64,
    /// Longest hold after the ramp while waiting for equilibrium (s). Default 50 ms.
    pub hold_max_s: f64,
    /// Equilibrium: top platen speed below this (m/s). Default 1e-4.
    pub equilibrium_speed_m_s: f64,
    /// Equilibrium: kinetic energy below this fraction of the strain energy. Default 1e-6.
    pub equilibrium_kinetic_rel: f64,
    /// Equilibrium: the packing's force on the top platen within this
    /// fraction of `P Lx` of the load. Default 1e-4. Without it a ringing
    /// platen passed the speed and energy criteria at a turning point of
    /// its oscillation (at rest for an instant, out of balance by the
    /// ring's amplitude): up to model version 12 a coarse 39-grain
    /// compression under a light dashpot ended so, 0.34 % out of balance
    /// and 0.7 % less compressed than its equilibrium.
    #[serde(default = "default_equilibrium_force_rel")]
    pub equilibrium_force_rel: f64,
    /// Horizontal speed of the top platen during shear `Vx` (m/s). Default 0.1.
    pub shear_speed_m_s: f64,
    /// The platen's speed rises smoothly from 0 to `Vx` over this time (s)
    /// at the start of a dynamic shear, so that the shear does not start
    /// with a velocity jump. Default 0.5 ms.
    pub shear_ramp_s: f64,
    /// Final shear strain `gamma = dx / H`. Default 0.03.
    pub gamma_max: f64,
    /// `G` is fitted over `gamma >= fit_gamma_min`. Default 0.005.
    pub fit_gamma_min: f64,
    /// Mass of the top platen (kg per metre of depth) in dynamic mode; `None`
    /// (default) takes its `c + 1` disks as solid rubber of the grains' density.
    pub platen_mass_kg_m: Option<f64>,
    /// Dynamic compression: a vertical dashpot on the force-driven top
    /// platen, as a fraction of the critical damping of the packing's
    /// fundamental vertical mode: the platen's mass plus half the grains'
    /// (a column's modal mass at its top) on the packing's secant stiffness
    /// `|F_y| / |dy|` (at most `E Lx / H`, the cell as solid rubber). It
    /// damps the platen's ringing on the packing, which otherwise decays
    /// slowly and makes most of a run's steps, and it changes no
    /// equilibrium (it acts on the platen's velocity only, which is zero at
    /// rest, and not at all during shear, when the platen's height is
    /// frozen). Default 0.5. Up to model version 11 the mass was the
    /// platen's alone.
    pub platen_damping_ratio: f64,
    /// Dynamic compression: its time step as a multiple of `dt` (the
    /// shear's). `None` (default): `COMPRESSION_DT_FACTOR` (4) times `dt`,
    /// but not above `COMPRESSION_DT_MAX_S` (1.6e-4 s) unless `dt` is, and
    /// above `COMPRESSION_DT_PRESSURE_PA` (10 kPa, the default pressure) a
    /// factor smaller in proportion to the pressure, at least 1. The
    /// compression only prepares the packing: what the shear starts from is
    /// its static equilibrium under `P Lx`, reached over the same ramp,
    /// dashpot and criteria in about the same physical time (some 21 ms for
    /// 39 peanuts) in fewer steps. Its steps are Newmark's with numerical
    /// damping ([`Protocol::compression_gamma_n`]), without which steps
    /// longer than `2 dt` did not come to rest or failed at high friction
    /// (model version 18). README, "Compression time step". Added in model
    /// version 18 (up to 17: always `dt`; 18: `2 dt` at most 8e-5 s below
    /// a friction of 0.05, else `dt`, average acceleration).
    #[serde(default)]
    pub compression_dt_factor: Option<f64>,
    /// Dynamic compression: Newmark's `gamma_N` of its steps
    /// ([`crate::fem::NewmarkRule`], `beta_N = (gamma_N + 1/2)^2 / 4`).
    /// `None` (default): `COMPRESSION_GAMMA_N` (0.6), which damps what a
    /// step does not resolve, where average acceleration (1/2, the shear's
    /// rule, the protocol's) keeps the grains' stiff overdamped modes
    /// alternating from step to step, undamped. Model version 19.
    #[serde(default)]
    pub compression_gamma_n: Option<f64>,
}

/// The dynamic compression's default time step as a multiple of `dt`
/// (see [`Protocol::compression_dt_factor`]).
pub const COMPRESSION_DT_FACTOR: f64 = 4.0;

/// Above this confining pressure (Pa) the dynamic compression's default
/// factor shrinks in proportion to the pressure, down to 1 (`dt`): the
/// packing moves about in proportion to `P` a step, and so no further a
/// step than at the default pressure. At 1 MPa five donuts' compression
/// at `4 dt` failed a step that halves and quarters did not complete (at a
/// strain of 26 %, before the collapse that at `dt` and `2 dt` is
/// flagged); at 0.3 MPa it took 21 Newton iterations a step against 3.8
/// at `dt` (10.7 against 5.7 s), collapsing either way.
pub const COMPRESSION_DT_PRESSURE_PA: f64 = 1e4;

/// The dynamic compression's default time step is at most this (s), or
/// `dt` where that is longer (four times the protocol's `dt`).
pub const COMPRESSION_DT_MAX_S: f64 = 1.6e-4;

/// Newmark's `gamma_N` of the dynamic compression's steps by default (see
/// [`Protocol::compression_gamma_n`]).
pub const COMPRESSION_GAMMA_N: f64 = 0.6;

/// The dynamic compression's steps below `mu_p = 0.05` (the low-friction
/// regime, `SLIP_COUPLING_MU`) are solved to this many times the Newton
/// tolerance (`1e-6 h` at the default `1e-7 h`): the compression only
/// prepares the packing, and its path enters the shear through the
/// equilibrium it ends in, which that moves by about 1e-5 of `G` (39 and
/// 137 peanuts: 0 and 1.4e-5; 39 grains of `N_lobe = 42`: 0), while it
/// saves 13 to 32 % of the compression's Newton iterations, most of them
/// in the rounds that correct the friction states (their precision is the
/// tolerance's). At higher friction it saves nothing (39 grains of
/// `N_lobe = 4` at `mu_p = 0.5` and 0.9: -4 and +5 % of the compression's
/// iterations, `G` -9e-5 and -3e-5) and the compression keeps the shear's
/// tolerance. Model version 21 (docs/performance-history.md, "Version 21
/// changes the model in one place").
pub const COMPRESSION_NEWTON_FACTOR: f64 = 10.0;

fn default_equilibrium_force_rel() -> f64 {
    1e-4
}

impl Default for Protocol {
    fn default() -> Self {
        Protocol {
            pressure_pa: 10e3,
            ramp_s: 5e-3,
            hold_max_s: 50e-3,
            equilibrium_speed_m_s: 1e-4,
            equilibrium_kinetic_rel: 1e-6,
            equilibrium_force_rel: default_equilibrium_force_rel(),
            shear_speed_m_s: 0.1,
            shear_ramp_s: 0.5e-3,
            gamma_max: 0.03,
            fit_gamma_min: 0.005,
            platen_mass_kg_m: None,
            platen_damping_ratio: 0.5,
            compression_dt_factor: None,
            compression_gamma_n: None,
        }
    }
}

/// Newton-Raphson settings.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct NewtonParams {
    /// Convergence when the boundary residual (a displacement mismatch,
    /// which bounds the error) is below `tolerance_rel * h` (m), `h` the
    /// element size. Default 1e-7 (5e-11 m at the default mesh: G of five
    /// peanuts is 7e-5 from its converged value, 3e-6 at 1e-8; README).
    pub tolerance_rel: f64,
    /// Iterations before a step fails. Default 50.
    pub max_iterations: usize,
    /// How each Newton system is solved. Default `condensed`.
    #[serde(default)]
    pub linear_solver: LinearSolver,
    /// The dynamic compression's steps are solved to this many times
    /// `tolerance_rel`, at least 1. `None` (default):
    /// `COMPRESSION_NEWTON_FACTOR` (10) below `mu_p = 0.05`, 1 at and
    /// above. Model version 21.
    #[serde(default)]
    pub compression_factor: Option<f64>,
}

/// How the Newton system of the contact problem is solved (both solve the
/// same discrete model; `tests/experiment.rs` checks that they agree).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LinearSolver {
    /// In the outer-boundary space: each grain condensed once per design
    /// onto its outer boundary (a dense compliance `S`), the Newton matrix
    /// inverted with the Woodbury identity through the small contact matrix.
    #[default]
    Condensed,
    /// The reference: the global sparse system of every grain's effective
    /// stiffness plus the contact stiffness, factored in every Newton
    /// iteration, and every compliance product a solve; no condensation.
    Direct,
}

impl Default for NewtonParams {
    fn default() -> Self {
        NewtonParams {
            tolerance_rel: 1e-7,
            max_iterations: 50,
            linear_solver: LinearSolver::Condensed,
            compression_factor: None,
        }
    }
}

/// The largest accepted [`SimulationParams::corotation_threshold_rad`]:
/// above it a grain's outline is stretched by more than `t^2 R / 2 =
/// 5e-3 R` before its frame turns.
pub const MAX_COROTATION_THRESHOLD_RAD: f64 = 0.1;

/// Everything one simulation needs.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimulationParams {
    /// The void design.
    pub design: Design,
    /// Grain radius `R` (m).
    pub radius_m: f64,
    /// Columns of the cell.
    pub columns: usize,
    /// Rows of the cell (odd).
    pub rows: usize,
    /// Orientations.
    pub orientation: OrientationProtocol,
    /// Mesh parameters.
    pub mesh: MeshParams,
    /// Element order.
    pub order: ElementOrder,
    /// Material.
    pub material: Material,
    /// Rayleigh damping (dynamic mode).
    pub damping: Damping,
    /// Mass matrix: massless outer boundary (default) or consistent.
    pub mass: MassTreatment,
    /// Dynamic or quasi-static.
    pub mode: Mode,
    /// Loading protocol.
    pub protocol: Protocol,
    /// Contact parameters.
    pub contact: ContactParams,
    /// Newton settings.
    pub newton: NewtonParams,
    /// Whether the anisotropy includes the contacts with platens and walls
    /// (default false: grain-grain contacts only).
    pub anisotropy_with_boundaries: bool,
    /// Co-rotational grain frames (opt-in, beyond the protocol's linear
    /// model; see the README's "Rotations"): after every step (dynamic
    /// mode) or increment (quasi-static mode), a grain whose outer
    /// boundary has turned by more than this angle (rad) in its frame has
    /// its frame turned with it (`StepSolver::turn_frames`). `None`
    /// (default): each grain's frame stays at its placed orientation and
    /// its rotation is the linear field, as up to now. Not written when
    /// `None`, so that the jobs' canonical parameters, and their ids, are
    /// unchanged.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub corotation_threshold_rad: Option<f64>,
}

impl SimulationParams {
    /// The fields left out of the serialised parameters while unset (so
    /// that the jobs' canonical parameters, and their ids, do not change
    /// with them unset); a campaign spec's `base` may still set them.
    pub const OPTIONAL_FIELDS: &'static [&'static str] = &["corotation_threshold_rad"];

    /// The protocol's defaults for `design` in a `columns x rows` cell, uniform `theta = 0`.
    pub fn new(design: Design, columns: usize, rows: usize) -> Self {
        SimulationParams {
            design,
            radius_m: DEFAULT_RADIUS_M,
            columns,
            rows,
            orientation: OrientationProtocol::Uniform { theta_deg: 0.0 },
            mesh: MeshParams::default(),
            order: ElementOrder::Linear,
            material: Material::default(),
            damping: Damping::default(),
            mass: MassTreatment::MasslessOuterBoundary,
            mode: Mode::DYNAMIC,
            protocol: Protocol::default(),
            contact: ContactParams::default(),
            newton: NewtonParams::default(),
            anisotropy_with_boundaries: false,
            corotation_threshold_rad: None,
        }
    }

    /// The dynamic compression's time step (s): `dt` times
    /// [`Protocol::compression_dt_factor`] or its default; `None` in
    /// quasi-static mode.
    pub fn compression_dt_s(&self) -> Option<f64> {
        let Mode::Dynamic { dt_s } = self.mode else {
            return None;
        };
        Some(match self.protocol.compression_dt_factor {
            Some(k) => k * dt_s,
            None => {
                let pressure = (COMPRESSION_DT_PRESSURE_PA / self.protocol.pressure_pa).min(1.0);
                let factor = (COMPRESSION_DT_FACTOR * pressure).max(1.0);
                (factor * dt_s).min(COMPRESSION_DT_MAX_S.max(dt_s))
            }
        })
    }

    /// Newmark's `gamma_N` of the dynamic compression's steps (see
    /// [`Protocol::compression_gamma_n`]).
    pub fn compression_gamma_n(&self) -> f64 {
        self.protocol.compression_gamma_n.unwrap_or(COMPRESSION_GAMMA_N)
    }

    /// The dynamic compression's Newton tolerance as a multiple of the
    /// shear's ([`NewtonParams::compression_factor`] or its default); 1 in
    /// quasi-static mode.
    pub fn compression_newton_factor(&self) -> f64 {
        match (self.mode, self.newton.compression_factor) {
            (Mode::QuasiStatic { .. }, _) => 1.0,
            (Mode::Dynamic { .. }, Some(k)) => k,
            (Mode::Dynamic { .. }, None) if self.contact.friction < super::solver::SLIP_COUPLING_MU => {
                COMPRESSION_NEWTON_FACTOR
            }
            (Mode::Dynamic { .. }, None) => 1.0,
        }
    }

    /// These parameters with the compression's time step as the dynamic
    /// mode's and its Newton tolerance
    /// ([`SimulationParams::compression_newton_factor`] times the
    /// shear's); the same in quasi-static mode.
    pub fn for_compression(&self) -> SimulationParams {
        let mut p = self.clone();
        if let Some(dt_s) = self.compression_dt_s() {
            p.mode = Mode::Dynamic { dt_s };
            p.newton.tolerance_rel *= self.compression_newton_factor();
        }
        p
    }

    /// The cell layout.
    pub fn layout(&self) -> Result<CellLayout> {
        CellLayout::new(self.columns, self.rows, self.radius_m)
    }

    /// Checks every parameter before any work starts.
    pub fn validate(&self) -> Result<()> {
        self.layout()?;
        self.mesh.validate(self.radius_m)?;
        self.material.validate()?;
        self.damping.validate()?;
        self.contact.validate()?;
        let p = &self.protocol;
        let positive = |name: &str, v: f64, what: &str| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(Error::invalid(name, v, what))
            }
        };
        if let Some(t) = self.corotation_threshold_rad {
            if !(t.is_finite() && t > 0.0 && t <= MAX_COROTATION_THRESHOLD_RAD) {
                return Err(Error::invalid(
                    "corotation_threshold_rad",
                    t,
                    format!("an angle > 0 and at most {MAX_COROTATION_THRESHOLD_RAD} rad"),
                ));
            }
        }
        positive(
            "protocol.pressure_pa (pressure P)",
            p.pressure_pa,
            "a finite pressure > 0 in Pa",
        )?;
        positive("protocol.ramp_s (ramp time)", p.ramp_s, "a finite time > 0 in s")?;
        positive(
            "protocol.hold_max_s (hold time, --hold)",
            p.hold_max_s,
            "a finite time > 0 in s",
        )?;
        positive(
            "protocol.equilibrium_speed_m_s (equilibrium speed)",
            p.equilibrium_speed_m_s,
            "a finite speed > 0 in m/s",
        )?;
        positive(
            "protocol.equilibrium_kinetic_rel (equilibrium kinetic fraction)",
            p.equilibrium_kinetic_rel,
            "a finite fraction > 0",
        )?;
        positive(
            "protocol.equilibrium_force_rel (equilibrium force fraction)",
            p.equilibrium_force_rel,
            "a finite fraction > 0 of P Lx",
        )?;
        positive(
            "protocol.shear_speed_m_s (shear speed Vx, --shear-speed)",
            p.shear_speed_m_s,
            "a finite speed > 0 in m/s",
        )?;
        positive(
            "protocol.shear_ramp_s (shear ramp time)",
            p.shear_ramp_s,
            "a finite time > 0 in s",
        )?;
        if !(p.gamma_max.is_finite() && p.gamma_max > 0.0 && p.gamma_max <= 0.5) {
            return Err(Error::invalid("gamma_max", p.gamma_max, "a shear strain in (0, 0.5]"));
        }
        if !(p.fit_gamma_min.is_finite() && p.fit_gamma_min >= 0.0 && p.fit_gamma_min < p.gamma_max) {
            return Err(Error::invalid(
                "fit gamma_min",
                p.fit_gamma_min,
                "a strain >= 0 and below gamma_max",
            ));
        }
        if !(p.platen_damping_ratio.is_finite() && (0.0..=100.0).contains(&p.platen_damping_ratio)) {
            return Err(Error::invalid(
                "platen damping ratio",
                p.platen_damping_ratio,
                "a fraction of critical damping in [0, 100]",
            ));
        }
        if let Some(f) = p.compression_dt_factor {
            if !(f.is_finite() && (0.1..=10.0).contains(&f)) {
                return Err(Error::invalid(
                    "compression_dt_factor",
                    f,
                    "a multiple of dt in [0.1, 10], or null for the default (4 dt, at most 1.6e-4 s unless dt is longer, less above 10 kPa)",
                ));
            }
        }
        if let Some(g) = p.compression_gamma_n {
            if !crate::fem::NewmarkRule::GAMMA_N.contains(&g) {
                return Err(Error::invalid(
                    "compression_gamma_n",
                    g,
                    "Newmark's gamma_N in [0.5, 1] (0.5: average acceleration), or null for the default",
                ));
            }
        }
        if let Some(m) = p.platen_mass_kg_m {
            positive("platen mass", m, "a finite mass > 0 in kg/m")?;
        }
        if let OrientationProtocol::Uniform { theta_deg } = self.orientation {
            if !theta_deg.is_finite() {
                return Err(Error::invalid("theta", theta_deg, "a finite angle in degrees"));
            }
        }
        match self.mode {
            Mode::Dynamic { dt_s } => positive("time step dt", dt_s, "a finite time > 0 in s")?,
            Mode::QuasiStatic {
                compression_increments,
                shear_increments,
                regularisation_per_s2,
                proximal_tolerance_rel,
                max_proximal_iterations,
            } => {
                if compression_increments == 0 || compression_increments > 100_000 {
                    return Err(Error::invalid(
                        "compression increments",
                        compression_increments,
                        "1 to 100000",
                    ));
                }
                if !(2..=100_000).contains(&shear_increments) {
                    return Err(Error::invalid("shear increments", shear_increments, "2 to 100000"));
                }
                positive(
                    "quasi-static regularisation",
                    regularisation_per_s2,
                    "a finite value > 0 in 1/s^2",
                )?;
                if !(proximal_tolerance_rel.is_finite()
                    && proximal_tolerance_rel > 0.0
                    && proximal_tolerance_rel < 1e-2)
                {
                    return Err(Error::invalid(
                        "proximal tolerance",
                        proximal_tolerance_rel,
                        "a fraction of P h in (0, 0.01)",
                    ));
                }
                if max_proximal_iterations == 0 {
                    return Err(Error::invalid("proximal iterations", 0, "at least 1"));
                }
            }
        }
        if !(self.newton.tolerance_rel.is_finite()
            && self.newton.tolerance_rel > 0.0
            && self.newton.tolerance_rel < 1e-2)
        {
            return Err(Error::invalid(
                "Newton tolerance",
                self.newton.tolerance_rel,
                "a fraction of h in (0, 0.01)",
            ));
        }
        if self.newton.max_iterations == 0 {
            return Err(Error::invalid("Newton iterations", 0, "at least 1"));
        }
        if let Some(k) = self.newton.compression_factor {
            let loosest = k * self.newton.tolerance_rel;
            if !(k.is_finite() && k >= 1.0 && loosest < 1e-2) {
                return Err(Error::invalid(
                    "newton.compression_factor",
                    k,
                    "a factor >= 1 of the Newton tolerance, the product a fraction of h below 0.01",
                ));
            }
        }
        Ok(())
    }
}

/// The numerical settings that trade speed for accuracy, as a preset
/// sets them: bulk mesh size, element order, time step (dynamic mode) and
/// Newton tolerance. Everything else keeps its value.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct NumericalSettings {
    /// Target element size in the bulk (m).
    pub mesh_size_m: f64,
    /// Element order.
    pub order: ElementOrder,
    /// Time step (s), applied in dynamic mode only.
    pub dt_s: f64,
    /// Newton tolerance, as a fraction of the element size.
    pub newton_tolerance_rel: f64,
}

impl NumericalSettings {
    /// Sets these settings in `p` (the time step only in dynamic mode).
    pub fn apply(&self, p: &mut SimulationParams) {
        p.mesh.size_m = self.mesh_size_m;
        p.order = self.order;
        if let Mode::Dynamic { dt_s } = &mut p.mode {
            *dt_s = self.dt_s;
        }
        p.newton.tolerance_rel = self.newton_tolerance_rel;
    }

    /// A short label: `P1, 0.5 mm, dt 4e-5 s, Newton 1e-7 h`.
    pub fn label(&self) -> String {
        format!(
            "P{}, {} mm, dt {:e} s, Newton {:e} h",
            if self.order == ElementOrder::Linear { 1 } else { 2 },
            self.mesh_size_m * 1e3,
            self.dt_s,
            self.newton_tolerance_rel
        )
    }
}

/// Named numerical presets (`--preset`, a spec's `"preset"`), each defined
/// by the `metagrain study presets` table (README, "Presets"):
/// `accurate` is the finest setting studied, `paper` the protocol's
/// defaults, `fast` the cheapest studied setting whose `G~` is within 2 %
/// of `accurate`'s for the peanut and the extreme design on 1 and 5 grains
/// (P2 on a 1 mm mesh: 0.9 % at most; `paper` is 9.9 % off on the extreme
/// design, whose thin ligaments P1 resolves poorly, and no P1 mesh down to
/// 0.25 mm comes within 5 %).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Preset {
    /// The cheapest setting studied within 2 % of `accurate` in `G~`.
    Fast,
    /// The protocol's defaults.
    Paper,
    /// The finest setting studied.
    Accurate,
}

impl Preset {
    /// Every preset, cheapest first.
    pub const ALL: [Preset; 3] = [Preset::Fast, Preset::Paper, Preset::Accurate];

    /// Its name.
    pub fn name(&self) -> &'static str {
        match self {
            Preset::Fast => "fast",
            Preset::Paper => "paper",
            Preset::Accurate => "accurate",
        }
    }

    /// The preset called `name`, or an error that lists the names.
    pub fn parse(name: &str) -> Result<Preset> {
        Preset::ALL
            .into_iter()
            .find(|p| p.name() == name)
            .ok_or_else(|| Error::invalid("preset", name, "fast, paper or accurate"))
    }

    /// What it sets.
    pub fn settings(&self) -> NumericalSettings {
        match self {
            Preset::Fast => NumericalSettings {
                mesh_size_m: 1.0e-3,
                order: ElementOrder::Quadratic,
                dt_s: 8e-5,
                newton_tolerance_rel: 1e-6,
            },
            Preset::Paper => NumericalSettings {
                mesh_size_m: 0.5e-3,
                order: ElementOrder::Linear,
                dt_s: 4e-5,
                newton_tolerance_rel: 1e-7,
            },
            Preset::Accurate => NumericalSettings {
                mesh_size_m: 0.35e-3,
                order: ElementOrder::Quadratic,
                dt_s: 2e-5,
                newton_tolerance_rel: 1e-8,
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_paper_preset_is_the_protocols_defaults_and_names_round_trip() {
        let defaults = SimulationParams::new(Design::new(2, 0.16).unwrap(), 6, 7);
        let mut p = defaults.clone();
        Preset::Paper.settings().apply(&mut p);
        assert_eq!(p, defaults);
        for preset in Preset::ALL {
            assert_eq!(Preset::parse(preset.name()).unwrap(), preset);
            let mut p = defaults.clone();
            preset.settings().apply(&mut p);
            p.validate().unwrap();
        }
        let e = Preset::parse("quick").unwrap_err().to_string();
        assert!(e.contains("quick") && e.contains("fast, paper or accurate"), "{e}");
        // The time step is left alone in quasi-static mode.
        let mut q = defaults.clone();
        q.mode = Mode::QUASI_STATIC;
        Preset::Accurate.settings().apply(&mut q);
        assert_eq!(q.mode, Mode::QUASI_STATIC);
        assert_eq!(q.order, ElementOrder::Quadratic);
    }

    #[test]
    fn the_compression_is_solved_to_ten_tolerances_at_low_friction_only() {
        let p = SimulationParams::new(Design::new(2, 0.16).unwrap(), 6, 7);
        let tol = p.newton.tolerance_rel;
        let at = |mu: f64, factor: Option<f64>, mode: Mode| {
            let mut q = p.clone();
            q.contact.friction = mu;
            q.newton.compression_factor = factor;
            q.mode = mode;
            q.validate().map(|()| q.for_compression().newton.tolerance_rel / tol)
        };
        let d = Mode::DYNAMIC;
        assert_eq!(at(0.001, None, d).unwrap(), COMPRESSION_NEWTON_FACTOR);
        assert_eq!(at(0.0, None, d).unwrap(), 10.0);
        assert_eq!(at(0.049, None, d).unwrap(), 10.0);
        assert_eq!(at(0.05, None, d).unwrap(), 1.0);
        assert_eq!(at(0.9, None, d).unwrap(), 1.0);
        assert_eq!(at(0.001, Some(1.0), d).unwrap(), 1.0);
        assert_eq!(at(0.5, Some(3.0), d).unwrap(), 3.0);
        // Quasi-static increments keep their tolerances.
        assert_eq!(at(0.001, None, Mode::QUASI_STATIC).unwrap(), 1.0);
        assert_eq!(at(0.001, Some(4.0), Mode::QUASI_STATIC).unwrap(), 1.0);
        // The shear's tolerance is left alone.
        assert_eq!(p.newton.tolerance_rel, tol);
        for bad in [0.5, 0.0, -2.0, f64::NAN, f64::INFINITY, 1e6] {
            let e = at(0.001, Some(bad), d).unwrap_err().to_string();
            assert!(
                e.contains("newton.compression_factor") && e.contains(">= 1"),
                "{bad}: {e}"
            );
        }
    }
}
