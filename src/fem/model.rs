//! One grain's FE model in its reference orientation: the space, the
//! assembled `K` and `M` (same sparsity pattern), the pattern's symbolic
//! Cholesky analysis, and the factorised effective matrix of a time-stepping
//! scheme (Newmark or quasi-static) as a cacheable value.

use faer::sparse::Triplet;

use super::element::{self, MAX_ELEMENT_DOFS};
use super::material::{Material, Plane};
use super::newmark::NewmarkRule;
use super::quadrature::SEGMENT_GAUSS_3;
use super::space::{ElementOrder, FeSpace};
use super::sparse::{self, Cholesky, Csc, Symbolic};
use crate::error::{Error, Result};
use crate::geometry::Point;
use crate::mesh::GrainMesh;

/// Everything a grain model depends on, as exact bit patterns: two models
/// with equal keys are identical. Floats are kept as their `to_bits()`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
pub struct ModelKey {
    /// `N_lobe`.
    pub lobes: u32,
    /// `A / R`, bits.
    pub amplitude_bits: u64,
    /// `R` (m), bits.
    pub radius_bits: u64,
    /// Mesh size (m), bits.
    pub mesh_size_bits: u64,
    /// Lobe resolution, bits.
    pub lobe_resolution_bits: u64,
    /// Refinement angle (deg), bits.
    pub refine_angle_bits: u64,
    /// Outer resolution, bits.
    pub outer_resolution_bits: u64,
    /// Element order, 1 or 2.
    pub order: u32,
    /// `E` (Pa), bits.
    pub youngs_bits: u64,
    /// `nu`, bits.
    pub poisson_bits: u64,
    /// `rho` (kg/m^3), bits.
    pub density_bits: u64,
    /// Plane strain or stress.
    pub plane: Plane,
    /// Mass treatment.
    pub mass: MassTreatment,
}

impl ModelKey {
    /// The key of the model of `mesh` (its reference mesh), `order`, `material`, `mass`.
    pub fn new(mesh: &GrainMesh, order: ElementOrder, material: &Material, mass: MassTreatment) -> Self {
        ModelKey {
            lobes: mesh.shape.design.lobes(),
            amplitude_bits: mesh.shape.design.amplitude_r().to_bits(),
            radius_bits: mesh.shape.radius_m.to_bits(),
            mesh_size_bits: mesh.params.size_m.to_bits(),
            lobe_resolution_bits: mesh.params.lobe_resolution.to_bits(),
            refine_angle_bits: mesh.params.refine_angle_deg.to_bits(),
            outer_resolution_bits: mesh.params.outer_resolution.to_bits(),
            order: order.as_int(),
            youngs_bits: material.youngs_pa.to_bits(),
            poisson_bits: material.poisson.to_bits(),
            density_bits: material.density_kg_m3.to_bits(),
            plane: material.plane,
            mass,
        }
    }
}

/// How the mass matrix is built.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MassTreatment {
    /// The consistent mass `rho int N^T N`.
    Consistent,
    /// Mass redistribution (Khenous, Laborde and Renard 2008): the
    /// outer-boundary nodes, the only ones contact touches, carry no mass;
    /// each element's boundary shape functions are folded into its other
    /// nodes (`N_i + sum_b N_b / n_interior`) before the consistent mass is
    /// integrated, which keeps the total mass and the partition of unity.
    /// Without it, average acceleration leaves every stiff penalty contact
    /// between masses ringing at the Nyquist frequency (velocities and
    /// contact forces alternating from step to step), since it damps nothing
    /// at `omega dt >> 1` and Rayleigh damping does not act on contact springs.
    MasslessOuterBoundary,
}

/// Rayleigh damping `C = alpha M + beta K`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Damping {
    /// Mass-proportional coefficient `alpha` (1/s). Default 0.
    pub alpha_per_s: f64,
    /// Stiffness-proportional coefficient `beta` (s). Default 1e-3.
    pub beta_s: f64,
}

