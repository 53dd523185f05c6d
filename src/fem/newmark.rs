//! Newmark average acceleration (`gamma_N = 1/2`, `beta_N = 1/4`: implicit,
//! unconditionally stable, no numerical damping) for one grain,
//! `M a + C v + K u = F`, and the dissipative members of Newmark's family
//! (`gamma_N > 1/2`, [`NewmarkRule`]; the dynamic compression's since model
//! version 19). Average acceleration in incremental form:
//!
//! `K_eff du = F_{n+1} - K (u_n - beta v_n) + M ((4/dt + alpha) v_n + a_n)`,
//! then `u_{n+1} = u_n + du`, `v_{n+1} = 2 du / dt - v_n`,
//! `a_{n+1} = 4 du / dt^2 - 4 v_n / dt - a_n`,
//!
//! with `K_eff = (1 + 2 beta / dt) K + (4 / dt^2 + 2 alpha / dt) M` factorised
//! once ([`StepFactor`]). The quasi-static scheme shares the machinery:
//! `(K + c M) du = F_{n+1} - K u_n`, `u_{n+1} = u_n + du`.
//! Contact adds forces that depend on `u_{n+1}`; the contact solver builds on
//! [`GrainStepper::effective_rhs`] and [`GrainStepper::advance`] and solves
//! with the same factorisation; from its second step on it carries each
//! grain's [`StateImages`] and advances them with
//! [`GrainStepper::advance_with_images`] (one product with `K` a step).

use super::model::{GrainModel, Scheme, StepFactor};
use super::sparse::{self, Cholesky, SolveWorkspace};
use crate::error::Result;

/// Displacement, velocity and acceleration of one grain (its own frame).
#[derive(Debug, Clone, PartialEq)]
pub struct NewmarkState {
    /// Displacement (m).
    pub u: Vec<f64>,
    /// Velocity (m/s).
    pub v: Vec<f64>,
    /// Acceleration (m/s^2).
    pub a: Vec<f64>,
}

impl NewmarkState {
    /// A grain at rest, undeformed, unloaded.
    pub fn at_rest(n_dofs: usize) -> Self {
        NewmarkState {
            u: vec![0.0; n_dofs],
            v: vec![0.0; n_dofs],
            a: vec![0.0; n_dofs],
        }
    }

    /// A state with displacement `u`, velocity `v` and the acceleration that
    /// balances the force `f`: `a = M^-1 (f - C v - K u)`.
    pub fn balanced(model: &GrainModel, damping: super::Damping, u: Vec<f64>, v: Vec<f64>, f: &[f64]) -> Result<Self> {
        let n = model.n_dofs();
        let mut r = f.to_vec();
        sparse::matvec_add(model.stiffness(), -1.0, &u, &mut r);
        sparse::matvec_add(model.stiffness(), -damping.beta_s, &v, &mut r);
        sparse::matvec_add(model.mass(), -damping.alpha_per_s, &v, &mut r);
        let m = Cholesky::factorize(model.symbolic().clone(), &model.combination_lower(0.0, 1.0))?;
        let mut ws = SolveWorkspace::new(&m, 1);
        m.solve_in_place(&mut r, &mut ws);
        debug_assert_eq!(r.len(), n);
        Ok(NewmarkState { u, v, a: r })
    }
}

/// The matrices' images `K u`, `K v`, `M v`, `M a` of a Newmark state,
/// carried along with it ([`GrainStepper::advance_with_images`]): the next
/// step's effective right-hand side is their combination, and advancing
/// them takes one product with `K`, of the increment, where the right-hand
/// side from the state takes a pass over both matrices with three vectors.
/// The increment's mass image comes from the increment equation it solved,
/// `K_eff du = r`: `M du = (r - c_K K du) / c_M`. At a dynamic time step
/// `c_M M` is the larger part of `K_eff` (`c_K K` exceeds it only on the
/// mesh's highest modes, a few times at the protocol's step), so the
/// subtraction loses no more than a digit; in the quasi-static scheme
/// (`c_M` a small regularisation) it would lose everything, so images are
/// for the Newmark scheme alone.
#[derive(Debug, Clone, PartialEq)]
pub struct StateImages {
    /// `K u` (N/m).
    pub ku: Vec<f64>,
    /// `K v`.
    pub kv: Vec<f64>,
    /// `M v`.
    pub mv: Vec<f64>,
    /// `M a`.
    pub ma: Vec<f64>,
    /// `K a` where the scheme's rule uses the acceleration
    /// ([`NewmarkRule::uses_acceleration`]); empty otherwise.
    pub ka: Vec<f64>,
}

