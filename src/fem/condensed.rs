//! A grain condensed onto its outer boundary: the dense boundary compliance
//! `S = B K_eff^-1 B^T` (B selects the outer-boundary DOFs), computed once per
//! design and scheme. Contact only ever touches those DOFs, so the contact
//! problem of a whole packing can be solved in that small space and the
//! interior recovered once per step.

use super::model::StepFactor;
use super::sparse::{Reach, SolveWorkspace};

/// Columns solved at once while building `S`.
const CHUNK: usize = 32;

/// The boundary compliance of one grain (m per N, per metre of depth).
#[derive(Debug, Clone)]
pub struct BoundaryCompliance {
    /// The condensed DOFs (global DOF indices of the grain), in order.
    pub dofs: Vec<usize>,
    /// `S`, row-major, `dofs.len()` squared; symmetric positive definite.
    pub s: Vec<f64>,
    /// What of the factor a load on these DOFs reaches in the forward
    /// solve (the contact forces' solves visit it alone).
    pub reach: Reach,
}

impl BoundaryCompliance {
    /// `S = B K_eff^-1 B^T` for the DOFs `dofs` with the factorisation `factor`.
    pub fn new(factor: &StepFactor, dofs: Vec<usize>) -> Self {
        let n = factor.cholesky.n();
        let nb = dofs.len();
        let mut s = vec![0.0; nb * nb];
        let mut ws = SolveWorkspace::new(&factor.cholesky, CHUNK);
        let mut x = vec![0.0; n * CHUNK];
        for start in (0..nb).step_by(CHUNK) {
            let k = CHUNK.min(nb - start);
            x[..n * k].fill(0.0);
            for j in 0..k {
                x[j * n + dofs[start + j]] = 1.0;
            }
            factor.cholesky.solve_many_in_place(&mut x[..n * k], k, &mut ws);
            for j in 0..k {
                for (i, &d) in dofs.iter().enumerate() {
                    s[i * nb + start + j] = x[j * n + d];
                }
            }
        }
        // Symmetrise away round-off.
        for i in 0..nb {
            for j in 0..i {
                let m = 0.5 * (s[i * nb + j] + s[j * nb + i]);
                s[i * nb + j] = m;
                s[j * nb + i] = m;
            }
        }
        let reach = factor.cholesky.reach(&dofs);
        BoundaryCompliance { dofs, s, reach }
    }

    /// Number of condensed DOFs.
    pub fn len(&self) -> usize {
        self.dofs.len()
    }

    /// Whether there are no condensed DOFs.
    pub fn is_empty(&self) -> bool {
        self.dofs.is_empty()
    }

    /// `y_i += (S x)_i` for the condensed DOFs `i` in the ranges `runs`
    /// alone, visiting only the non-zero entries of `x` (contact forces live
    /// on a few nodes): each costs a few contiguous pieces of one row of
    /// `S`, which is symmetric. The non-zero entries go four at a time
    /// through each piece (one load and store of `y` per four rows of `S`),
    /// each `y_i` summed in the order of a one-at-a-time pass (the same
    /// rounding).
    pub fn apply_sparse_runs_add(&self, x: &[f64], runs: &[std::ops::Range<usize>], y: &mut [f64]) {
        let nb = self.dofs.len();
        let row = |j: usize| &self.s[j * nb..(j + 1) * nb];
        let mut group = [0usize; 4];
        let mut k = 0;
        // The non-zeros' indices in order, eight entries of `x` tested at a
        // time (a grain's boundary holds some 500, its contacts' forces a
        // few tens).
        let nonzero = x[..nb.min(x.len())]
            .chunks(8)
            .enumerate()
            .filter(|(_, c)| c.iter().fold(false, |nz, &v| nz | (v != 0.0)))
            .flat_map(|(c, chunk)| {
                (chunk.iter().enumerate()).filter_map(move |(i, &v)| (v != 0.0).then_some(8 * c + i))
            });
        for j in nonzero {
            group[k] = j;
            k += 1;
            if k < 4 {
                continue;
            }
            k = 0;
            let [j0, j1, j2, j3] = group;
            let (x0, x1, x2, x3) = (x[j0], x[j1], x[j2], x[j3]);
            let (s0, s1, s2, s3) = (row(j0), row(j1), row(j2), row(j3));
            for r in runs {
                let r = r.clone();
                let (s0, s1, s2, s3) = (&s0[r.clone()], &s1[r.clone()], &s2[r.clone()], &s3[r.clone()]);
                for (i, yi) in y[r].iter_mut().enumerate() {
                    *yi = *yi + s0[i] * x0 + s1[i] * x1 + s2[i] * x2 + s3[i] * x3;
                }
            }
        }
        for &j in &group[..k] {
            let (xj, sj) = (x[j], row(j));
            for r in runs {
                for (yi, sij) in y[r.clone()].iter_mut().zip(&sj[r.clone()]) {
                    *yi += sij * xj;
                }
            }
        }
    }