impl Default for Damping {
    fn default() -> Self {
        Damping {
            alpha_per_s: 0.0,
            beta_s: 1e-3,
        }
    }
}

impl Damping {
    /// No damping.
    pub const NONE: Damping = Damping {
        alpha_per_s: 0.0,
        beta_s: 0.0,
    };

    /// Checks `alpha >= 0`, `beta >= 0`, finite.
    pub fn validate(&self) -> Result<()> {
        if !self.alpha_per_s.is_finite() || self.alpha_per_s < 0.0 {
            return Err(Error::invalid(
                "Rayleigh alpha",
                self.alpha_per_s,
                "a finite value >= 0 in 1/s",
            ));
        }
        if !self.beta_s.is_finite() || self.beta_s < 0.0 {
            return Err(Error::invalid("Rayleigh beta", self.beta_s, "a finite value >= 0 in s"));
        }
        Ok(())
    }

    /// Modal damping ratio at angular frequency `omega` (rad/s):
    /// `zeta = (alpha / omega + beta omega) / 2`.
    pub fn ratio(&self, omega: f64) -> f64 {
        0.5 * (self.alpha_per_s / omega + self.beta_s * omega)
    }
}

/// How a grain is advanced over one step; fixes the effective matrix
/// `K_eff = c_k K + c_m M` that is factorised once.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Scheme {
    /// Newmark average acceleration with time step `dt_s` (s) and Rayleigh
    /// damping: `K_eff = (1 + 2 beta / dt) K + (4 / dt^2 + 2 alpha / dt) M`.
    Newmark {
        /// Time step (s).
        dt_s: f64,
        /// Rayleigh damping.
        damping: Damping,
        /// Newmark's `gamma_N` ([`NewmarkRule`]): 1/2 (the default) is
        /// average acceleration, the protocol's rule; the dynamic
        /// compression may step with a dissipative one (model version 19).
        #[serde(default = "average_acceleration")]
        gamma_n: f64,
    },
    /// Quasi-static increments `K du + c M du = F - K u_n`: no inertia, no
    /// damping; the small pseudo-inertia `c M du` (`c` in 1/s^2) only
    /// regularises the rigid-body modes of a grain held by contacts alone.
    /// `K_eff = K + c M`.
    QuasiStatic {
        /// The regularisation coefficient `c` (1/s^2).
        regularisation_per_s2: f64,
    },
}

/// Newmark's `gamma_N` of average acceleration.
pub const AVERAGE_ACCELERATION: f64 = 0.5;

fn average_acceleration() -> f64 {
    AVERAGE_ACCELERATION
}

impl Scheme {
    /// Checks the parameters.
    pub fn validate(&self) -> Result<()> {
        match *self {
            Scheme::Newmark { dt_s, damping, gamma_n } => {
                if !dt_s.is_finite() || dt_s <= 0.0 {
                    return Err(Error::invalid("time step dt", dt_s, "a finite time > 0 in s"));
                }
                if !NewmarkRule::GAMMA_N.contains(&gamma_n) {
                    return Err(Error::invalid("Newmark gamma_N", gamma_n, "a value in [0.5, 1]"));
                }
                damping.validate()
            }
            Scheme::QuasiStatic {
                regularisation_per_s2: c,
            } => {
                if !c.is_finite() || c <= 0.0 {
                    return Err(Error::invalid(
                        "quasi-static regularisation",
                        c,
                        "a finite value > 0 in 1/s^2",
                    ));
                }
                Ok(())
            }
        }
    }

