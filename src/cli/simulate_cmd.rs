//! `metagrain simulate`.

use std::io::IsTerminal;
use std::path::PathBuf;

use clap::Args;

use crate::contact::{ContactParams, Enforcement};
use crate::error::{Error, Result};
use crate::experiment::{simulate, Mode, Outcome, SimulationParams};
use crate::fem::{ElementOrder, Material, Plane};
use crate::geometry::OrientationProtocol;
use crate::io::write_atomic;
use crate::mesh::MeshParams;

use super::geometry_cmds::{DesignArgs, SizeArgs};

/// Arguments of `metagrain simulate`.
/// `--solver`.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum SolverArg {
    /// Outer-boundary condensation and the Woodbury identity (default).
    Condensed,
    /// The global sparse system, factored every Newton iteration (reference).
    Direct,
}

impl SolverArg {
    /// The library's value.
    pub fn solver(self) -> crate::experiment::LinearSolver {
        match self {
            SolverArg::Condensed => crate::experiment::LinearSolver::Condensed,
            SolverArg::Direct => crate::experiment::LinearSolver::Direct,
        }
    }
}

#[derive(Debug, Args)]
#[command(allow_negative_numbers = true)]
pub struct SimulateArgs {
    #[command(flatten)]
    size: SizeArgs,
    #[command(flatten)]
    design: DesignArgs,
    /// Uniform orientation of every grain (degrees). Default 0 unless --seed.
    #[arg(long, value_name = "DEG", conflicts_with = "seed")]
    theta: Option<f64>,
    /// Random orientations from this seed (PROTOCOL.md section 6).
    #[arg(long)]
    seed: Option<u64>,
    /// Coulomb friction coefficient mu_p of every pair.
    #[arg(long, default_value_t = 0.001)]
    friction: f64,
    /// Confining pressure P in Pa.
    #[arg(long, default_value_t = 10e3, value_name = "PA")]
    pressure: f64,
    /// dynamic (Newmark, the protocol) or quasi-static (load and strain increments).
    #[arg(long, default_value = "dynamic", value_parser = ["dynamic", "quasi-static"])]
    mode: String,
    /// Numerical preset: fast, paper (the protocol's defaults) or accurate;
    /// sets the mesh size, element order, time step and Newton tolerance
    /// (README, "Presets"), so it excludes --size, --order, --dt and
    /// --newton-tolerance.
    #[arg(long, value_parser = ["fast", "paper", "accurate"], conflicts_with_all = ["size", "order", "dt", "newton_tolerance"])]
    preset: Option<String>,
    /// Time step in s (dynamic mode).
    #[arg(long, default_value_t = 4e-5, value_name = "S")]
    dt: f64,
    /// Shear increments (quasi-static mode).
    #[arg(long, default_value_t = 60)]
    increments: usize,
    /// Element order: 1 (linear triangles) or 2 (quadratic).
    #[arg(long, default_value_t = 1)]
    order: u32,
    /// Plane stress instead of plane strain.
    #[arg(long)]
    plane_stress: bool,
    /// Horizontal speed Vx of the top platen during shear, in m/s (dynamic mode).
    #[arg(long, value_name = "M_PER_S", default_value_t = 0.1)]
    shear_speed: f64,
    /// Longest hold of the dynamic compression after its ramp, waiting for equilibrium, in s (the protocol's 0.05 s; co-rotational frames at low friction need more: README, "Rotations").
    #[arg(long, value_name = "S", default_value_t = 0.05)]
    hold: f64,
    /// Dashpot on the force-driven top platen during a dynamic compression, as a fraction of critical damping of the packing's vertical mode (the platen's mass and half the grains'; 0: none).
    #[arg(long, value_name = "RATIO", default_value_t = 0.5)]
    platen_damping: f64,
    /// The dynamic compression's time step as a multiple of --dt (default: 4, at most 1.6e-4 s unless --dt is longer, and above 10 kPa a factor smaller in proportion to the pressure, at least 1; README, "Compression time step and rule").
    #[arg(long, value_name = "FACTOR")]
    compression_dt: Option<f64>,
    /// Newmark's gamma_N of the dynamic compression's steps, in [0.5, 1] (beta_N = (gamma_N + 1/2)^2 / 4; default 0.6; 0.5 is average acceleration, the shear's rule).
    #[arg(long, value_name = "GAMMA")]
    compression_gamma: Option<f64>,
    /// Newton tolerance on the boundary residual, as a fraction of the element size.
    #[arg(long, value_name = "REL", default_value_t = 1e-7)]
    newton_tolerance: f64,
    /// The dynamic compression's steps solved to this many times the Newton tolerance, at least 1 (default 10 below mu_p = 0.05, 1 at and above).
    #[arg(long, value_name = "FACTOR")]
    compression_tolerance: Option<f64>,
    /// Co-rotational grain frames (opt-in; beyond the protocol's linear model): a grain's frame turns with it whenever its boundary has turned by more than this angle in rad, after every step (dynamic) or increment (quasi-static). 1e-4 has converged G to 1e-4 on 39 peanuts; README, "Rotations". Default: each grain's frame stays at its placed orientation.
    #[arg(long, value_name = "RAD")]
    corotational: Option<f64>,
    /// How Newton's linear systems are solved: condensed (the fast path) or
    /// direct (the global sparse system factored every iteration: the reference).
    #[arg(long, value_enum, default_value = "condensed")]
    solver: SolverArg,
    /// Rayleigh damping: stiffness-proportional coefficient beta in s (dynamic mode).
    #[arg(long, value_name = "S", default_value_t = 1e-3)]
    beta: f64,
    /// Rayleigh damping: mass-proportional coefficient alpha in 1/s (dynamic mode).
    #[arg(long, value_name = "PER_S", default_value_t = 0.0)]
    alpha: f64,
    /// Final shear strain gamma_max.
    #[arg(long, default_value_t = 0.03)]
    gamma_max: f64,
    /// Normal penalty as a multiple of E/h.
    #[arg(long, default_value_t = 1000.0)]
    penalty: f64,
    /// Augmented Lagrangian with this penetration tolerance (fraction of the element size) instead of pure penalty.
    #[arg(long, value_name = "TOL")]
    augmented: Option<f64>,
    /// Include platen and wall contacts in the anisotropy.
    #[arg(long)]
    anisotropy_boundaries: bool,
    /// Write the result and every parameter as one JSON object to FILE.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
    /// Write the per-step record as CSV to FILE.
    #[arg(long, value_name = "FILE")]
    csv: Option<PathBuf>,
    /// Write the deformed cell (displacements, stresses) and the contact
    /// forces as VTU files for ParaView into DIR, with .pvd collections.
    #[arg(long, value_name = "DIR")]
    vtu_dir: Option<PathBuf>,
    /// Draw the deformed cell at the end of shear with its contact-force
    /// network (line width in proportion to force) as SVG to FILE.
    #[arg(long, value_name = "FILE")]
    svg: Option<PathBuf>,
    /// With --vtu-dir: a snapshot every K steps (and at the last step).
    #[arg(long, default_value_t = 20, value_name = "K", requires = "vtu_dir")]
    every: usize,
}

