//! A grain condensed onto its outer boundary: the dense boundary compliance
//! `S = B K_eff^-1 B^T` (B selects the outer-boundary DOFs), computed once per
//! design and scheme. Contact only ever touches those DOFs, so the contact
//! problem of a whole packing can be solved in that small space and the
//! interior recovered once per step.

use super::model::StepFactor;
use super::sparse::SolveWorkspace;

/// Columns solved at once while building `S`.
const CHUNK: usize = 32;

/// The boundary compliance of one grain (m per N, per metre of depth).
#[derive(Debug, Clone)]
pub struct BoundaryCompliance {
    /// The condensed DOFs (global DOF indices of the grain), in order.
    pub dofs: Vec<usize>,
    /// `S`, row-major, `dofs.len()` squared; symmetric positive definite.
    pub s: Vec<f64>,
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
        BoundaryCompliance { dofs, s }
    }

    /// Number of condensed DOFs.
    pub fn len(&self) -> usize {
        self.dofs.len()
    }

    /// Whether there are no condensed DOFs.
    pub fn is_empty(&self) -> bool {
        self.dofs.is_empty()
    }

    /// `y += S x` for vectors over the condensed DOFs, visiting only the
    /// non-zero entries of `x` (contact forces live on a few nodes): each
    /// costs one row of `S`, which is symmetric.
    pub fn apply_sparse_add(&self, x: &[f64], y: &mut [f64]) {
        let nb = self.dofs.len();
        for (j, &xj) in x.iter().enumerate().take(nb) {
            if xj != 0.0 {
                for (yi, sij) in y.iter_mut().zip(&self.s[j * nb..(j + 1) * nb]) {
                    *yi += sij * xj;
                }
            }
        }
    }
}