    /// `(c_k, c_m)` of `K_eff = c_k K + c_m M`.
    pub fn coefficients(&self) -> (f64, f64) {
        match *self {
            // K_eff = K + g1 C + a1 M (at average acceleration, to the
            // last bit: 1 + 2 beta / dt and 4 / dt^2 + 2 alpha / dt).
            Scheme::Newmark { dt_s, damping, gamma_n } => {
                let r = NewmarkRule::new(dt_s, gamma_n);
                (
                    1.0 + r.effective_mass(0.0, damping.beta_s),
                    r.effective_mass(1.0, damping.alpha_per_s),
                )
            }
            Scheme::QuasiStatic { regularisation_per_s2 } => (1.0, regularisation_per_s2),
        }
    }

    /// The Newmark rule of a Newmark scheme.
    pub fn newmark_rule(&self) -> Option<NewmarkRule> {
        match *self {
            Scheme::Newmark { dt_s, gamma_n, .. } => Some(NewmarkRule::new(dt_s, gamma_n)),
            Scheme::QuasiStatic { .. } => None,
        }
    }

    fn key_bits(&self) -> [u64; 5] {
        match *self {
            Scheme::Newmark { dt_s, damping, gamma_n } => [
                1,
                dt_s.to_bits(),
                damping.alpha_per_s.to_bits(),
                damping.beta_s.to_bits(),
                gamma_n.to_bits(),
            ],
            Scheme::QuasiStatic { regularisation_per_s2 } => [2, regularisation_per_s2.to_bits(), 0, 0, 0],
        }
    }
}

/// What a step factorisation depends on: the model and the scheme.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
pub struct FactorKey {
    /// The model.
    pub model: ModelKey,
    /// The scheme: a tag (1 Newmark, 2 quasi-static) and its parameters' bits.
    pub scheme: [u64; 5],
}

/// The factorised effective matrix `K_eff = c_k K + c_m M` of one design
/// for one scheme, shared by every grain of that design in every job with
/// the same key.
#[derive(Debug)]
pub struct StepFactor {
    /// What it was built from.
    pub key: FactorKey,
    /// The scheme.
    pub scheme: Scheme,
    /// Coefficient of `K` in `K_eff`.
    pub c_k: f64,
    /// Coefficient of `M` in `K_eff` (1/s^2).
    pub c_m: f64,
    /// The Cholesky factorisation of `K_eff`.
    pub cholesky: Cholesky,
}

/// Folds the element mass of the nodes flagged in `on_outer` into the
/// element's other nodes: `M~ = T M T^T` with `T_ii = 1`, `T_ib = 1 / n_interior`.
/// An element with no other node keeps its mass.
fn redistribute_mass(me: &mut [f64], nodes: &[usize], on_outer: &[bool], k: usize) {
    let nd = 2 * k;
    let boundary: Vec<usize> = (0..k).filter(|&a| on_outer[nodes[a]]).collect();
    let interior: Vec<usize> = (0..k).filter(|&a| !on_outer[nodes[a]]).collect();
    if boundary.is_empty() || interior.is_empty() {
        return;
    }
    let share = 1.0 / interior.len() as f64;
    // Scalar mass per node pair (the same for x and y).
    let m = |a: usize, b: usize, me: &[f64]| me[(2 * a) * nd + 2 * b];
    let mut t = [[0.0; 6]; 6]; // T[i][a]
    for &i in &interior {
        t[i][i] = 1.0;
        for &b in &boundary {
            t[i][b] = share;
        }
    }
    let mut out = [[0.0; 6]; 6];
    for &i in &interior {
        for &j in &interior {
            let mut s = 0.0;
            for a in 0..k {
                for b in 0..k {
                    s += t[i][a] * m(a, b, me) * t[j][b];
                }
            }
            out[i][j] = s;
        }
    }
    for a in 0..k {
        for b in 0..k {
            me[(2 * a) * nd + 2 * b] = out[a][b];
            me[(2 * a + 1) * nd + 2 * b + 1] = out[a][b];
        }
    }
}

/// Which boundary of a grain.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Boundary {
    /// The outer circle.
    Outer,
    /// The void.
    Void,
}