impl SimulateArgs {
    /// The simulation's parameters, validated.
    pub fn params(&self) -> Result<SimulationParams> {
        let (shape, mesh) = self.design.shape_and_mesh()?;
        let layout = self.size.layout(shape.radius_m)?;
        let mut p = SimulationParams::new(shape.design, layout.columns, layout.rows);
        p.radius_m = shape.radius_m;
        p.mesh = MeshParams { ..mesh };
        p.orientation = match (self.theta, self.seed) {
            (_, Some(seed)) => OrientationProtocol::Random { seed },
            (t, None) => OrientationProtocol::Uniform {
                theta_deg: t.unwrap_or(0.0),
            },
        };
        p.order = ElementOrder::from_int(self.order)?;
        p.material = Material {
            plane: if self.plane_stress {
                Plane::Stress
            } else {
                Plane::Strain
            },
            ..Material::default()
        };
        p.mode = match self.mode.as_str() {
            "dynamic" => Mode::Dynamic { dt_s: self.dt },
            _ => Mode::quasi_static(self.increments),
        };
        p.protocol.pressure_pa = self.pressure;
        p.protocol.gamma_max = self.gamma_max;
        p.protocol.shear_speed_m_s = self.shear_speed;
        p.protocol.platen_damping_ratio = self.platen_damping;
        p.protocol.hold_max_s = self.hold;
        p.protocol.compression_dt_factor = self.compression_dt;
        p.protocol.compression_gamma_n = self.compression_gamma;
        p.newton.tolerance_rel = self.newton_tolerance;
        p.newton.compression_factor = self.compression_tolerance;
        p.corotation_threshold_rad = self.corotational;
        p.newton.linear_solver = self.solver.solver();
        p.damping = crate::fem::Damping {
            alpha_per_s: self.alpha,
            beta_s: self.beta,
        };
        p.contact = ContactParams {
            penalty_factor: self.penalty,
            friction: self.friction,
            enforcement: match self.augmented {
                Some(tolerance) => Enforcement::AugmentedLagrangian { tolerance },
                None => Enforcement::Penalty,
            },
            ..ContactParams::default()
        };
        p.anisotropy_with_boundaries = self.anisotropy_boundaries;
        if let Some(name) = &self.preset {
            crate::experiment::Preset::parse(name)?.settings().apply(&mut p);
        }
        p.validate()?;
        Ok(p)
    }
}