impl StateImages {
    /// The images of `state` for a step with `rule`, by four products (five
    /// where the rule uses the acceleration).
    pub fn of(model: &GrainModel, state: &NewmarkState, rule: &NewmarkRule) -> Self {
        let n = model.n_dofs();
        let product = |a: &sparse::Csc, x: &[f64]| {
            let mut y = vec![0.0; n];
            sparse::matvec(a, x, &mut y);
            y
        };
        StateImages {
            ku: product(model.stiffness(), &state.u),
            kv: product(model.stiffness(), &state.v),
            mv: product(model.mass(), &state.v),
            ma: product(model.mass(), &state.a),
            ka: if rule.uses_acceleration() {
                product(model.stiffness(), &state.a)
            } else {
                Vec::new()
            },
        }
    }
}

/// One step of the Newmark family, `u_(n+1) = u_n + dt v_n + dt^2 ((1/2 -
/// beta_N) a_n + beta_N a_(n+1))`, `v_(n+1) = v_n + dt ((1 - gamma_N) a_n +
/// gamma_N a_(n+1))`, with `beta_N = (gamma_N + 1/2)^2 / 4`: at `gamma_N =
/// 1/2` average acceleration (`beta_N = 1/4`, the protocol's rule, no
/// numerical damping), above it a rule that damps the modes a step does
/// not resolve: an undamped one by the factor `(3/2 - gamma_N) / (gamma_N +
/// 1/2)` a step at infinite frequency (0.82 at `gamma_N = 0.6`), an
/// overdamped stiff one (Rayleigh `beta K`) at its physical creep rate
/// `exp(-dt / beta)`, where average acceleration keeps it alternating in
/// sign, undamped. In incremental form, from the increment `d = u_(n+1) - u_n`:
/// `a_(n+1) = a1 d - a2 v_n - a3 a_n`, `v_(n+1) = g1 d + g2 v_n + g3 a_n`.
/// At `gamma_N = 1/2` every coefficient is the average acceleration one to
/// the last bit (`4 / dt^2`, `4 / dt`, 1, `2 / dt`, -1, 0), so that the
/// rule's results are its results bit for bit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NewmarkRule {
    /// Time step (s).
    pub dt: f64,
    /// `1 / beta_N`.
    pub inv_beta: f64,
    /// `gamma_N / beta_N`.
    pub gamma_over_beta: f64,
    a1: f64,
    a2: f64,
    a3: f64,
    g1: f64,
    g2: f64,
    g3: f64,
}

impl NewmarkRule {
    /// The `gamma_N` the rule takes: from average acceleration (1/2) to 1.
    pub const GAMMA_N: std::ops::RangeInclusive<f64> = 0.5..=1.0;

    /// The rule at time step `dt` (s) with `gamma_N = gamma`.
    pub fn new(dt: f64, gamma: f64) -> Self {
        let beta = 0.25 * (gamma + 0.5) * (gamma + 0.5);
        let inv_beta = 1.0 / beta;
        let gamma_over_beta = gamma / beta;
        NewmarkRule {
            dt,
            inv_beta,
            gamma_over_beta,
            a1: inv_beta / (dt * dt),
            a2: inv_beta / dt,
            a3: 0.5 * inv_beta - 1.0,
            g1: gamma_over_beta / dt,
            g2: 1.0 - gamma_over_beta,
            g3: dt * (1.0 - 0.5 * gamma_over_beta),
        }
    }

    /// The velocity and acceleration after an increment `d` from the
    /// velocity `v0` and acceleration `a0`. Per DOF of a grain's state or
    /// of its images, and for a rigid body (the platen).
    #[inline(always)]
    pub fn rates(&self, d: f64, v0: f64, a0: f64) -> (f64, f64) {
        (
            self.g1 * d + self.g2 * v0 + self.g3 * a0,
            self.a1 * d - self.a2 * v0 - self.a3 * a0,
        )
    }

    /// The effective stiffness of a body of mass `m` under a dashpot `c`
    /// over the step: `a1 m + g1 c` (`4 m / dt^2 + 2 c / dt` at average
    /// acceleration, to the last bit). Per unit of a grain's `M` with
    /// `c = alpha` the mass coefficient of `K_eff`.
    #[inline]
    pub fn effective_mass(&self, m: f64, c: f64) -> f64 {
        self.inv_beta * m / (self.dt * self.dt) + self.gamma_over_beta * c / self.dt
    }