    /// `y += S x` over every condensed DOF, for a sparse `x`.
    pub fn apply_sparse_add(&self, x: &[f64], y: &mut [f64]) {
        self.apply_sparse_runs_add(x, std::slice::from_ref(&(0..self.dofs.len())), y);
    }
}

/// The three rigid-body modes of a grain (translations `x`, `y` and the
/// infinitesimal rotation `(-y, x)` about the grain's origin), which the
/// stiffness `K` maps to zero exactly.
///
/// For the quasi-static matrix `A0 = K + c0 M`, `A0 Phi = c0 M Phi`, so the
/// matrix that regularises the rigid modes with `c` instead of `c0`,
/// `A = K + c0 M (I - P) + c M P` (`P = Phi m^-1 Phi^T M`, `m = Phi^T M Phi`,
/// the M-orthogonal projector onto the rigid modes), has the exact inverse
/// `A^-1 = A0^-1 + (1/c - 1/c0) Phi m^-1 Phi^T`: a rank-3 update of the one
/// factorisation, and of the boundary compliance `S`. The quasi-static
/// proximal iteration uses it to lower the rigid modes' regularisation, the
/// slow part of its convergence, without refactorising anything.
#[derive(Debug, Clone)]
pub struct RigidModes {
    /// `Phi` at every DOF (rows of the `n x 3` matrix).
    pub phi: Vec<[f64; 3]>,
    /// `M Phi` at every DOF.
    pub m_phi: Vec<[f64; 3]>,
    /// `m = Phi^T M Phi` (mass, mass, polar moment of inertia, and their
    /// couplings when the centre of mass is off the origin).
    pub m: [[f64; 3]; 3],
    /// `m^-1`.
    pub m_inv: [[f64; 3]; 3],
    /// `Phi` at the condensed DOFs, in the order of [`BoundaryCompliance::dofs`].
    pub phi_b: Vec<[f64; 3]>,
}

impl RigidModes {
    /// The rigid modes of `model`, restricted to the condensed DOFs `dofs`.
    pub fn new(model: &super::model::GrainModel, dofs: &[usize]) -> crate::error::Result<Self> {
        let n = model.n_dofs();
        let mut phi = vec![[0.0; 3]; n];
        for (i, p) in model.space.nodes.iter().enumerate() {
            phi[2 * i] = [1.0, 0.0, -p[1]];
            phi[2 * i + 1] = [0.0, 1.0, p[0]];
        }
        let mut m_phi = vec![[0.0; 3]; n];
        let mut col = vec![0.0; n];
        let mut out = vec![0.0; n];
        for k in 0..3 {
            col.iter_mut().zip(&phi).for_each(|(c, p)| *c = p[k]);
            super::sparse::matvec(model.mass(), &col, &mut out);
            m_phi.iter_mut().zip(&out).for_each(|(m, o)| m[k] = *o);
        }
        let mut m = nalgebra::Matrix3::<f64>::zeros();
        for (p, mp) in phi.iter().zip(&m_phi) {
            for a in 0..3 {
                for b in 0..3 {
                    m[(a, b)] += p[a] * mp[b];
                }
            }
        }
        let m = 0.5 * (m + m.transpose());
        let inv = m.try_inverse().ok_or_else(|| {
            crate::error::Error::Numerical(format!("the grain's rigid-mode mass matrix is singular: {m}"))
        })?;
        let m_inv = [0, 1, 2].map(|a| [0, 1, 2].map(|b| inv[(a, b)]));
        let m = [0, 1, 2].map(|a| [0, 1, 2].map(|b| m[(a, b)]));
        let phi_b = dofs.iter().map(|&d| phi[d]).collect();
        Ok(RigidModes {
            phi,
            m_phi,
            m,
            m_inv,
            phi_b,
        })
    }

    /// `m^-1 Phi_b^T x` for a vector `x` over the condensed DOFs: the rigid
    /// coordinates of the response to the load `x`, per unit `1/c`.
    pub fn boundary_coordinates(&self, x: &[f64]) -> [f64; 3] {
        let mut p = [0.0; 3];
        for (xi, ph) in x.iter().zip(&self.phi_b) {
            if *xi != 0.0 {
                for k in 0..3 {
                    p[k] += ph[k] * xi;
                }
            }
        }
        self.times_m_inv(p)
    }