/// `metagrain simulate`.
pub fn simulate_cmd(a: SimulateArgs) -> Result<()> {
    let params = a.params()?;
    let bar = if std::io::stderr().is_terminal() {
        let b = indicatif::ProgressBar::new(1000);
        b.set_style(
            indicatif::ProgressStyle::with_template("{spinner} {msg:<12} [{bar:40}] {percent:>3}% {elapsed_precise}")
                .expect("template"),
        );
        Some(b)
    } else {
        None
    };
    let mut log = bar.is_none().then(ProgressLog::new);
    let mut snapshots = match &a.vtu_dir {
        Some(dir) => Some(crate::report::snapshot::SnapshotWriter::new(dir)?),
        None => None,
    };
    if a.every == 0 {
        return Err(Error::invalid("--every", 0, "a number of steps >= 1"));
    }
    let mut snapshot_error = None;
    let mut picture: Option<String> = None;
    let caption = crate::report::caption("", &params);
    let outcome = simulate(&params, &mut |pr| {
        if a.svg.is_some() && pr.is_last() {
            picture = Some(crate::report::network_svg(pr.scene, pr.contacts, &caption));
        }
        if let Some(b) = &bar {
            b.set_message(pr.stage);
            b.set_position((pr.fraction * 1000.0) as u64);
        }
        if let Some(l) = log.as_mut() {
            l.report(&pr);
        }
        if let Some(w) = snapshots.as_mut() {
            let last = pr.is_last();
            if snapshot_error.is_none() && (pr.steps % a.every == 0 || last) {
                snapshot_error = w.write(pr.scene, pr.contacts, pr.steps, pr.t).err();
            }
        }
    });
    if let Some(e) = snapshot_error {
        return Err(e);
    }
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let outcome = outcome?;
    print_summary(&params, &outcome);
    if let Some(p) = &a.svg {
        match &picture {
            Some(svg) => write_atomic(p, svg.as_bytes())?,
            None => eprintln!(
                "no picture: the run ended before the end of shear ({:?})",
                outcome.flags
            ),
        }
    }
    if let Some(p) = &a.json {
        let mut v = serde_json::to_value(&outcome).map_err(|e| Error::Numerical(e.to_string()))?;
        // The parameters of the simulation that ran: a uniform angle reduced
        // modulo the design's symmetry period, as a job stores it, and the
        // angle as given beside it where the two differ.
        let ran = SimulationParams {
            orientation: params.orientation.reduced(&params.design),
            ..params.clone()
        };
        v["params"] = serde_json::to_value(&ran).map_err(|e| Error::Numerical(e.to_string()))?;
        if let OrientationProtocol::Uniform { theta_deg } = params.orientation {
            if ran.orientation != params.orientation {
                v["theta_as_given_deg"] = theta_deg.into();
            }
        }
        v["flag_reasons"] = outcome.flags.iter().map(|f| f.reason()).collect::<Vec<_>>().into();
        write_atomic(p, serde_json::to_string_pretty(&v).expect("serialises").as_bytes())?;
    }
    if let Some(p) = &a.csv {
        let mut s = String::from("stage,t,gamma,fx_n_per_m,fy_n_per_m,active_contacts,newton_iterations,max_penetration_rel,kinetic_energy_j_per_m,proximal_iterations,regularisation_moment_n,cuts,rounds\n");
        for r in &outcome.curve {
            s.push_str(&format!(
                "{},{:e},{:e},{:e},{:e},{},{},{:e},{:e},{},{:e},{},{}\n",
                r.stage,
                r.t,
                r.gamma,
                r.fx,
                r.fy,
                r.active_contacts,
                r.newton_iterations,
                r.max_penetration_rel,
                r.kinetic_energy,
                r.proximal_iterations,
                r.regularisation_moment,
                r.cuts,
                r.rounds
            ));
        }
        write_atomic(p, s.as_bytes())?;
    }
    Ok(())
}