/// A grain's FE model in its reference orientation.
#[derive(Debug)]
pub struct GrainModel {
    /// The FE space (nodes, elements, boundary loops).
    pub space: FeSpace,
    /// The material.
    pub material: Material,
    /// Identity of this model.
    pub key: ModelKey,
    stiffness: Csc,
    mass: Csc,
    stiffness_lower: Csc,
    mass_lower: Csc,
    symbolic: Symbolic,
    area_m2: f64,
    fused: FusedKm,
    /// `K` as its lower triangle of 2x2 node blocks, for `K x` alone.
    stiffness_blocks: sparse::SymBlocks2,
    /// Every element's physical shape-function gradients at each point of
    /// its quadrature rule, in the reference configuration (element-major).
    qp_gradients: Vec<[[f64; 2]; 6]>,
}

/// `K` and `M` on their common pattern (both triangles), 32-bit indices:
/// the products `K x`, `M y` and `v^T M v` in one pass over the pattern
/// instead of three, and `K x` alone as a gather over `K`'s values.
#[derive(Debug, Clone)]
struct FusedKm {
    col_ptr: Vec<u32>,
    row_idx: Vec<u32>,
    k: Vec<f64>,
    m: Vec<f64>,
}

impl FusedKm {
    fn new(k: &Csc, m: &Csc) -> Result<Self> {
        let (sk, sm) = (k.symbolic(), m.symbolic());
        if sk.col_ptr() != sm.col_ptr() || sk.row_idx() != sm.row_idx() {
            return Err(Error::Numerical("stiffness and mass patterns differ".into()));
        }
        let small =
            |v: usize| u32::try_from(v).map_err(|_| Error::Numerical(format!("grain matrix too large ({v} entries)")));
        Ok(FusedKm {
            col_ptr: sk.col_ptr().iter().map(|&v| small(v)).collect::<Result<_>>()?,
            row_idx: sk.row_idx().iter().map(|&v| small(v)).collect::<Result<_>>()?,
            k: k.val().to_vec(),
            m: m.val().to_vec(),
        })
    }
}

impl GrainModel {
    /// Assembles the model of `mesh` with elements of `order` and `material`,
    /// consistent mass.
    pub fn new(mesh: &GrainMesh, order: ElementOrder, material: &Material) -> Result<Self> {
        Self::with_mass(mesh, order, material, MassTreatment::Consistent)
    }

