//! Newmark average acceleration (`gamma_N = 1/2`, `beta_N = 1/4`: implicit,
//! unconditionally stable, no numerical damping) for one grain,
//! `M a + C v + K u = F`, in incremental form:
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
}

impl StateImages {
    /// The images of `state`, by four products.
    pub fn of(model: &GrainModel, state: &NewmarkState) -> Self {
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
        }
    }
}

/// The velocity and acceleration after an increment `d` over a step
/// `dt_s` from the velocity `v0` and acceleration `a0`, by average
/// acceleration: `(2 d / dt - v0, 4 d / dt^2 - 4 v0 / dt - a0)`. Per DOF
/// of a grain's state or of its images, and for a rigid body (the platen).
#[inline]
pub fn rates(dt_s: f64, d: f64, v0: f64, a0: f64) -> (f64, f64) {
    (2.0 / dt_s * d - v0, 4.0 / (dt_s * dt_s) * d - 4.0 / dt_s * v0 - a0)
}

/// The Newmark scheme's coefficients as the image recursions use them.
struct Coefficients {
    c_k: f64,
    inv_c_m: f64,
    dt: f64,
    beta: f64,
    cv: f64,
}

impl Coefficients {
    fn of(factor: &StepFactor) -> Self {
        let Scheme::Newmark { dt_s: dt, damping: d } = factor.scheme else {
            panic!("state images are for the Newmark scheme");
        };
        Coefficients {
            c_k: factor.c_k,
            inv_c_m: 1.0 / factor.c_m,
            dt,
            beta: d.beta_s,
            cv: 4.0 / dt + d.alpha_per_s,
        }
    }

    /// One entry of the effective right-hand side,
    /// `f - K (u - beta v) + M ((4/dt + alpha) v + a)`, from the images.
    #[inline]
    fn rhs(&self, f: f64, ku: f64, kv: f64, mv: f64, ma: f64) -> f64 {
        f - (ku - self.beta * kv) + (self.cv * mv + ma)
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
            Scheme::Newmark { dt_s: dt, damping: d } => {
                let cv = 4.0 / dt + d.alpha_per_s;
                for ((((t, t2), u), v), a) in self
                    .tmp
                    .iter_mut()
                    .zip(self.tmp2.iter_mut())
                    .zip(&state.u)
                    .zip(&state.v)
                    .zip(&state.a)
                {
                    *t = u - d.beta_s * v;
                    *t2 = cv * v + a;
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
        for (i, r) in self.rhs.iter_mut().enumerate() {
            *r = c.rhs(f_next[i], img.ku[i], img.kv[i], img.mv[i], img.ma[i]);
            kinetic += v[i] * img.mv[i];
        }
        (&self.rhs, 0.5 * kinetic)
    }

    /// Newmark scheme: completes a step with the increment `du` that solves
    /// `K_eff du = r`, advancing the images `img` of `state` with it (one
    /// product with `K`; see [`StateImages`]), in one pass that leaves in
    /// `r` the next step's effective right-hand side under the force
    /// `f_next`; returns the new state's kinetic energy (J/m).
    ///
    /// Panics for the quasi-static scheme.
    pub fn advance_with_images(
        &mut self,
        state: &mut NewmarkState,
        img: &mut StateImages,
        du: &[f64],
        r: &mut [f64],
        f_next: &[f64],
    ) -> f64 {
        let c = Coefficients::of(self.factor);
        let kdu = &mut self.tmp;
        self.model.stiffness_product(du, kdu);
        let NewmarkState { u, v, a } = state;
        let mut kinetic = 0.0;
        for i in 0..du.len() {
            let (d, kd) = (du[i], kdu[i]);
            let md = (r[i] - c.c_k * kd) * c.inv_c_m;
            u[i] += d;
            (v[i], a[i]) = rates(c.dt, d, v[i], a[i]);
            img.ku[i] += kd;
            img.kv[i] = rates(c.dt, kd, img.kv[i], 0.0).0;
            (img.mv[i], img.ma[i]) = rates(c.dt, md, img.mv[i], img.ma[i]);
            r[i] = c.rhs(f_next[i], img.ku[i], img.kv[i], img.mv[i], img.ma[i]);
            kinetic += v[i] * img.mv[i];
        }
        0.5 * kinetic
    }

    /// Completes a step with the displacement increment `du`.
    pub fn advance(&self, state: &mut NewmarkState, du: &[f64]) {
        let NewmarkState { u, v, a } = state;
        match self.factor.scheme {
            Scheme::Newmark { dt_s: dt, .. } => {
                for (((d, u), v), a) in du.iter().zip(u.iter_mut()).zip(v.iter_mut()).zip(a.iter_mut()) {
                    *u += d;
                    (*v, *a) = rates(dt, *d, *v, *a);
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
