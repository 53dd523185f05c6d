//! The grain finite-element model: linear elasticity on linear or quadratic
//! triangles, the stiffness `K`, consistent mass `M` and Rayleigh damping
//! `C = alpha M + beta K` of one grain, their sparse Cholesky factorisations
//! (kept as values a cache can hold), the Newmark average-acceleration
//! integrator and a quasi-static solver. Knows nothing of contact or jobs.
//!
//! Every grain of a design shares one model in the reference orientation:
//! a grain of orientation `theta` has `K_theta = Q K Q^T` with `Q` the
//! block-diagonal rotation by `theta` (node by node), and the consistent mass
//! is invariant. So a grain works in its own (reference) frame; forces and
//! displacements cross between frames with [`to_local`] and [`to_global`].

pub mod condensed;
pub mod element;
pub mod material;
pub mod model;
pub mod modes;
pub mod newmark;
pub mod quadrature;
pub mod simd;
pub mod space;
pub mod sparse;
pub mod statics;

pub use material::{Material, Plane};
pub use model::{
    Boundary, Damping, FactorKey, GrainModel, MassTreatment, ModelKey, Scheme, StepFactor, AVERAGE_ACCELERATION,
};
pub use newmark::{GrainStepper, NewmarkRule, NewmarkState, StateImages};
pub use space::{ElementOrder, FeSpace};
pub use statics::StaticSolver;

/// Rotates a vector of interleaved nodal `(x, y)` values from the global
/// frame into the frame of a grain of orientation `theta`: `local = Q^T global`.
pub fn to_local(theta: f64, global: &[f64], local: &mut [f64]) {
    rotate_pairs(-theta, global, local);
}

/// Rotates from a grain's frame (orientation `theta`) to the global one:
/// `global = Q local`.
pub fn to_global(theta: f64, local: &[f64], global: &mut [f64]) {
    rotate_pairs(theta, local, global);
}

/// Turns every interleaved nodal `(x, y)` pair of `w` in place by the
/// angle whose `(sin, cos)` is `sc`.
pub fn turn_pairs(sc: (f64, f64), w: &mut [f64]) {
    for p in w.chunks_exact_mut(2) {
        let r = crate::geometry::rotate_sc([p[0], p[1]], sc);
        (p[0], p[1]) = (r[0], r[1]);
    }
}

fn rotate_pairs(angle: f64, from: &[f64], to: &mut [f64]) {
    let (s, c) = angle.sin_cos();
    for (f, t) in from.chunks_exact(2).zip(to.chunks_exact_mut(2)) {
        let (x, y) = (f[0], f[1]);
        t[0] = c * x - s * y;
        t[1] = s * x + c * y;
    }
}