    /// Assembles the model with the mass treatment `mass`.
    pub fn with_mass(
        mesh: &GrainMesh,
        order: ElementOrder,
        material: &Material,
        treatment: MassTreatment,
    ) -> Result<Self> {
        material.validate()?;
        let space = FeSpace::new(mesh, order);
        let mut on_outer = vec![false; space.n_nodes()];
        if treatment == MassTreatment::MasslessOuterBoundary {
            for &i in &space.outer_loop {
                on_outer[i] = true;
            }
        }
        let n = space.n_dofs();
        let k = order.nodes_per_element();
        let nd = 2 * k;
        let mut tk = Vec::with_capacity(space.n_elements() * nd * nd);
        let mut tm = Vec::with_capacity(space.n_elements() * nd * nd);
        let mut ke = [0.0; MAX_ELEMENT_DOFS * MAX_ELEMENT_DOFS];
        let mut me = [0.0; MAX_ELEMENT_DOFS * MAX_ELEMENT_DOFS];
        let mut x = [[0.0; 2]; 6];
        let mut area = 0.0;
        for e in 0..space.n_elements() {
            let nodes = space.element(e);
            for (xi, &i) in x.iter_mut().zip(nodes) {
                *xi = space.nodes[i];
            }
            element::element_matrices(order, &x[..k], material, &mut ke, &mut me)
                .map_err(|err| Error::Numerical(format!("element {e}: {err}")))?;
            area += element::element_area(order, &x[..k])?;
            if treatment == MassTreatment::MasslessOuterBoundary {
                redistribute_mass(&mut me, nodes, &on_outer, k);
            }
            for a in 0..nd {
                let row = 2 * nodes[a / 2] + a % 2;
                for b in 0..nd {
                    let col = 2 * nodes[b / 2] + b % 2;
                    tk.push(Triplet::new(row, col, ke[a * nd + b]));
                    tm.push(Triplet::new(row, col, me[a * nd + b]));
                }
            }
        }
        let stiffness = sparse::from_triplets(n, &tk)?;
        let mass = sparse::from_triplets(n, &tm)?;
        let stiffness_lower = sparse::lower_triangle(&stiffness)?;
        let mass_lower = sparse::lower_triangle(&mass)?;
        debug_assert_eq!(stiffness_lower.symbolic().row_idx(), mass_lower.symbolic().row_idx());
        let symbolic = sparse::analyse(&stiffness_lower)?;
        let fused = FusedKm::new(&stiffness, &mass)?;
        let stiffness_blocks = sparse::SymBlocks2::new(&stiffness)?;
        let rule = element::rule(order);
        let mut qp_gradients = Vec::with_capacity(space.n_elements() * rule.points.len());
        for e in 0..space.n_elements() {
            let mut x = [[0.0; 2]; 6];
            for (xi, &i) in x.iter_mut().zip(space.element(e)) {
                *xi = space.nodes[i];
            }
            for l in rule.points {
                qp_gradients.push(element::gradients(order, &x[..k], *l)?.1);
            }
        }
        Ok(GrainModel {
            key: ModelKey::new(mesh, order, material, treatment),
            space,
            material: *material,
            stiffness,
            mass,
            stiffness_lower,
            mass_lower,
            symbolic,
            area_m2: area,
            fused,
            stiffness_blocks,
            qp_gradients,
        })
    }

    /// Number of DOFs.
    pub fn n_dofs(&self) -> usize {
        self.space.n_dofs()
    }

    /// The stiffness matrix `K` (N/m per metre of depth), both triangles.
    pub fn stiffness(&self) -> &Csc {
        &self.stiffness
    }

    /// The consistent mass matrix `M` (kg per metre of depth), both triangles.
    pub fn mass(&self) -> &Csc {
        &self.mass
    }

    /// The symbolic Cholesky analysis of the pattern of `K` (and `M`).
    pub fn symbolic(&self) -> &Symbolic {
        &self.symbolic
    }

    /// Total mass of the grain (kg per metre of depth), from its mass matrix.
    pub fn mass_total_kg_m(&self) -> f64 {
        let ones: Vec<f64> = (0..self.n_dofs()).map(|i| if i % 2 == 0 { 1.0 } else { 0.0 }).collect();
        sparse::bilinear(&self.mass, &ones, &ones)
    }

    /// Area of the discretised grain (m^2), by quadrature of the element maps.
    pub fn area_m2(&self) -> f64 {
        self.area_m2
    }

    /// DOFs of the outer-boundary nodes (the only ones contact touches).
    pub fn outer_dofs(&self) -> Vec<usize> {
        self.space.outer_dofs()
    }

    /// The lower triangle of `c_k K + c_m M`.
    pub fn combination_lower(&self, c_k: f64, c_m: f64) -> Csc {
        let mut a = self.stiffness_lower.clone();
        for (v, (k, m)) in a
            .val_mut()
            .iter_mut()
            .zip(self.stiffness_lower.val().iter().zip(self.mass_lower.val()))
        {
            *v = c_k * k + c_m * m;
        }
        a
    }

    /// Factorises the effective matrix of `scheme`, reusing this model's
    /// symbolic analysis.
    pub fn step_factor(&self, scheme: Scheme) -> Result<StepFactor> {
        scheme.validate()?;
        let (c_k, c_m) = scheme.coefficients();
        let cholesky = Cholesky::factorize(self.symbolic.clone(), &self.combination_lower(c_k, c_m))?;
        Ok(StepFactor {
            key: FactorKey {
                model: self.key,
                scheme: scheme.key_bits(),
            },
            scheme,
            c_k,
            c_m,
            cholesky,
        })
    }

