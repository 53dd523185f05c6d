//! The planner: a spec expanded into jobs, each with complete parameters and
//! an id that hashes them, so planning twice adds nothing and extending a
//! spec adds only what is new.

use sha2::{Digest, Sha256};

use super::spec::{prefix, CampaignSpec, OrientationSweep};
use crate::error::Result;
use crate::experiment::{Mode, SimulationParams, MODEL_VERSION};
use crate::fem::ElementOrder;
use crate::geometry::{Design, OrientationProtocol};

/// One planned simulation.
#[derive(Debug, Clone)]
pub struct Job {
    /// 16 hex digits of the SHA-256 of `canonical`.
    pub id: String,
    /// Every parameter.
    pub params: SimulationParams,
    /// `{"model_version": V, "params": {...}}` with sorted keys: what the id hashes.
    pub canonical: String,
    /// The id of the job's reference group: the hash of its parameters
    /// without the design and the orientation's angle or seed. A job's
    /// `G~` divides by the mean `G` of the reference design in its group.
    pub group_key: String,
    /// How many of its campaign's sweep points this simulation stands for:
    /// the distinct uniform angles that reduce to its angle modulo the
    /// design's symmetry period (a campaign's ensembles weight it so,
    /// `campaign_jobs.weight`); 1 for every other job.
    pub weight: u32,
}

fn hex16(bytes: &[u8]) -> String {
    let d = Sha256::digest(bytes);
    d.iter().take(8).map(|b| format!("{b:02x}")).collect()
}

impl Job {
    /// A job for `params` (checked), a uniform angle reduced modulo the
    /// design's symmetry period ([`OrientationProtocol::reduced`]): angles a
    /// period apart are the same simulation, with the same id.
    pub fn new(mut params: SimulationParams) -> Result<Self> {
        params.validate()?;
        params.orientation = params.orientation.reduced(&params.design);
        let value = serde_json::to_value(&params).expect("parameters serialise");
        let doc = serde_json::json!({ "model_version": MODEL_VERSION, "params": value });
        // serde_json's maps are sorted, floats printed shortest round-trip: canonical.
        let canonical = serde_json::to_string(&doc).expect("serialises");
        let mut group = value;
        group["design"] = serde_json::Value::Null;
        group["orientation"] = serde_json::Value::String(protocol_name(&params.orientation).into());
        let group_doc = serde_json::json!({ "model_version": MODEL_VERSION, "params": group });
        Ok(Job {
            id: hex16(canonical.as_bytes()),
            group_key: hex16(serde_json::to_string(&group_doc).expect("serialises").as_bytes()),
            params,
            canonical,
            weight: 1,
        })
    }

    /// The parameters of a canonical document `canonical` (as stored in
    /// `jobs.params_json`) of job `id`: the inverse of [`Job::new`].
    pub fn params_of(id: &str, canonical: &str) -> Result<SimulationParams> {
        let doc: serde_json::Value =
            serde_json::from_str(canonical).map_err(|e| crate::error::Error::Store(format!("job {id}: {e}")))?;
        serde_json::from_value(doc["params"].clone())
            .map_err(|e| crate::error::Error::Store(format!("job {id} parameters: {e}")))
    }

    /// The job's shard bucket: its id's first 8 hex digits as a number.
    pub fn shard_key(&self) -> u32 {
        u32::from_str_radix(&self.id[..8], 16).expect("hex id")
    }
}

/// `"uniform"` or `"random"`.
pub fn protocol_name(o: &OrientationProtocol) -> &'static str {
    match o {
        OrientationProtocol::Uniform { .. } => "uniform",
        OrientationProtocol::Random { .. } => "random",
    }
}