/// The longest a run whose stderr is no terminal goes without a progress line.
const LOG_EVERY: std::time::Duration = std::time::Duration::from_secs(30);

/// Progress where stderr is no terminal (a log file, a pipe, a batch
/// job's output) and a bar would not show: a line when a stage starts, at
/// most [`LOG_EVERY`] apart within it, and when the shear ends.
struct ProgressLog {
    start: std::time::Instant,
    /// The stage of the last line and when it was written.
    last: Option<(&'static str, std::time::Instant)>,
}

impl ProgressLog {
    fn new() -> Self {
        ProgressLog {
            start: std::time::Instant::now(),
            last: None,
        }
    }

    fn report(&mut self, pr: &crate::experiment::Progress) {
        let now = std::time::Instant::now();
        let due = self
            .last
            .is_none_or(|(stage, at)| stage != pr.stage || now - at >= LOG_EVERY || pr.is_last());
        if !due {
            return;
        }
        let strain = if pr.stage == "shear" {
            format!(" (gamma {:.3} %)", 100.0 * pr.gamma)
        } else {
            String::new()
        };
        eprintln!(
            "{:<11} {:5.1} %{strain}, step {}, {} Newton iterations, {:.1} s",
            pr.stage,
            100.0 * pr.fraction,
            pr.steps,
            pr.newton_iterations,
            (now - self.start).as_secs_f64()
        );
        self.last = Some((pr.stage, now));
    }
}

fn print_summary(p: &SimulationParams, o: &Outcome) {
    let orientation = match p.orientation {
        OrientationProtocol::Uniform { theta_deg } => {
            let r = p.design.reduced_angle_deg(theta_deg);
            if r == theta_deg {
                format!("theta = {theta_deg} deg")
            } else {
                // The same grain: the angle a whole number of symmetry periods on.
                format!(
                    "theta = {r} deg ({theta_deg} reduced modulo 360/{} deg)",
                    p.design.symmetry_order()
                )
            }
        }
        OrientationProtocol::Random { seed } => format!("random orientations, seed {seed}"),
    };
    println!(
        "{} grains of {}, {orientation}, {:?}, P = {} Pa, mu = {}",
        o.n_grains,
        p.design.label(),
        p.mode,
        p.protocol.pressure_pa,
        p.contact.friction
    );
    if o.g_pa.is_finite() {
        println!(
            "G              {:.6} MPa (fit R^2 = {:.5}, {} points over gamma >= {})",
            o.g_pa * 1e-6,
            o.fit_r2,
            o.fit_points,
            p.protocol.fit_gamma_min
        );
    } else {
        println!(
            "G              none: no fit ({} points over gamma >= {}; see valid)",
            o.fit_points, p.protocol.fit_gamma_min
        );
    }
    println!(
        "anisotropy     {:.4} ({} contacts)",
        o.anisotropy, o.anisotropy_contacts
    );
    println!(
        "compression    {:.4e} (strain of the cell), F_x before shear {:.3e} N/m",
        o.compression_strain, o.fx_before_shear
    );
    println!(
        "max strain     {:.4e}, max penetration {:.3e} h",
        o.max_strain, o.max_penetration_rel
    );
    let discarded = match o.discarded_newton_iterations {
        0 => String::new(),
        n => format!("; {n} more in attempts that failed and were made again"),
    };
    println!(
        "steps          {} ({} Newton iterations, {:.2} per step{discarded})",
        o.steps,
        o.newton_iterations,
        o.newton_iterations as f64 / o.steps.max(1) as f64
    );
    println!(
        "wall           {:.2} s ({:.2} s setup, {:.2} s steps, {:.2} ms per step)",
        o.wall_s,
        o.setup_s,
        o.steps_s,
        1e3 * o.steps_s / o.steps.max(1) as f64
    );
    if o.valid {
        println!("valid          yes");
    } else {
        println!(
            "valid          NO: {}",
            o.flags.iter().map(|f| f.reason()).collect::<Vec<_>>().join("; ")
        );
    }
}