    /// The right-hand side of the step of a body of mass `m` under a
    /// dashpot `c` and the force `f`, from its velocity `v` and acceleration
    /// `a`: `f + m (a2 v + a3 a) - c (g2 v + g3 a)` (`f + m (4 v / dt + a) +
    /// c v` at average acceleration, to the last bit).
    #[inline]
    pub fn step_force(&self, f: f64, m: f64, c: f64, v: f64, a: f64) -> f64 {
        f + m * (self.a2 * v + self.a3 * a) - c * (self.g2 * v + self.g3 * a)
    }

    /// Whether the velocity update depends on the acceleration (`g3 != 0`;
    /// not for average acceleration): then a state's images carry `K a`.
    pub fn uses_acceleration(&self) -> bool {
        self.g3 != 0.0
    }

    /// The coefficients of `v_n` and `a_n` in what the step's equation of
    /// motion leaves on its right-hand side: `M (a2 v_n + a3 a_n) - C (g2
    /// v_n + g3 a_n)`, with `(K_eff = K + g1 C + a1 M) d = F - K u_n + ...`.
    /// `(a2, a3, g2, g3)`.
    pub fn history(&self) -> (f64, f64, f64, f64) {
        (self.a2, self.a3, self.g2, self.g3)
    }
}

/// A Newmark scheme's coefficients as the right-hand side and the image
/// recursions use them: the right-hand side is `f - K (u + beta (g2 v +
/// g3 a)) + M (cv v + ca a)` with `cv = a2 - alpha g2`, `ca = a3 - alpha
/// g3` (Rayleigh `C = alpha M + beta K`); at average acceleration `f - K
/// (u - beta v) + M ((4/dt + alpha) v + a)`, to the last bit.
struct Coefficients {
    c_k: f64,
    inv_c_m: f64,
    rule: NewmarkRule,
    beta: f64,
    g2: f64,
    g3: f64,
    cv: f64,
    ca: f64,
}

impl Coefficients {
    fn of(factor: &StepFactor) -> Self {
        let (Scheme::Newmark { damping: d, .. }, Some(rule)) = (factor.scheme, factor.scheme.newmark_rule()) else {
            panic!("state images are for the Newmark scheme");
        };
        let (a2, a3, g2, g3) = rule.history();
        Coefficients {
            c_k: factor.c_k,
            inv_c_m: 1.0 / factor.c_m,
            rule,
            beta: d.beta_s,
            g2,
            g3,
            cv: a2 - d.alpha_per_s * g2,
            ca: a3 - d.alpha_per_s * g3,
        }
    }

    /// The displacement-like vector `u + beta (g2 v + g3 a)` whose `K`
    /// image, and the velocity-like `cv v + ca a` whose `M` image, make the
    /// right-hand side.
    #[inline]
    fn combinations(&self, u: f64, v: f64, a: f64) -> (f64, f64) {
        (u + self.beta * (self.g2 * v + self.g3 * a), self.cv * v + self.ca * a)
    }

    /// One entry of the effective right-hand side from the images (`ka`
    /// 0 where the rule does not use the acceleration).
    #[inline(always)]
    fn rhs(&self, f: f64, ku: f64, kv: f64, ka: f64, mv: f64, ma: f64) -> f64 {
        f - (ku + self.beta * (self.g2 * kv + self.g3 * ka)) + (self.cv * mv + self.ca * ma)
    }
}

/// Steps one grain with a step factorisation (Newmark or quasi-static);
/// owns its scratch vectors, so a step allocates nothing.
pub struct GrainStepper<'a> {
    model: &'a GrainModel,
    factor: &'a StepFactor,
    rhs: Vec<f64>,
    tmp: Vec<f64>,
    tmp2: Vec<f64>,
    ws: SolveWorkspace,
}

impl<'a> GrainStepper<'a> {
    /// A stepper for `model` with `factor` (made from the same model).
    ///
    /// Panics if `factor` belongs to another model.
    pub fn new(model: &'a GrainModel, factor: &'a StepFactor) -> Self {
        assert_eq!(factor.key.model, model.key, "factorisation of another model");
        let n = model.n_dofs();
        GrainStepper {
            model,
            factor,
            rhs: vec![0.0; n],
            tmp: vec![0.0; n],
            tmp2: vec![0.0; n],
            ws: SolveWorkspace::new(&factor.cholesky, 1),
        }
    }