/// Every job of a spec, in a deterministic order (axes outer to inner:
/// solver, size, friction, pressure, orientation protocol, design, angle or
/// seed). Sweep points that are the same simulation are one job; a uniform
/// angle that reduces to the angle of a job already expanded (a symmetry
/// period apart) joins it: [`Job::weight`] counts the distinct listed
/// orientations each job stands for.
pub fn expand(spec: &CampaignSpec) -> Result<Vec<Job>> {
    let mut jobs: Vec<Job> = Vec::new();
    // Each job's index and the distinct orientations as listed (angle bits
    // or seed) that it stands for.
    let mut seen: std::collections::HashMap<String, (usize, std::collections::BTreeSet<(bool, u64)>)> =
        std::collections::HashMap::new();
    for (is, s) in spec.solvers.iter().enumerate() {
        for &(columns, rows) in &spec.sizes {
            for &mu in &spec.friction {
                for &p in &spec.pressure_pa {
                    for o in &spec.orientations {
                        for &design in &spec.designs {
                            let protocols: Vec<OrientationProtocol> = match o {
                                OrientationSweep::Uniform(t) => t
                                    .iter()
                                    .map(|&theta_deg| OrientationProtocol::Uniform { theta_deg })
                                    .collect(),
                                OrientationSweep::Random(seeds) => {
                                    seeds.iter().map(|&seed| OrientationProtocol::Random { seed }).collect()
                                }
                            };
                            for orientation in protocols {
                                let mut params = spec.base.clone();
                                params.design = design;
                                params.columns = columns;
                                params.rows = rows;
                                params.orientation = orientation;
                                params.contact.friction = mu;
                                params.protocol.pressure_pa = p;
                                apply_solver(&mut params, s);
                                let listed = match orientation {
                                    OrientationProtocol::Uniform { theta_deg } => (true, theta_deg.to_bits()),
                                    OrientationProtocol::Random { seed } => (false, seed),
                                };
                                let job = Job::new(params).map_err(|e| prefix(&format!("$.sweep.solver[{is}]"), e))?;
                                let (_, listings) = seen.entry(job.id.clone()).or_insert_with(|| {
                                    jobs.push(job);
                                    (jobs.len() - 1, Default::default())
                                });
                                listings.insert(listed);
                            }
                        }
                    }
                }
            }
        }
    }
    for (k, listings) in seen.into_values() {
        jobs[k].weight = listings.len() as u32;
    }
    Ok(jobs)
}

fn apply_solver(p: &mut SimulationParams, s: &super::spec::SolverSetting) {
    match s.quasi_static {
        Some(true) if !matches!(p.mode, Mode::QuasiStatic { .. }) => p.mode = Mode::QUASI_STATIC,
        Some(false) if !matches!(p.mode, Mode::Dynamic { .. }) => p.mode = Mode::DYNAMIC,
        _ => {}
    }
    match &mut p.mode {
        Mode::Dynamic { dt_s } => {
            if let Some(dt) = s.dt_s {
                *dt_s = dt;
            }
        }
        Mode::QuasiStatic { shear_increments, .. } => {
            if let Some(n) = s.shear_increments {
                *shear_increments = n;
            }
        }
    }
    if let Some(h) = s.mesh_size_m {
        p.mesh.size_m = h;
    }
    if let Some(o) = s.order {
        p.order = o;
    }
}

/// Typed columns of a job for the store.
pub struct JobColumns {
    /// `N_lobe`.
    pub lobes: u32,
    /// `A / R`.
    pub amplitude_r: f64,
    /// Grains in the cell.
    pub n_grains: usize,
    /// `"uniform"` or `"random"`.
    pub orientation: &'static str,
    /// Uniform angle (degrees).
    pub theta_deg: Option<f64>,
    /// Random seed.
    pub seed: Option<u64>,
    /// `"dynamic"` or `"quasi_static"`.
    pub mode: &'static str,
    /// Time step (s), dynamic mode.
    pub dt_s: Option<f64>,
    /// Element order, 1 or 2.
    pub element_order: u8,
}

impl Job {
    /// The typed columns.
    pub fn columns(&self) -> Result<JobColumns> {
        let p = &self.params;
        let d: Design = p.design;
        let (theta_deg, seed) = match p.orientation {
            OrientationProtocol::Uniform { theta_deg } => (Some(theta_deg), None),
            OrientationProtocol::Random { seed } => (None, Some(seed)),
        };
        let (mode, dt_s) = match p.mode {
            Mode::Dynamic { dt_s } => ("dynamic", Some(dt_s)),
            Mode::QuasiStatic { .. } => ("quasi_static", None),
        };
        Ok(JobColumns {
            lobes: d.lobes(),
            amplitude_r: d.amplitude_r(),
            n_grains: p.layout()?.n_grains(),
            orientation: protocol_name(&p.orientation),
            theta_deg,
            seed,
            mode,
            dt_s,
            element_order: match p.order {
                ElementOrder::Linear => 1,
                ElementOrder::Quadratic => 2,
            },
        })
    }
}

