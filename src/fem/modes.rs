//! The lowest natural modes of a grain, `K phi = omega^2 M phi`, by subspace
//! iteration with a shifted factorisation `K + sigma M` (so a free grain, whose
//! `K` is singular, works too), and Rayleigh-Ritz on the subspace.

use nalgebra::{DMatrix, SymmetricEigen};

use super::model::GrainModel;
use super::sparse::{self, Cholesky, SolveWorkspace};
use crate::error::{Error, Result};

/// A natural mode: `omega^2` (rad^2/s^2) and the M-normalised shape.
#[derive(Debug, Clone)]
pub struct Mode {
    /// Eigenvalue `omega^2`.
    pub omega2: f64,
    /// Mode shape, `phi^T M phi = 1`.
    pub shape: Vec<f64>,
}

/// The `count` lowest modes of the free grain (rigid-body modes included,
/// with `omega^2` near zero). `shift` (1/s^2, > 0) should be near the lowest
/// non-zero eigenvalues. Iterates until the `count` eigenvalues change by
/// less than `1e-12` relatively (at most 500 iterations).
pub fn lowest_modes(model: &GrainModel, count: usize, shift: f64) -> Result<Vec<Mode>> {
    let n = model.n_dofs();
    let p = (count + 8).min(n);
    let a = Cholesky::factorize(model.symbolic().clone(), &model.combination_lower(1.0, shift))?;
    let mut ws = SolveWorkspace::new(&a, p);
    // Deterministic start vectors.
    let mut state: u64 = 0x9E37_79B9_7F4A_7C15;
    let mut x = vec![0.0; n * p];
    for v in x.iter_mut() {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        *v = ((state >> 11) as f64 / (1u64 << 53) as f64) - 0.5;
    }
    let mut y = vec![0.0; n * p];
    let mut previous = vec![f64::INFINITY; count];
    let (mut kx, mut mx) = (vec![0.0; n * p], vec![0.0; n * p]);
    for _ in 0..500 {
        // y = A^-1 M x
        for j in 0..p {
            sparse::matvec(model.mass(), &x[j * n..(j + 1) * n], &mut y[j * n..(j + 1) * n]);
        }
        a.solve_many_in_place(&mut y, p, &mut ws);
        // Rayleigh-Ritz: K_r z = lambda M_r z.
        for j in 0..p {
            sparse::matvec(model.stiffness(), &y[j * n..(j + 1) * n], &mut kx[j * n..(j + 1) * n]);
            sparse::matvec(model.mass(), &y[j * n..(j + 1) * n], &mut mx[j * n..(j + 1) * n]);
        }
        let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
        let kr = DMatrix::from_fn(p, p, |i, j| dot(&y[i * n..(i + 1) * n], &kx[j * n..(j + 1) * n]));
        let mr = DMatrix::from_fn(p, p, |i, j| dot(&y[i * n..(i + 1) * n], &mx[j * n..(j + 1) * n]));
        let kr = 0.5 * (&kr + kr.transpose());
        let mr = 0.5 * (&mr + mr.transpose());
        let l = mr
            .clone()
            .cholesky()
            .ok_or_else(|| Error::Numerical("subspace lost rank".into()))?;
        let linv = l
            .l()
            .try_inverse()
            .ok_or_else(|| Error::Numerical("subspace lost rank".into()))?;
        let c = &linv * kr * linv.transpose();
        let eig = SymmetricEigen::new(0.5 * (&c + c.transpose()));
        let mut order: Vec<usize> = (0..p).collect();
        order.sort_by(|&i, &j| eig.eigenvalues[i].total_cmp(&eig.eigenvalues[j]));
        let z = linv.transpose() * &eig.eigenvectors; // M_r-orthonormal coefficients
        for (jn, &jo) in order.iter().enumerate() {
            let col = &mut x[jn * n..(jn + 1) * n];
            col.fill(0.0);
            for i in 0..p {
                let c = z[(i, jo)];
                for (xv, yv) in col.iter_mut().zip(&y[i * n..(i + 1) * n]) {
                    *xv += c * yv;
                }
            }
        }
        let lambdas: Vec<f64> = order.iter().take(count).map(|&i| eig.eigenvalues[i]).collect();
        let scale = lambdas.iter().fold(shift, |m, l| m.max(l.abs()));
        let converged = lambdas
            .iter()
            .zip(&previous)
            .all(|(l, q)| (l - q).abs() <= 1e-12 * scale);
        previous = lambdas;
        if converged {
            return Ok((0..count)
                .map(|j| Mode {
                    omega2: previous[j],
                    shape: x[j * n..(j + 1) * n].to_vec(),
                })
                .collect());
        }
    }
    Err(Error::Numerical(
        "subspace iteration did not converge in 500 iterations".into(),
    ))
}