    /// The effective right-hand side of the increment equation for the
    /// external force `f_next` at the end of the step (see the module docs).
    pub fn effective_rhs(&mut self, state: &NewmarkState, f_next: &[f64]) -> &[f64] {
        self.effective_rhs_and_kinetic(state, f_next).0
    }

    /// The effective right-hand side (as [`GrainStepper::effective_rhs`])
    /// and the kinetic energy `v^T M v / 2` of `state` (J/m; 0 for the
    /// quasi-static scheme), from one pass over the grain's matrices.
    pub fn effective_rhs_and_kinetic(&mut self, state: &NewmarkState, f_next: &[f64]) -> (&[f64], f64) {
        self.rhs.copy_from_slice(f_next);
        let kinetic = match self.factor.scheme {
            Scheme::Newmark { .. } => {
                let c = Coefficients::of(self.factor);
                for ((((t, t2), u), v), a) in self
                    .tmp
                    .iter_mut()
                    .zip(self.tmp2.iter_mut())
                    .zip(&state.u)
                    .zip(&state.v)
                    .zip(&state.a)
                {
                    (*t, *t2) = c.combinations(*u, *v, *a);
                }
                self.model
                    .newmark_products(&self.tmp, &self.tmp2, &state.v, &mut self.rhs)
            }
            Scheme::QuasiStatic { .. } => {
                sparse::matvec_add(self.model.stiffness(), -1.0, &state.u, &mut self.rhs);
                0.0
            }
        };
        (&self.rhs, kinetic)
    }

    /// Newmark scheme: the effective right-hand side (as
    /// [`GrainStepper::effective_rhs`]) and the kinetic energy of a state
    /// with velocity `v` and images `img`, without a pass over the matrices.
    ///
    /// Panics for the quasi-static scheme.
    pub fn effective_rhs_from_images(&mut self, img: &StateImages, v: &[f64], f_next: &[f64]) -> (&[f64], f64) {
        let c = Coefficients::of(self.factor);
        let mut kinetic = 0.0;
        let with_ka = !img.ka.is_empty();
        for (i, r) in self.rhs.iter_mut().enumerate() {
            let ka = if with_ka { img.ka[i] } else { 0.0 };
            *r = c.rhs(f_next[i], img.ku[i], img.kv[i], ka, img.mv[i], img.ma[i]);
            kinetic += v[i] * img.mv[i];
        }
        (&self.rhs, 0.5 * kinetic)
    }

    /// Newmark scheme: completes a step with the increment `du` that solves
    /// `K_eff du = r`, advancing the images `img` of `state` with it (one
    /// product with `K`; see [`StateImages`]), in one element-wise pass
    /// (at the widest vector width the CPU has) that leaves in `r` the
    /// next step's effective right-hand side under the force `f_next`
    /// (`None`: no force, the same numbers as a zero force's without
    /// reading one); returns the new state's kinetic energy (J/m).
    ///
    /// Panics for the quasi-static scheme.
    pub fn advance_with_images(
        &mut self,
        state: &mut NewmarkState,
        img: &mut StateImages,
        du: &[f64],
        r: &mut [f64],
        f_next: Option<&[f64]>,
    ) -> f64 {
        self.advance_with_images_at(super::simd::Width::widest(), state, img, du, r, f_next)
    }

    /// [`GrainStepper::advance_with_images`] with its element-wise pass
    /// compiled for `width`, which the CPU must have (the same bits at
    /// every width: no fused multiply-add, and the kinetic energy summed
    /// apart, in DOF order, as the one pass did before; a sum in the pass
    /// kept it scalar). For benchmarks and tests: the step loop takes the
    /// widest.
    pub fn advance_with_images_at(
        &mut self,
        width: super::simd::Width,
        state: &mut NewmarkState,
        img: &mut StateImages,
        du: &[f64],
        r: &mut [f64],
        f_next: Option<&[f64]>,
    ) -> f64 {
        let c = Coefficients::of(self.factor);
        let kdu = &mut self.tmp;
        self.model.stiffness_product(du, kdu);
        let kdu: &[f64] = kdu;
        let with_ka = !img.ka.is_empty();
        super::simd::run(
            width,
            #[inline(always)]
            || match (with_ka, f_next) {
                (false, None) => advance_pass::<false>(&c, state, img, du, kdu, r, |_| 0.0),
                (true, None) => advance_pass::<true>(&c, state, img, du, kdu, r, |_| 0.0),
                (false, Some(f)) => {
                    let f = &f[..du.len()];
                    advance_pass::<false>(&c, state, img, du, kdu, r, |i| f[i])
                }
                (true, Some(f)) => {
                    let f = &f[..du.len()];
                    advance_pass::<true>(&c, state, img, du, kdu, r, |i| f[i])
                }
            },
        );
        let kinetic = state.v.iter().zip(&img.mv).fold(0.0, |k, (v, mv)| k + v * mv);
        0.5 * kinetic
    }