    /// The Newmark factorisation for time step `dt_s` (s) and `damping`.
    pub fn newmark_factor(&self, dt_s: f64, damping: Damping) -> Result<StepFactor> {
        self.step_factor(Scheme::Newmark {
            dt_s,
            damping,
            gamma_n: AVERAGE_ACCELERATION,
        })
    }

    /// Strain energy `u^T K u / 2` (J per metre of depth).
    pub fn strain_energy(&self, u: &[f64]) -> f64 {
        0.5 * sparse::bilinear(&self.stiffness, u, u)
    }

    /// `y += M y_m - K x_k` and `v^T M v / 2` (the kinetic energy of `v`,
    /// J per metre of depth), in one pass over the common pattern of `K`
    /// and `M`. The products are those of [`sparse::matvec_add`] and the
    /// energy that of [`GrainModel::kinetic_energy`], summed in another
    /// order (equal to round-off).
    pub fn newmark_products(&self, x_k: &[f64], y_m: &[f64], v: &[f64], y: &mut [f64]) -> f64 {
        let FusedKm { col_ptr, row_idx, k, m } = &self.fused;
        let n = self.n_dofs();
        assert!(
            x_k.len() == n && y_m.len() == n && v.len() == n && y.len() == n,
            "vector lengths"
        );
        // Both matrices are symmetric: column j is row j, so each output
        // entry is a gather over one column (no scattered stores).
        let mut ke = 0.0;
        for j in 0..n {
            let range = col_ptr[j] as usize..col_ptr[j + 1] as usize;
            let (mut acc, mut mv) = (0.0, 0.0);
            for ((&r, &kv), &mvv) in row_idx[range.clone()].iter().zip(&k[range.clone()]).zip(&m[range]) {
                let r = r as usize;
                acc += mvv * y_m[r] - kv * x_k[r];
                mv += mvv * v[r];
            }
            y[j] += acc;
            ke += mv * v[j];
        }
        0.5 * ke
    }

    /// `y = K x`, as [`sparse::matvec`] with the stiffness (summed in
    /// another order: equal to round-off), in one pass over `K`'s lower
    /// triangle of node blocks ([`sparse::SymBlocks2`]).
    pub fn stiffness_product(&self, x: &[f64], y: &mut [f64]) {
        self.stiffness_blocks.product(x, y);
    }

    /// Kinetic energy `v^T M v / 2` (J per metre of depth).
    pub fn kinetic_energy(&self, v: &[f64]) -> f64 {
        0.5 * sparse::bilinear(&self.mass, v, v)
    }