    /// `Phi^T x` for a vector `x` over every DOF (of a load, the rigid
    /// modes' parts of it; `m^-1 Phi^T M du` are the rigid coordinates of `du`).
    pub fn phi_t(&self, x: &[f64]) -> [f64; 3] {
        let mut p = [0.0; 3];
        for (xi, ph) in x.iter().zip(&self.phi) {
            for k in 0..3 {
                p[k] += ph[k] * xi;
            }
        }
        p
    }

    /// `m^-1 p`.
    pub fn times_m_inv(&self, p: [f64; 3]) -> [f64; 3] {
        [0, 1, 2].map(|a| (0..3).map(|b| self.m_inv[a][b] * p[b]).sum())
    }

    /// `y += alpha Phi_b m^-1 Phi_b^T x` over the condensed DOFs.
    pub fn add_boundary(&self, alpha: f64, x: &[f64], y: &mut [f64]) {
        self.add_boundary_runs(alpha, x, std::slice::from_ref(&(0..self.phi_b.len())), y);
    }

    /// `y_i += alpha (Phi_b m^-1 Phi_b^T x)_i` for the condensed DOFs `i` in the ranges `runs`.
    pub fn add_boundary_runs(&self, alpha: f64, x: &[f64], runs: &[std::ops::Range<usize>], y: &mut [f64]) {
        let q = self.boundary_coordinates(x);
        for i in runs.iter().flat_map(|r| r.clone()) {
            let ph = self.phi_b[i];
            y[i] += alpha * (ph[0] * q[0] + ph[1] * q[1] + ph[2] * q[2]);
        }
    }

    /// `du += Phi q` over every DOF.
    pub fn add_full(&self, q: [f64; 3], du: &mut [f64]) {
        for (d, ph) in du.iter_mut().zip(&self.phi) {
            *d += ph[0] * q[0] + ph[1] * q[1] + ph[2] * q[2];
        }
    }

    /// The regularisation force of a quasi-static solve,
    /// `c0 M (I - P) du + c M P du`, from `mdu = M du`, in place; returns
    /// its largest nodal value, its moment about the origin,
    /// `c (Phi^T M du)_rotation`, and the rigid coordinates `q` of `du`
    /// (`P du = Phi q`, `q = m^-1 Phi^T M du`).
    pub fn regularisation_force(&self, c0: f64, c: f64, mdu: &mut [f64]) -> (f64, f64, [f64; 3]) {
        let p = self.phi_t(mdu);
        let q = self.times_m_inv(p);
        let mut max = 0.0f64;
        for (m, mp) in mdu.iter_mut().zip(&self.m_phi) {
            *m = c0 * *m - (c0 - c) * (mp[0] * q[0] + mp[1] * q[1] + mp[2] * q[2]);
            max = max.max(m.abs());
        }
        (max, c * p[2], q)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The product over runs of rows, its non-zero entries taken four at a
    /// time, equals bit for bit the one-at-a-time sum in the order of the
    /// entries, rows outside the runs untouched, for every remainder of
    /// the groups of four.
    #[test]
    fn the_sparse_run_product_sums_as_one_entry_at_a_time() {
        let nb = 24;
        let mut state = 7u64;
        let mut next = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 11) as f64) / ((1u64 << 53) as f64) - 0.5
        };
        let mut s = vec![0.0; nb * nb];
        for i in 0..nb {
            for j in 0..=i {
                let v = next();
                s[i * nb + j] = v;
                s[j * nb + i] = v;
            }
        }
        let cmp = BoundaryCompliance {
            dofs: (0..nb).collect(),
            s,
            reach: Reach::default(),
        };
        let runs = [1..4, 7..12, 20..24];
        for k in 0..=9 {
            let mut x = vec![0.0; nb];
            for e in 0..k {
                x[(5 * e + 2) % nb] = next();
            }
            let mut y = vec![0.25; nb];
            cmp.apply_sparse_runs_add(&x, &runs, &mut y);
            let mut want = vec![0.25; nb];
            for (j, &xj) in x.iter().enumerate().filter(|(_, v)| **v != 0.0) {
                for i in runs.iter().flat_map(|r| r.clone()) {
                    want[i] += cmp.s[j * nb + i] * xj;
                }
            }
            assert_eq!(y, want, "{k} non-zero entries");
        }
    }
}