    /// Completes a step with the displacement increment `du`.
    pub fn advance(&self, state: &mut NewmarkState, du: &[f64]) {
        let NewmarkState { u, v, a } = state;
        match self.factor.scheme {
            Scheme::Newmark { .. } => {
                let rule = self.factor.scheme.newmark_rule().expect("a Newmark scheme");
                for (((d, u), v), a) in du.iter().zip(u.iter_mut()).zip(v.iter_mut()).zip(a.iter_mut()) {
                    *u += d;
                    (*v, *a) = rule.rates(*d, *v, *a);
                }
            }
            Scheme::QuasiStatic { .. } => {
                for (u, d) in u.iter_mut().zip(du) {
                    *u += d;
                }
            }
        }
    }

    /// One linear step under the external force `f_next` (at the step's end).
    pub fn step(&mut self, state: &mut NewmarkState, f_next: &[f64]) {
        self.effective_rhs(state, f_next);
        let mut du = std::mem::take(&mut self.rhs);
        self.factor.cholesky.solve_in_place(&mut du, &mut self.ws);
        self.advance(state, &du);
        self.rhs = du;
    }

    /// Total mechanical energy `v^T M v / 2 + u^T K u / 2` (J per metre of depth).
    pub fn energy(&self, state: &NewmarkState) -> f64 {
        self.model.kinetic_energy(&state.v) + self.model.strain_energy(&state.u)
    }
}

