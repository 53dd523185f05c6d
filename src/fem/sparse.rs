//! Sparse matrices (faer CSC) and the sparse Cholesky factorisation as a
//! value: a shared symbolic analysis (`Arc`) plus numeric values, cheap to
//! hold in a cache and to share between threads, solving without allocating
//! through a caller-owned [`SolveWorkspace`].

use std::sync::Arc;

use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
use faer::sparse::linalg::cholesky::{
    factorize_symbolic_cholesky, CholeskySymbolicParams, LltRef, SymbolicCholesky, SymmetricOrdering,
};
use faer::sparse::linalg::SupernodalThreshold;
use faer::sparse::{SparseColMat, Triplet};
use faer::{Conj, MatMut, Par, Side};

use crate::error::{Error, Result};

/// A sparse matrix in compressed sparse columns, both triangles stored.
pub type Csc = SparseColMat<usize, f64>;

/// Builds an `n x n` matrix from `(row, col, value)` triplets, summing duplicates.
pub fn from_triplets(n: usize, triplets: &[Triplet<usize, usize, f64>]) -> Result<Csc> {
    SparseColMat::try_new_from_triplets(n, n, triplets).map_err(|e| Error::Numerical(format!("sparse assembly: {e:?}")))
}

/// `y = A x`.
pub fn matvec(a: &Csc, x: &[f64], y: &mut [f64]) {
    y.fill(0.0);
    matvec_add(a, 1.0, x, y);
}

/// `y += s A x`.
pub fn matvec_add(a: &Csc, s: f64, x: &[f64], y: &mut [f64]) {
    let sym = a.symbolic();
    let (cp, ri, v) = (sym.col_ptr(), sym.row_idx(), a.val());
    for j in 0..a.ncols() {
        let xj = s * x[j];
        if xj == 0.0 {
            continue;
        }
        for p in cp[j]..cp[j + 1] {
            y[ri[p]] += v[p] * xj;
        }
    }
}

/// `x^T A y`.
pub fn bilinear(a: &Csc, x: &[f64], y: &[f64]) -> f64 {
    let sym = a.symbolic();
    let (cp, ri, v) = (sym.col_ptr(), sym.row_idx(), a.val());
    let mut s = 0.0;
    for j in 0..a.ncols() {
        let mut col = 0.0;
        for p in cp[j]..cp[j + 1] {
            col += x[ri[p]] * v[p];
        }
        s += col * y[j];
    }
    s
}

/// The lower triangle (diagonal included) of a matrix stored with both.
pub fn lower_triangle(a: &Csc) -> Result<Csc> {
    let sym = a.symbolic();
    let (cp, ri, v) = (sym.col_ptr(), sym.row_idx(), a.val());
    let mut t = Vec::with_capacity(v.len() / 2 + a.ncols());
    for j in 0..a.ncols() {
        for p in cp[j]..cp[j + 1] {
            if ri[p] >= j {
                t.push(Triplet::new(ri[p], j, v[p]));
            }
        }
    }
    from_triplets(a.nrows(), &t)
}

/// The symbolic analysis of a sparsity pattern (AMD ordering, supernodal
/// structure), shareable by every numeric factorisation of that pattern.
pub type Symbolic = Arc<SymbolicCholesky<usize>>;

/// The two factorisation algorithms of faer's sparse Cholesky.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Variant {
    /// Supernodal (dense blocks): metagrain's choice.
    Supernodal,
    /// Simplicial (column by column).
    Simplicial,
}

/// Symbolic Cholesky analysis of the lower triangle `a_lower`. The supernodal
/// variant is forced: at grain size it factors faster than the simplicial one
/// that faer's automatic choice picks (`metagrain bench` measures both).
pub fn analyse(a_lower: &Csc) -> Result<Symbolic> {
    analyse_variant(a_lower, Variant::Supernodal)
}

/// Symbolic analysis with a chosen variant.
pub fn analyse_variant(a_lower: &Csc, variant: Variant) -> Result<Symbolic> {
    let params = CholeskySymbolicParams {
        supernodal_flop_ratio_threshold: match variant {
            Variant::Supernodal => SupernodalThreshold::FORCE_SUPERNODAL,
            Variant::Simplicial => SupernodalThreshold::FORCE_SIMPLICIAL,
        },
        ..Default::default()
    };
    factorize_symbolic_cholesky(a_lower.symbolic(), Side::Lower, SymmetricOrdering::Amd, params)
        .map(Arc::new)
        .map_err(|e| Error::Numerical(format!("symbolic Cholesky analysis: {e:?}")))
}

