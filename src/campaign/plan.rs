//! The planner: a spec expanded into jobs, each with complete parameters and
//! an id that hashes them, so planning twice adds nothing and extending a
//! spec adds only what is new.

use sha2::{Digest, Sha256};

use super::spec::{prefix, CampaignSpec, OrientationSweep};
use crate::error::Result;
use crate::experiment::{model_version, Mode, SimulationParams};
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
        let version = model_version(&params.mode);
        let doc = serde_json::json!({ "model_version": version, "params": value });
        // serde_json's maps are sorted, floats printed shortest round-trip: canonical.
        let canonical = serde_json::to_string(&doc).expect("serialises");
        let mut group = value;
        group["design"] = serde_json::Value::Null;
        group["orientation"] = serde_json::Value::String(protocol_name(&params.orientation).into());
        let group_doc = serde_json::json!({ "model_version": version, "params": group });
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
        let dt_s = match p.mode {
            Mode::Dynamic { dt_s } => Some(dt_s),
            Mode::QuasiStatic { .. } => None,
        };
        let mode = p.mode.kind();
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

/// Rough single-core cost of one job (s): a peanut's time at each system
/// size (1, 5, 39, 137 grains), scaled by the steps (time step, or
/// increments), the friction, and the grain's size: a step costs in
/// proportion to `b + w D`, with `D` the DOFs of one grain
/// (`dofs_per_grain`), `b` the outer-boundary node count relative to the
/// default (element order over mesh size) and `w` a weight per DOF that
/// falls with the system size (contacts take over). The peanut's time,
/// `w` and the quasi-static factor are each interpolated as a power law
/// between the sizes (and extended from the nearest pair).
///
/// Calibrated on the paper campaigns run whole in one store on 2 workers
/// (1217 jobs, model version 22, session 26: 2.48 core-hours): `w` fitted
/// by size to that run's milliseconds a step, then each size's peanut
/// time and the friction factor scaled so that the model prices each
/// class of the run at its measured total. Version 21's calibration
/// (session 24's run) priced it at 4.21 core-hours: 1 grain 33 s against
/// 28 s measured, 5 grains 178 / 135 s, 39 grains at low friction 5933 /
/// 3075 s, at high friction 2263 / 1227 s, 137 grains 6794 / 4477 s.
/// Within the 39-grain class the random campaign is priced at 1.08 of its
/// time and the uniform one at 0.87: jobs that end early (collapsed
/// packings, most of the extreme amplitude's) are priced as whole runs.
/// The history of the earlier calibrations (model versions 9 to 21) is
/// in this function's git log.
pub fn estimated_cost_s(p: &SimulationParams, dofs_per_grain: usize) -> f64 {
    let n = p.layout().map(|l| l.n_grains()).unwrap_or(1) as f64;
    // The peanut's time by size: with the DOF weights below, session 26's
    // run priced at its measured total class by class (1 grain 28.2 s, 5
    // grains 134.7, 39 at low friction 3075.2, 137 grains 4476.5).
    const BENCH: [(f64, f64); 4] = [(1.0, 0.0819), (5.0, 0.420), (39.0, 3.817), (137.0, 43.8)];
    const QS_FACTOR: [(f64, f64); 4] = [(1.0, 1.33), (5.0, 2.84), (39.0, 4.78), (137.0, 8.91)];
    let base = power_law(&BENCH, n);
    let steps = match p.mode {
        Mode::Dynamic { dt_s } => 4e-5 / dt_s,
        // Quasi-static (model version 25) against a dynamic run (version
        // 22) of the same cell, peanuts, 60 increments, the two modes on
        // the two cores at once (session 35, 11:52 to 11:58; medians of
        // three but on 137 grains and at seed 1 quasi-statically, one
        // run): 1.33 on one grain (0.16 against 0.12 s), 2.84 on five
        // (1.05 against 0.37 s), 4.78 on 39 at random orientations, seed
        // 1 (31.04 against 6.50 s; 5.49 at `theta = 0`, 24.99 against
        // 4.55 s), 8.91 on 137 at `theta = 0` (366.4 against 41.1 s), as
        // a power law between them. At version 22 (session 28) they were
        // 1.84, 6.4, 24.2 and 113. Scaled by the shear increments (the
        // factors are of 60): see `qs_increments_factor`.
        Mode::QuasiStatic { shear_increments, .. } => power_law(&QS_FACTOR, n) * qs_increments_factor(shear_increments),
    };
    let order = match p.order {
        ElementOrder::Linear => 1.0,
        ElementOrder::Quadratic => 2.0,
    };
    let boundary = order * crate::mesh::DEFAULT_SIZE_M / p.mesh.size_m;
    // A step's cost against the grain's DOFs `D`, by size: `a (b + w D)`,
    // relative least-squares fits of the milliseconds a step of session
    // 26's run (jobs at `A` = 0 and 0.16, low friction, not collapsed: 199,
    // 197, 279 and 79 of them; median errors 3, 7, 19 and 9 %). A grain
    // alone is all DOFs (`w` = 3.5e-3 per DOF), 137 grains mostly contacts
    // (1.2e-4; the sixteen jobs of campaign 4 alone on one core, session
    // 27, give 8.3e-5, their median error 3 %). Up to session 26 one
    // weight, 2e-4 (`7.0 b + 0.0014 D`, a 39-grain fit of version 20),
    // served every size: it priced one grain of `N_lobe = 42` (16 500
    // DOFs) at 2.8 times a peanut where the fits give 5.9, and 137 of
    // them at 2.8 where they give 2.3 (2.0 alone).
    const DOF_WEIGHT: [(f64, f64); 4] = [(1.0, 3.5e-3), (5.0, 1.2e-3), (39.0, 2.4e-4), (137.0, 1.2e-4)];
    let w = power_law(&DOF_WEIGHT, n);
    let size = (boundary + w * dofs_per_grain as f64) / (1.0 + w * 2562.0);
    // Friction from 0.05 on (LU of C, more Newton iterations and rounds):
    // the high-friction class's measured total over the low-friction
    // fit's price for it (session 26's run: 1226.6 s against 885 s, 1.39).
    let friction = if p.contact.friction >= 0.05 { 1.39 } else { 1.0 };
    base * steps * size * friction
}

