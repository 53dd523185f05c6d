//! Quasi-static solves `K u = F` with prescribed displacements on a set of
//! DOFs (eliminated): the free block `K_ff` is factorised once and serves
//! every load increment.

use faer::sparse::Triplet;

use super::model::GrainModel;
use super::sparse::{self, Cholesky, SolveWorkspace};
use crate::error::{Error, Result};

/// A factorised `K_ff` for a fixed set of prescribed DOFs.
pub struct StaticSolver<'a> {
    model: &'a GrainModel,
    /// For each DOF, its index among the free DOFs, or `usize::MAX` if prescribed.
    free_index: Vec<usize>,
    prescribed: Vec<usize>,
    cholesky: Cholesky,
}

impl<'a> StaticSolver<'a> {
    /// Factorises `K_ff` of `model` with the DOFs `prescribed` eliminated.
    /// Errors if `K_ff` is singular (the prescribed DOFs do not remove the
    /// rigid-body modes).
    pub fn new(model: &'a GrainModel, prescribed: &[usize]) -> Result<Self> {
        let n = model.n_dofs();
        let mut free_index = vec![0usize; n];
        for &d in prescribed {
            if d >= n {
                return Err(Error::invalid("prescribed DOF", d, format!("a DOF index below {n}")));
            }
            free_index[d] = usize::MAX;
        }
        let mut nf = 0;
        for fi in free_index.iter_mut() {
            if *fi != usize::MAX {
                *fi = nf;
                nf += 1;
            }
        }
        let k = model.stiffness();
        let sym = k.symbolic();
        let (cp, ri, v) = (sym.col_ptr(), sym.row_idx(), k.val());
        let mut t = Vec::with_capacity(v.len() / 2);
        for j in 0..n {
            if free_index[j] == usize::MAX {
                continue;
            }
            for p in cp[j]..cp[j + 1] {
                let i = ri[p];
                if i >= j && free_index[i] != usize::MAX {
                    t.push(Triplet::new(free_index[i], free_index[j], v[p]));
                }
            }
        }
        let kff = sparse::from_triplets(nf, &t)?;
        let symbolic = sparse::analyse(&kff)?;
        let cholesky = Cholesky::factorize(symbolic, &kff)
            .map_err(|e| Error::Numerical(format!("{e}: do the prescribed DOFs remove every rigid-body mode?")))?;
        Ok(StaticSolver {
            model,
            free_index,
            prescribed: prescribed.to_vec(),
            cholesky,
        })
    }

    /// Solves `K u = f` with `u[prescribed[k]] = values[k]`; returns the full `u`.
    pub fn solve(&self, f: &[f64], values: &[f64], ws: &mut SolveWorkspace) -> Vec<f64> {
        let n = self.model.n_dofs();
        assert_eq!(values.len(), self.prescribed.len());
        let mut u = vec![0.0; n];
        for (&d, &x) in self.prescribed.iter().zip(values) {
            u[d] = x;
        }
        let mut r = f.to_vec();
        sparse::matvec_add(self.model.stiffness(), -1.0, &u, &mut r);
        let mut rf: Vec<f64> = (0..n)
            .filter(|&i| self.free_index[i] != usize::MAX)
            .map(|i| r[i])
            .collect();
        self.cholesky.solve_in_place(&mut rf, ws);
        for i in 0..n {
            if self.free_index[i] != usize::MAX {
                u[i] = rf[self.free_index[i]];
            }
        }
        u
    }

    /// A workspace for [`Self::solve`].
    pub fn workspace(&self) -> SolveWorkspace {
        SolveWorkspace::new(&self.cholesky, 1)
    }
}