/// Supernodal symbolic analysis of the lower triangle `a_lower`, already
/// in its elimination order (no permutation: the factorisation and its
/// solves then work on `a_lower` and the right-hand sides as they are),
/// e.g. assembled in an order made by [`amd_order`] on a smaller graph with
/// the same structure.
pub fn analyse_in_order(a_lower: &Csc) -> Result<Symbolic> {
    // faer analyses an unpermuted pattern as given, as the upper triangle
    // (the permuting paths make that triangle themselves): the lower
    // pattern's transpose.
    let upper = a_lower
        .symbolic()
        .transpose()
        .to_col_major()
        .map_err(|e| Error::Numerical(format!("transposing a pattern: {e:?}")))?;
    let params = CholeskySymbolicParams {
        supernodal_flop_ratio_threshold: SupernodalThreshold::FORCE_SUPERNODAL,
        ..Default::default()
    };
    factorize_symbolic_cholesky(upper.as_ref(), Side::Upper, SymmetricOrdering::Identity, params)
        .map(Arc::new)
        .map_err(|e| Error::Numerical(format!("symbolic Cholesky analysis: {e:?}")))
}

/// The approximate minimum degree ordering (faer's AMD) of the symmetric
/// pattern given by the adjacency lists `adjacent` (both directions; the
/// diagonal may be left out), as an elimination order.
pub fn amd_order(adjacent: &[Vec<usize>]) -> Result<Vec<usize>> {
    let n = adjacent.len();
    let mut col_ptr = Vec::with_capacity(n + 1);
    let mut row_idx = Vec::new();
    col_ptr.push(0);
    for list in adjacent {
        row_idx.extend_from_slice(list);
        col_ptr.push(row_idx.len());
    }
    let nnz = row_idx.len();
    let pattern = faer::sparse::SymbolicSparseColMatRef::new_checked(n, n, &col_ptr, None, &row_idx);
    let mut fwd = vec![0usize; n];
    let mut inv = vec![0usize; n];
    let mut buf = MemBuffer::new(faer::sparse::linalg::amd::order_maybe_unsorted_scratch::<usize>(n, nnz));
    faer::sparse::linalg::amd::order_maybe_unsorted(
        &mut fwd,
        &mut inv,
        pattern,
        Default::default(),
        MemStack::new(&mut buf),
    )
    .map_err(|e| Error::Numerical(format!("AMD ordering: {e:?}")))?;
    Ok(fwd)
}

/// A numeric sparse Cholesky factorisation `A = L L^T`.
#[derive(Debug)]
pub struct Cholesky {
    symbolic: Symbolic,
    values: Vec<f64>,
}

impl Cholesky {
    /// Factorises the symmetric positive definite matrix whose lower triangle
    /// is `a_lower`, with the pattern's symbolic analysis `symbolic`.
    pub fn factorize(symbolic: Symbolic, a_lower: &Csc) -> Result<Self> {
        let mut values = vec![0.0; symbolic.len_val()];
        let req = symbolic.factorize_numeric_llt_scratch::<f64>(Par::Seq, Default::default());
        let mut buf = MemBuffer::new(req);
        symbolic
            .factorize_numeric_llt(
                &mut values,
                a_lower.as_ref(),
                Side::Lower,
                Default::default(),
                Par::Seq,
                MemStack::new(&mut buf),
                Default::default(),
            )
            .map_err(|e| Error::Numerical(format!("Cholesky factorisation: matrix not positive definite ({e:?})")))?;
        Ok(Cholesky { symbolic, values })
    }

    /// Matrix size.
    pub fn n(&self) -> usize {
        self.symbolic.nrows()
    }

    /// Scratch needed by one solve with `ncols` right-hand sides.
    pub fn solve_scratch(&self, ncols: usize) -> StackReq {
        LltRef::<'_, usize, f64>::new(&self.symbolic, &self.values).solve_in_place_scratch::<f64>(ncols, Par::Seq)
    }

    /// Solves `A x = b` in place (`x` holds `b` on entry), allocating nothing.
    pub fn solve_in_place(&self, x: &mut [f64], ws: &mut SolveWorkspace) {
        let n = self.n();
        assert_eq!(x.len(), n, "right-hand side length");
        let llt = LltRef::<'_, usize, f64>::new(&self.symbolic, &self.values);
        let rhs = MatMut::from_column_major_slice_mut(x, n, 1);
        llt.solve_in_place_with_conj(Conj::No, rhs, Par::Seq, MemStack::new(&mut ws.0));
    }

    /// Solves for several right-hand sides stored column-major in `x` (`n x k`).
    pub fn solve_many_in_place(&self, x: &mut [f64], k: usize, ws: &mut SolveWorkspace) {
        let n = self.n();
        let llt = LltRef::<'_, usize, f64>::new(&self.symbolic, &self.values);
        let rhs = MatMut::from_column_major_slice_mut(x, n, k);
        llt.solve_in_place_with_conj(Conj::No, rhs, Par::Seq, MemStack::new(&mut ws.0));
    }

    /// Number of stored values of the factor `L`.
    pub fn factor_nnz(&self) -> usize {
        self.values.len()
    }
}

/// Caller-owned scratch memory for solves: make one per thread, reuse it
/// for every solve, and the solves allocate nothing.
pub struct SolveWorkspace(MemBuffer);

impl SolveWorkspace {
    /// Scratch for solves with up to `ncols` right-hand sides with `factor`.
    pub fn new(factor: &Cholesky, ncols: usize) -> Self {
        SolveWorkspace(MemBuffer::new(factor.solve_scratch(ncols)))
    }
}