/// A quasi-static run's price with `shear_increments` against the default
/// 60: the compression's 20 load increments take `QS_COMPRESSION_SHARE` of
/// the default run and stay, the shear's time goes as the increments to
/// `QS_INCREMENTS_EXPONENT` (smaller increments take fewer iterations
/// each). Measured at `theta = 0` (session 37, version 26, one core): five
/// peanuts with 30, 60, 120 and 240 increments 0.86, 1.20, 2.03 and 2.91 s
/// (1.34 and 3.33 s in a second pair), 39 peanuts with 60 and 240 27.6 and
/// 54.4 s; the compression held 1424 of 3772 and 3849 of 10 196 Newton
/// iterations at 60 (0.38 both), so the shear's time went as the
/// increments to 0.88 (five, 30 against 60), 0.86 and 0.88 (five, 240)
/// and 0.68 (39, 240): 0.8 prices 240 at 2.26 times 60, 7 to 9 % under
/// five peanuts and 15 % over 39.
fn qs_increments_factor(shear_increments: usize) -> f64 {
    const QS_COMPRESSION_SHARE: f64 = 0.38;
    const QS_INCREMENTS_EXPONENT: f64 = 0.8;
    let Mode::QuasiStatic {
        shear_increments: default,
        ..
    } = Mode::QUASI_STATIC
    else {
        unreachable!("Mode::QUASI_STATIC is quasi-static")
    };
    let ratio = shear_increments as f64 / default as f64;
    QS_COMPRESSION_SHARE + (1.0 - QS_COMPRESSION_SHARE) * ratio.powf(QS_INCREMENTS_EXPONENT)
}

/// `table`'s value at `n`: a power law between its neighbouring entries
/// (`(n, value)`, ascending), extended from the nearest pair.
fn power_law(table: &[(f64, f64)], n: f64) -> f64 {
    let k = table.windows(2).position(|w| n <= w[1].0).unwrap_or(table.len() - 2);
    let ((n0, t0), (n1, t1)) = (table[k], table[k + 1]);
    t0 * (n / n0).powf((t1 / t0).ln() / (n1 / n0).ln())
}