/// Rough single-core cost of one job (s), from the benchmark (`metagrain
/// bench --simulate`, model version 9, peanuts at the default mesh: 0.17 s
/// for 1 grain, 0.65 s for 5, 12.2 s for 39, 115 s for 137; version 10
/// 1.12 and 1.11 times faster on 39 and 137 side by side; version 12's
/// compression 1.2 times fewer Newton iterations on 137, 1.07 on 39, 1.07
/// times more on 5; version 13's narrower penalty band and force-balanced
/// compression 0.95 times the wall time on 39 side by side, on 137 and 5
/// the same, on one grain 1.05 times the Newton iterations), interpolated
/// as a power law between those sizes (and extended from the nearest
/// pair), scaled by the steps (time step, or increments), the friction,
/// and the grain's size: a 39-grain step costs about `7.7 b + 0.0014 D` ms (since version 17 `7.0 b`;
/// the proportion kept since version 18, whose 39 grains of `N_lobe = 42` took 0.75 of version 17's time)
/// with `D` the DOFs of one grain (`dofs_per_grain`) and `b` the
/// outer-boundary node count relative to the default (element order over
/// mesh size), fitted to the 31 low-friction 39-grain jobs of a campaign
/// slice at version 9 (2518 to 11942 DOFs, 8.4 to 28 ms a step, within
/// 30 %; the peanut: 2562 DOFs, 11.3 ms).
pub fn estimated_cost_s(p: &SimulationParams, dofs_per_grain: usize) -> f64 {
    let n = p.layout().map(|l| l.n_grains()).unwrap_or(1) as f64;
    // Version 9's bench (peanuts, one core), scaled by version 10's
    // side-by-side speed-ups (1.12 on 39 peanuts, 1.11 on 137) and by
    // version 12's Newton iterations against version 11's (137 peanuts
    // 5930 -> 5007, 39: 2952 -> 2755, 5: 1165 -> 1247; one grain 642 -> 633:
    // its wall time within the machine's noise), and by version 13's
    // against version 12's, side by side (39 peanuts 17.61 -> 17.09 and
    // 21.27 -> 19.73 s with the cores swapped, 0.95; 137 peanuts 132.0 ->
    // 133.9 s, its compression 120 steps longer to come into balance;
    // five 1247 -> 1234 iterations; one grain 633 -> 664), and by version
    // 16's against version 15's, side by side (39 peanuts 0.93, the median
    // of four pairs; 137 peanuts 0.92, two pairs), and by version 17's
    // against version 16's (39 peanuts 0.94, four pairs; 137 peanuts 0.92,
    // two pairs, and 0.98 more from the border's sparse rows; one and five
    // grains within the noise), and by version 18's against version 17's
    // (the compression at twice the time step: 39 peanuts 0.79, the median
    // of four pairs side by side; 137 peanuts 0.85, two pairs; one and
    // five grains 0.86 and 0.81, medians of three), and by version 19's
    // against version 18's (the compression at four times the time step by
    // a dissipative Newmark rule: 39 peanuts 0.91, the median of four
    // pairs side by side; 137 peanuts 0.945, two pairs; one and five
    // grains 0.67 and 0.84, `bench` medians of three), and by version 20's
    // against version 19's (the grains' batched solves by rows: 39 peanuts
    // 0.91, the median of three pairs side by side; 137 peanuts 0.89, two
    // pairs side by side, the cores swapped; one and five grains solved as
    // before, bit for bit), and by version 21's against version 20's (the
    // compression solved to ten times the tolerance at low friction, and
    // Newton's vectors on the near rows alone), the same 103 jobs of a
    // campaign slice run by both, one after the other: 39 grains at low
    // friction 0.958 of the time, 137 grains 0.967, one and five grains
    // 0.99 (left as they were). Session 24 refitted the four sizes on the
    // whole of the paper campaigns run in one store on 2 workers (1217
    // jobs, model version 21): those times had priced them at 3.17
    // core-hours against 4.12 measured (1 grain 0.4 against 0.5
    // core-minutes, 5 grains 2.0 / 2.9, 39 at low friction 69 / 96, at high
    // friction 25 / 37, 137 grains 93 / 111; the slices they came from
    // ran faster hours and, for 137 grains, light designs only). A
    // relative least-squares fit of each class's job times against the
    // grain's DOFs, `a + b D` (39 grains at low friction `4.51 + 0.00121
    // D` s, 137 grains `44.4 + 0.00639 D`, 10 and 11 % median error),
    // gives the peanut's 7.6 s and 60.7 s; the one- and five-grain sizes
    // are scaled by their classes' totals (1.25 and 1.45). With them the
    // model prices that run at 4.2 core-hours, each class within 4 %.
    const BENCH: [(f64, f64); 4] = [(1.0, 0.13), (5.0, 0.70), (39.0, 7.6), (137.0, 60.7)];
    let k = BENCH.windows(2).position(|w| n <= w[1].0).unwrap_or(BENCH.len() - 2);
    let ((n0, t0), (n1, t1)) = (BENCH[k], BENCH[k + 1]);
    let base = t0 * (n / n0).powf((t1 / t0).ln() / (n1 / n0).ln());
    let steps = match p.mode {
        Mode::Dynamic { dt_s } => 4e-5 / dt_s,
        // Quasi-static against a dynamic run of the same cell (version 11,
        // peanuts, 60 increments): 1.32 on one grain (0.33 s), 5.7 on five
        // (3.61 s), 25 on 39 (263 s); version 14's mixed Newton iterations
        // took five 0.74 to 0.81 times and 39 0.61 times version 13's time
        // side by side (one grain the same): about 4.4 and 15; `1.35
        // n^0.65` is within 15 %.
        Mode::QuasiStatic { .. } => 1.35 * n.powf(0.65),
    };
    let order = match p.order {
        ElementOrder::Linear => 1.0,
        ElementOrder::Quadratic => 2.0,
    };
    let boundary = order * crate::mesh::DEFAULT_SIZE_M / p.mesh.size_m;
    // Version 17 made the contact part of a step 0.91 times as dear (the
    // peanut's step 0.94 times): 7.7 -> 7.0, which puts 39 grains of
    // `N_lobe = 42` (16 500 DOFs) at 0.978 of version 16's time, measured
    // 0.976 (two pairs side by side). Version 20 made the grains' share
    // cheaper (39 grains of `N_lobe = 42` 0.745 times version 19's time,
    // two pairs side by side, against 0.91 for peanuts); a relative
    // least-squares fit of the milliseconds a step of version 20's campaign
    // slice (48 low-friction 39-grain jobs, two at a time, 2450 to 16 500
    // DOFs) gives `7.0 b + 0.00143 D`, within 27 %: the proportion stands
    // (at version 19 the slice's fit was `7.0 b + 0.0026 D`, so that the
    // model underpriced the heavy designs then).
    let size = (7.0 * boundary + 0.0014 * dofs_per_grain as f64) / (7.0 + 0.0014 * 2562.0);
    // Friction from 0.05 on (LU of C, more Newton iterations and rounds):
    // version 9's slice's five 39-grain jobs at mu = 0.5 and 0.9 took 1.9
    // to 3.0 times the low-friction fit's time (2.35); version 10 made
    // them 1.30 times faster against 1.12 at low friction; version 12's
    // compression left them as they were (39 grains of N_lobe = 4, seed 1,
    // at mu 0.5: 4159 -> 4174 Newton iterations) against 1.07 times fewer
    // at low friction; version 13 0.92 times the time of version 12 there
    // (42.54 -> 39.12 s side by side) against 0.95 at low friction;
    // version 16 0.60 times version 15's time there (39 grains of `N_lobe =
    // 4`, seed 1, at mu 0.5 and 0.9, two pairs each side by side: 4165 ->
    // 2165 and 4209 -> 2146 Newton iterations) against 0.93; version 17
    // 0.80 times version 16's there (the same runs, 0.80 and 0.79, two
    // pairs each: the LU factorisations it saves are dear) against 0.94;
    // version 18 left them as they were (their compression at the shear's
    // time step: the same records, bit for bit) against 0.79: 1.15 / 0.79;
    // version 19 0.74 and 0.83 times version 18's there (39 grains of
    // `N_lobe = 4`, seed 1, at mu 0.5, two pairs, and at 0.9, one pair:
    // their compression at four times the step too) against 0.91: 1.46 x
    // 0.77 / 0.91; version 20 0.89 times version 19's there (the median
    // of five pairs at mu 0.5: 0.83 to 1.04) against 0.91: 1.24 x 0.89 /
    // 0.91; version 21 left their records as they were, bit for bit, and
    // their time within the noise (the slice's ten: 1.05) against 0.958 at
    // low friction: 1.21 / 0.958.
    // Session 24's whole run: the high-friction fit's peanut 10.1 s
    // against the low-friction fit's 7.6 (1.33).
    let friction = if p.contact.friction >= 0.05 { 1.33 } else { 1.0 };
    base * steps * size * friction
}

/// The DOFs of one grain of `p`'s design, mesh and element order (it is
/// meshed: milliseconds, 26 ms for the extreme design).
pub fn grain_dofs(p: &SimulationParams) -> Result<usize> {
    let shape = crate::geometry::GrainShape::new(p.design, p.radius_m)?;
    let mesh = crate::mesh::GrainMesh::reference(&shape, &p.mesh)?;
    Ok(crate::fem::FeSpace::new(&mesh, p.order).n_dofs())
}