    /// Consistent nodal forces (N/m) of a uniform pressure `p_pa` (Pa,
    /// positive pushing on the solid) on `boundary`: `f = -int N p n ds`
    /// with `n` the solid's outward normal, exact on the element edges (curved
    /// for quadratic elements).
    pub fn pressure_load(&self, boundary: Boundary, p_pa: f64) -> Vec<f64> {
        let s = &self.space;
        let (lp, solid_on_left) = match boundary {
            Boundary::Outer => (&s.outer_loop, true),
            Boundary::Void => (&s.void_loop, false),
        };
        let mut f = vec![0.0; s.n_dofs()];
        let quadratic = s.order == ElementOrder::Quadratic;
        let step = if quadratic { 2 } else { 1 };
        let m = lp.len();
        for k in (0..m).step_by(step) {
            let ids: Vec<usize> = if quadratic {
                vec![lp[k], lp[k + 1], lp[(k + 2) % m]]
            } else {
                vec![lp[k], lp[(k + 1) % m]]
            };
            let x: Vec<Point> = ids.iter().map(|&i| s.nodes[i]).collect();
            for &(t, w) in &SEGMENT_GAUSS_3 {
                // Edge shape functions and tangent dx/dt on t in [0, 1].
                let (n, dx): (Vec<f64>, Point) = if quadratic {
                    let n = vec![(1.0 - t) * (1.0 - 2.0 * t), 4.0 * t * (1.0 - t), t * (2.0 * t - 1.0)];
                    let dn = [4.0 * t - 3.0, 4.0 - 8.0 * t, 4.0 * t - 1.0];
                    let dx = [0, 1].map(|c| (0..3).map(|a| dn[a] * x[a][c]).sum::<f64>());
                    (n, dx)
                } else {
                    (vec![1.0 - t, t], [x[1][0] - x[0][0], x[1][1] - x[0][1]])
                };
                // n ds: to the right of the tangent when the solid is on the left.
                let nds = if solid_on_left {
                    [dx[1], -dx[0]]
                } else {
                    [-dx[1], dx[0]]
                };
                for (a, &i) in ids.iter().enumerate() {
                    f[2 * i] -= w * p_pa * n[a] * nds[0];
                    f[2 * i + 1] -= w * p_pa * n[a] * nds[1];
                }
            }
        }
        f
    }

    /// Strain `(eps_xx, eps_yy, gamma_xy)` of element `e` at barycentric
    /// point `l`, for displacements `u` (in this model's frame).
    pub fn strain(&self, e: usize, u: &[f64], l: [f64; 3]) -> Result<[f64; 3]> {
        let (x, ue) = self.gather(e, u);
        let k = self.space.order.nodes_per_element();
        element::strain_at(self.space.order, &x[..k], &ue[..2 * k], l)
    }

    /// Over every element's quadrature points, for displacements `u`: the
    /// smallest ratio of the deformed to the reference Jacobian determinant,
    /// `det(I + grad u)` (zero or negative when an element inverts), and the
    /// largest principal strain magnitude. One pass, with the reference
    /// gradients cached when the model was built.
    pub fn deformation_extremes(&self, u: &[f64]) -> (f64, f64) {
        let k = self.space.order.nodes_per_element();
        let n_points = element::rule(self.space.order).points.len();
        let (mut min_ratio, mut max_strain) = (f64::INFINITY, 0.0f64);
        for e in 0..self.space.n_elements() {
            let nodes = self.space.element(e);
            for g in &self.qp_gradients[e * n_points..(e + 1) * n_points] {
                // grad u = [[a, b], [c, d]] = [[dux/dx, dux/dy], [duy/dx, duy/dy]].
                let (mut a, mut b, mut c, mut d) = (0.0, 0.0, 0.0, 0.0);
                for (ga, &i) in g[..k].iter().zip(nodes) {
                    let (ux, uy) = (u[2 * i], u[2 * i + 1]);
                    a += ux * ga[0];
                    b += ux * ga[1];
                    c += uy * ga[0];
                    d += uy * ga[1];
                }
                min_ratio = min_ratio.min((1.0 + a) * (1.0 + d) - b * c);
                let (exx, eyy, gxy) = (a, d, b + c);
                let centre = 0.5 * (exx + eyy);
                let radius = (0.25 * (exx - eyy).powi(2) + 0.25 * gxy * gxy).sqrt();
                max_strain = max_strain.max((centre + radius).abs()).max((centre - radius).abs());
            }
        }
        (min_ratio, max_strain)
    }

    fn gather(&self, e: usize, u: &[f64]) -> ([Point; 6], [f64; 12]) {
        let mut x = [[0.0; 2]; 6];
        let mut ue = [0.0; 12];
        for (a, &i) in self.space.element(e).iter().enumerate() {
            x[a] = self.space.nodes[i];
            if !u.is_empty() {
                ue[2 * a] = u[2 * i];
                ue[2 * a + 1] = u[2 * i + 1];
            }
        }
        (x, ue)
    }
}