/// The DOFs of one grain of `p`'s design, mesh and element order (it is
/// meshed: milliseconds, 26 ms for the extreme design).
pub fn grain_dofs(p: &SimulationParams) -> Result<usize> {
    let shape = crate::geometry::GrainShape::new(p.design, p.radius_m)?;
    let mesh = crate::mesh::GrainMesh::reference(&shape, &p.mesh)?;
    Ok(crate::fem::FeSpace::new(&mesh, p.order).n_dofs())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A job's id hashes its mode's model version: a dynamic job keeps the
    /// version (and the id) of the last change to the dynamic mode when
    /// only the quasi-static mode changed since, and the other way round.
    /// The id below is the one version 22 gave this job (the paper
    /// campaigns' store of session 26).
    #[test]
    fn a_job_id_hashes_its_modes_model_version() {
        use crate::experiment::{DYNAMIC_MODEL_VERSION, QUASI_STATIC_MODEL_VERSION};
        let mut p = SimulationParams::new(crate::geometry::Design::new(2, 0.16).unwrap(), 1, 1);
        let dynamic = Job::new(p.clone()).unwrap();
        let doc: serde_json::Value = serde_json::from_str(&dynamic.canonical).unwrap();
        assert_eq!(doc["model_version"], DYNAMIC_MODEL_VERSION);
        p.mode = Mode::QUASI_STATIC;
        let qs = Job::new(p).unwrap();
        let doc: serde_json::Value = serde_json::from_str(&qs.canonical).unwrap();
        assert_eq!(doc["model_version"], QUASI_STATIC_MODEL_VERSION);
        assert_ne!(DYNAMIC_MODEL_VERSION, QUASI_STATIC_MODEL_VERSION);
        assert_eq!(
            dynamic.id, "5c577abb77608d1d",
            "a dynamic job's id moved: bump only with the dynamic numbers"
        );
    }

    /// A quasi-static job's price follows its shear increments: the
    /// default's at 60, more than that and less than in proportion above.
    #[test]
    fn quasi_static_prices_follow_the_shear_increments() {
        let mut p = SimulationParams::new(crate::geometry::Design::new(2, 0.16).unwrap(), 3, 13);
        let price = |p: &SimulationParams, n: usize| {
            let mut p = p.clone();
            p.mode = Mode::quasi_static(n);
            estimated_cost_s(&p, 2562)
        };
        let at60 = price(&p, 60);
        p.mode = Mode::QUASI_STATIC;
        assert_eq!(estimated_cost_s(&p, 2562), at60, "the default is 60 increments");
        // Within what 240 against 60 measured: 39 peanuts 54.4 against
        // 27.6 s (1.97), five peanuts 2.91 against 1.20 s (2.43).
        let r = price(&p, 240) / at60;
        assert!((1.97..=2.43).contains(&r), "240 increments: {r}");
        // Five peanuts 30 against 60: 0.86 against 1.20 s (0.72).
        let r = price(&p, 30) / at60;
        assert!((r - 0.72).abs() < 0.03, "30 increments: {r}");
    }

    /// The cost tables' interpolation: the table's values at its sizes, the
    /// geometric mean between two sizes at their geometric mean, and the
    /// nearest pair's law beyond the ends.
    #[test]
    fn power_law_interpolates_the_tables_between_their_sizes() {
        let table = [(1.0, 2.0), (4.0, 8.0), (16.0, 16.0)];
        for (n, v) in table {
            assert!((power_law(&table, n) - v).abs() <= 1e-12 * v, "at {n}");
        }
        assert!((power_law(&table, 2.0) - 4.0).abs() <= 1e-12);
        assert!((power_law(&table, 8.0) - 8.0 * 2f64.sqrt()).abs() <= 1e-12);
        // Beyond the ends: the first pair's law (t ~ n) below, the last
        // pair's (t ~ n^0.5) above.
        assert!((power_law(&table, 0.5) - 1.0).abs() <= 1e-12);
        assert!((power_law(&table, 64.0) - 32.0).abs() <= 1e-12);
    }
}