/// The element-wise pass of [`GrainStepper::advance_with_images`]: the
/// state and its images advanced by the increment `du` (`kdu = K du`), and
/// `r` (the step's right-hand side, `K_eff du`) made the next step's under
/// the force `f(i)`. `KA`: the rule uses the acceleration (the images
/// carry `K a`).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn advance_pass<const KA: bool>(
    c: &Coefficients,
    state: &mut NewmarkState,
    img: &mut StateImages,
    du: &[f64],
    kdu: &[f64],
    r: &mut [f64],
    f: impl Fn(usize) -> f64,
) {
    let n = du.len();
    let NewmarkState { u, v, a } = state;
    let (u, v, a, kdu, r) = (&mut u[..n], &mut v[..n], &mut a[..n], &kdu[..n], &mut r[..n]);
    let (ku, kv, mv, ma) = (&mut img.ku[..n], &mut img.kv[..n], &mut img.mv[..n], &mut img.ma[..n]);
    let ka: &mut [f64] = if KA { &mut img.ka[..n] } else { &mut [] };
    let rule = &c.rule;
    for i in 0..n {
        let (d, kd) = (du[i], kdu[i]);
        let md = (r[i] - c.c_k * kd) * c.inv_c_m;
        u[i] += d;
        (v[i], a[i]) = rule.rates(d, v[i], a[i]);
        ku[i] += kd;
        let kai = if KA {
            let (kvi, kai) = rule.rates(kd, kv[i], ka[i]);
            (kv[i], ka[i]) = (kvi, kai);
            kai
        } else {
            kv[i] = rule.rates(kd, kv[i], 0.0).0;
            0.0
        };
        (mv[i], ma[i]) = rule.rates(md, mv[i], ma[i]);
        r[i] = c.rhs(f(i), ku[i], kv[i], kai, mv[i], ma[i]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The advance's element-wise pass gives the same bits at every vector
    /// width this CPU has, with and without the acceleration's image and a
    /// next force, and the same kinetic energy.
    #[test]
    fn the_advance_gives_the_same_bits_at_every_width() {
        use super::super::simd::Width;
        use super::super::{Damping, ElementOrder, Material};
        let shape = crate::geometry::GrainShape::with_default_radius(crate::geometry::Design::DONUT);
        let mesh = crate::mesh::GrainMesh::reference(&shape, &crate::mesh::MeshParams::with_size(1e-3)).unwrap();
        let model = GrainModel::new(&mesh, ElementOrder::Linear, &Material::default()).unwrap();
        let n = model.n_dofs();
        let mut seed = 7u64;
        let mut next = move || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((seed >> 11) as f64) / ((1u64 << 53) as f64) - 0.5
        };
        let mut field = |scale: f64| (0..n).map(|_| scale * next()).collect::<Vec<f64>>();
        let state = NewmarkState {
            u: field(1e-6),
            v: field(1e-3),
            a: field(1.0),
        };
        let (du, r0, f) = (field(1e-8), field(1e-2), field(1e-1));
        for gamma_n in [0.5, 0.6] {
            let scheme = Scheme::Newmark {
                dt_s: 4e-5,
                damping: Damping::default(),
                gamma_n,
            };
            let factor = model.step_factor(scheme).unwrap();
            let rule = scheme.newmark_rule().unwrap();
            assert_eq!(rule.uses_acceleration(), gamma_n != 0.5);
            let mut stepper = GrainStepper::new(&model, &factor);
            for f_next in [None, Some(f.as_slice())] {
                let run = |stepper: &mut GrainStepper, width: Width| {
                    let (mut st, mut img, mut r) = (state.clone(), StateImages::of(&model, &state, &rule), r0.clone());
                    let kinetic = stepper.advance_with_images_at(width, &mut st, &mut img, &du, &mut r, f_next);
                    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<u64>>();
                    let mut all = vec![kinetic.to_bits()];
                    for v in [&st.u, &st.v, &st.a, &img.ku, &img.kv, &img.ka, &img.mv, &img.ma, &r] {
                        all.extend(bits(v));
                    }
                    all
                };
                let portable = run(&mut stepper, Width::Portable);
                for width in [Width::Avx2, Width::Avx512].into_iter().filter(|w| w.available()) {
                    assert!(
                        run(&mut stepper, width) == portable,
                        "{width:?} against portable (gamma_N {gamma_n}, force {})",
                        f_next.is_some()
                    );
                }
            }
        }
    }

    /// At `gamma_N = 1/2` the rule is average acceleration to the last bit
    /// (the shear's steps, and every run of model version 18 and before):
    /// the same coefficients, and the same rates for awkward values.
    #[test]
    fn the_rule_at_one_half_is_average_acceleration_bit_for_bit() {
        for dt in [4e-5, 8e-5, 1.0 / 3.0 * 1e-4, 2.5e-5, 1e-3] {
            let r = NewmarkRule::new(dt, 0.5);
            assert_eq!(r.history(), (4.0 / dt, 1.0, -1.0, 0.0), "dt {dt}");
            assert!(!r.uses_acceleration());
            for (d, v, a) in [(1.234e-7, -3.1e-3, 7.7), (-5.5e-9, 2.0e-4, -1.3e2), (0.0, 1.0, -1.0)] {
                let average = (2.0 / dt * d - v, 4.0 / (dt * dt) * d - 4.0 / dt * v - a);
                let (rv, ra) = r.rates(d, v, a);
                assert_eq!(
                    (rv.to_bits(), ra.to_bits()),
                    (average.0.to_bits(), average.1.to_bits()),
                    "dt {dt}"
                );
            }
        }
    }

    /// The incremental coefficients are Newmark's update written out: from
    /// `u_(n+1) = u_n + dt v_n + dt^2 ((1/2 - beta) a_n + beta a_(n+1))` and
    /// `v_(n+1) = v_n + dt ((1 - gamma) a_n + gamma a_(n+1))`.
    #[test]
    fn the_rates_are_newmarks_update() {
        let (dt, d, v, a) = (1.6e-4, 3.0e-7, -2.0e-3, 5.0);
        for gamma in [0.5, 0.6, 0.75, 1.0] {
            let beta = 0.25 * (gamma + 0.5) * (gamma + 0.5);
            let a_next = (d - dt * v - dt * dt * (0.5 - beta) * a) / (beta * dt * dt);
            let v_next = v + dt * ((1.0 - gamma) * a + gamma * a_next);
            let (rv, ra) = NewmarkRule::new(dt, gamma).rates(d, v, a);
            assert!(
                (ra - a_next).abs() <= 1e-12 * a_next.abs(),
                "gamma {gamma}: a {ra} vs {a_next}"
            );
            assert!(
                (rv - v_next).abs() <= 1e-12 * v_next.abs(),
                "gamma {gamma}: v {rv} vs {v_next}"
            );
            assert_eq!(NewmarkRule::new(dt, gamma).uses_acceleration(), gamma != 0.5);
        }
    }
}
