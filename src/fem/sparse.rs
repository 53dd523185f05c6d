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
use faer::sparse::{SparseColMat, SymbolicSparseColMat, Triplet};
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

/// A symmetric matrix over node-interleaved DOFs (`2 i`, `2 i + 1` at
/// node `i`), stored as its lower triangle of 2x2 node blocks with 32-bit
/// node indices: a third of the bytes of both triangles in compressed
/// columns, and one index per four values. [`SymBlocks2::product`] is
/// `y = A x` in one pass over the blocks.
#[derive(Debug, Clone)]
pub struct SymBlocks2 {
    /// Start of each node column's blocks in `rows` and `blocks`.
    col_ptr: Vec<u32>,
    /// Node row of each block, the diagonal block first in its column.
    rows: Vec<u32>,
    /// Each block column-major: `[a_xx, a_yx, a_xy, a_yy]` of rows
    /// `(2 I, 2 I + 1)` and columns `(2 J, 2 J + 1)`.
    blocks: Vec<[f64; 4]>,
}

impl SymBlocks2 {
    /// The lower block triangle of `a` (both triangles stored, symmetric,
    /// even order). Entries outside the node blocks of `a`'s pattern are
    /// zero in their block.
    pub fn new(a: &Csc) -> Result<Self> {
        let n = a.ncols();
        if n % 2 != 0 || a.nrows() != n {
            return Err(Error::Numerical(format!(
                "a node-block matrix needs an even square order, not {}x{n}",
                a.nrows()
            )));
        }
        let nodes = n / 2;
        let small =
            |v: usize| u32::try_from(v).map_err(|_| Error::Numerical(format!("grain matrix too large ({v} blocks)")));
        let sym = a.symbolic();
        let (cp, ri, v) = (sym.col_ptr(), sym.row_idx(), a.val());
        let mut col_ptr = Vec::with_capacity(nodes + 1);
        let mut rows = Vec::new();
        let mut blocks: Vec<[f64; 4]> = Vec::new();
        col_ptr.push(0);
        for jn in 0..nodes {
            let start = rows.len();
            rows.push(small(jn)?);
            blocks.push([0.0; 4]);
            for c in 0..2 {
                let j = 2 * jn + c;
                for p in cp[j]..cp[j + 1] {
                    let inode = ri[p] / 2;
                    if inode < jn {
                        continue;
                    }
                    let k = match rows[start..].iter().position(|&r| r as usize == inode) {
                        Some(k) => start + k,
                        None => {
                            rows.push(small(inode)?);
                            blocks.push([0.0; 4]);
                            rows.len() - 1
                        }
                    };
                    blocks[k][2 * c + ri[p] % 2] = v[p];
                }
            }
            col_ptr.push(small(rows.len())?);
        }
        Ok(SymBlocks2 { col_ptr, rows, blocks })
    }

    /// Order of the matrix.
    pub fn n(&self) -> usize {
        2 * (self.col_ptr.len() - 1)
    }

    /// `y = A x`: each block below the diagonal adds its product to its
    /// row's entries and its transpose's to its column's.
    pub fn product(&self, x: &[f64], y: &mut [f64]) {
        let n = self.n();
        assert!(x.len() == n && y.len() == n, "vector lengths");
        y.fill(0.0);
        for jn in 0..self.col_ptr.len() - 1 {
            let range = self.col_ptr[jn] as usize..self.col_ptr[jn + 1] as usize;
            let (xj0, xj1) = (x[2 * jn], x[2 * jn + 1]);
            let d = self.blocks[range.start];
            // The diagonal block (symmetric: a_yx = a_xy).
            let (mut yj0, mut yj1) = (d[0] * xj0 + d[2] * xj1, d[1] * xj0 + d[3] * xj1);
            for (&i, b) in self.rows[range.start + 1..range.end]
                .iter()
                .zip(&self.blocks[range.start + 1..range.end])
            {
                let i = 2 * i as usize;
                let (xi0, xi1) = (x[i], x[i + 1]);
                y[i] += b[0] * xj0 + b[2] * xj1;
                y[i + 1] += b[1] * xj0 + b[3] * xj1;
                yj0 += b[0] * xi0 + b[1] * xi1;
                yj1 += b[2] * xi0 + b[3] * xi1;
            }
            y[2 * jn] += yj0;
            y[2 * jn + 1] += yj1;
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

/// The symbolic analysis of a sparsity pattern (elimination order,
/// supernodal structure), shareable by every numeric factorisation of that
/// pattern.
pub type Symbolic = Arc<Analysis>;

/// faer's symbolic Cholesky analysis of a pattern, and where the pattern
/// was put in its fill-reducing order beforehand ([`analyse`]), that order:
/// the factor is then of `P A P^T`, and faer's solves permute nothing.
#[derive(Debug)]
pub struct Analysis {
    chol: SymbolicCholesky<usize>,
    order: Option<Preorder>,
}

/// A fill-reducing order applied to the pattern before its analysis.
#[derive(Debug)]
struct Preorder {
    /// Factor row `i` is the matrix's row `fwd[i]`...
    fwd: Vec<usize>,
    /// ... and the matrix's row `r` is factor row `inv[r]`.
    inv: Vec<usize>,
    /// The lower triangle's pattern of `P A P^T`.
    pattern: SymbolicSparseColMat<usize>,
    /// Where each stored value of `A`'s lower triangle goes in `pattern`.
    value_pos: Vec<usize>,
}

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

/// Symbolic analysis with a chosen variant: faer's AMD order (with its
/// postordering), applied to the pattern itself, then the analysis of the
/// reordered pattern in its own order. The factorisation is that of faer's
/// AMD path, but a solve in the factor's order ([`Cholesky::solve_many_in_factor_order`])
/// permutes nothing: the grains' batched solves keep their vectors in it.
pub fn analyse_variant(a_lower: &Csc, variant: Variant) -> Result<Symbolic> {
    let params = CholeskySymbolicParams {
        supernodal_flop_ratio_threshold: match variant {
            Variant::Supernodal => SupernodalThreshold::FORCE_SUPERNODAL,
            Variant::Simplicial => SupernodalThreshold::FORCE_SIMPLICIAL,
        },
        ..Default::default()
    };
    let amd = factorize_symbolic_cholesky(a_lower.symbolic(), Side::Lower, SymmetricOrdering::Amd, params)
        .map_err(|e| Error::Numerical(format!("symbolic Cholesky analysis: {e:?}")))?;
    let n = a_lower.ncols();
    let (fwd, inv): (Vec<usize>, Vec<usize>) = match amd.perm() {
        Some(p) => {
            let (f, i) = p.arrays();
            (f.to_vec(), i.to_vec())
        }
        None => ((0..n).collect(), (0..n).collect()),
    };
    // The lower triangle of P A P^T: entry (r, c) of A goes to
    // (max, min) of (inv[r], inv[c]); its values' positions recorded.
    let sym = a_lower.symbolic();
    let (cp, ri) = (sym.col_ptr(), sym.row_idx());
    let mut entries: Vec<(usize, usize, usize)> = Vec::with_capacity(ri.len());
    for c in 0..n {
        for p in cp[c]..cp[c + 1] {
            let (a, b) = (inv[ri[p]], inv[c]);
            entries.push((a.min(b), a.max(b), p));
        }
    }
    entries.sort_unstable();
    let mut col_ptr = vec![0usize; n + 1];
    let mut row_idx = Vec::with_capacity(entries.len());
    let mut value_pos = vec![0usize; entries.len()];
    for (k, &(col, row, p)) in entries.iter().enumerate() {
        col_ptr[col + 1] += 1;
        row_idx.push(row);
        value_pos[p] = k;
    }
    for c in 0..n {
        col_ptr[c + 1] += col_ptr[c];
    }
    let pattern = SymbolicSparseColMat::new_checked(n, n, col_ptr, None, row_idx);
    let chol = analyse_lower_as_given(pattern.as_ref(), params)?;
    Ok(Arc::new(Analysis {
        chol,
        order: Some(Preorder {
            fwd,
            inv,
            pattern,
            value_pos,
        }),
    }))
}

/// Supernodal symbolic analysis of the lower triangle `a_lower`, already
/// in its elimination order (no permutation: the factorisation and its
/// solves then work on `a_lower` and the right-hand sides as they are),
/// e.g. assembled in an order made by [`amd_order`] on a smaller graph with
/// the same structure.
pub fn analyse_in_order(a_lower: &Csc) -> Result<Symbolic> {
    let params = CholeskySymbolicParams {
        supernodal_flop_ratio_threshold: SupernodalThreshold::FORCE_SUPERNODAL,
        ..Default::default()
    };
    let chol = analyse_lower_as_given(a_lower.symbolic(), params)?;
    Ok(Arc::new(Analysis { chol, order: None }))
}

/// faer's analysis of the lower-triangle pattern `lower` in its own order.
/// faer analyses an unpermuted pattern as given, as the upper triangle (the
/// permuting paths make that triangle themselves): the lower pattern's
/// transpose.
fn analyse_lower_as_given(
    lower: faer::sparse::SymbolicSparseColMatRef<'_, usize>,
    params: CholeskySymbolicParams<'_>,
) -> Result<SymbolicCholesky<usize>> {
    let upper = transpose_pattern(lower);
    factorize_symbolic_cholesky(upper.as_ref(), Side::Upper, SymmetricOrdering::Identity, params)
        .map_err(|e| Error::Numerical(format!("symbolic Cholesky analysis: {e:?}")))
}

/// The transpose of a square pattern with sorted, distinct rows in each
/// column (one counting pass; its columns come out sorted too). faer's
/// general `to_col_major` also deduplicates: 1.2 % of a 39-grain run, where
/// C is analysed in every Newton iteration.
fn transpose_pattern(a: faer::sparse::SymbolicSparseColMatRef<'_, usize>) -> SymbolicSparseColMat<usize> {
    assert!(a.col_nnz().is_none(), "a compact pattern");
    let n = a.ncols();
    let (cp, ri) = (a.col_ptr(), a.row_idx());
    let mut col_ptr = vec![0usize; n + 1];
    for &r in &ri[..cp[n]] {
        col_ptr[r + 1] += 1;
    }
    for c in 0..n {
        col_ptr[c + 1] += col_ptr[c];
    }
    let mut next = col_ptr[..n].to_vec();
    let mut row_idx = vec![0usize; cp[n]];
    for c in 0..n {
        for &r in &ri[cp[c]..cp[c + 1]] {
            row_idx[next[r]] = c;
            next[r] += 1;
        }
    }
    SymbolicSparseColMat::new_checked(n, n, col_ptr, None, row_idx)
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

/// Memory kept across numeric factorisations of changing patterns: the
/// factor's values (handed back by [`Cholesky::recycle`]) and faer's
/// scratch, grown when a factorisation needs more, never shrunk. The
/// contact matrix `C` is factorised once per Newton iteration with a
/// pattern that changes with the active set: made afresh each time, its
/// factor (megabytes at 137 grains) and scratch were allocated, zeroed and
/// page-faulted every iteration. faer overwrites every value itself.
#[derive(Default)]
pub struct FactorMemory {
    values: Vec<f64>,
    scratch: Scratch,
}

/// faer scratch memory that grows to fit each request, never shrunk.
#[derive(Default)]
struct Scratch(Option<(StackReq, MemBuffer)>);

impl Scratch {
    fn with(req: StackReq) -> Self {
        Scratch(Some((req, MemBuffer::new(req))))
    }

    /// A stack of at least `req`.
    fn stack(&mut self, req: StackReq) -> &mut MemStack {
        let fits = self
            .0
            .as_ref()
            .is_some_and(|(have, _)| have.size_bytes() >= req.size_bytes() && have.align_bytes() >= req.align_bytes());
        if !fits {
            let req = match &self.0 {
                Some((have, _)) => have.or(req),
                None => req,
            };
            *self = Scratch::with(req);
        }
        MemStack::new(&mut self.0.as_mut().expect("made above").1)
    }
}

impl Cholesky {
    /// Factorises the symmetric positive definite matrix whose lower triangle
    /// is `a_lower`, with the pattern's symbolic analysis `symbolic`.
    pub fn factorize(symbolic: Symbolic, a_lower: &Csc) -> Result<Self> {
        Self::factorize_in(symbolic, a_lower, &mut FactorMemory::default())
    }

    /// [`Cholesky::factorize`] in the memory `mem` (its values taken; give
    /// them back with [`Cholesky::recycle`]).
    pub fn factorize_in(symbolic: Symbolic, a_lower: &Csc, mem: &mut FactorMemory) -> Result<Self> {
        let chol = &symbolic.chol;
        let mut values = std::mem::take(&mut mem.values);
        values.resize(chol.len_val(), 0.0);
        let req = chol.factorize_numeric_llt_scratch::<f64>(Par::Seq, Default::default());
        let mut reordered = Vec::new();
        let a = match &symbolic.order {
            Some(o) => {
                reordered.resize(o.value_pos.len(), 0.0);
                for (&p, &x) in o.value_pos.iter().zip(a_lower.val()) {
                    reordered[p] = x;
                }
                faer::sparse::SparseColMatRef::new(o.pattern.as_ref(), &reordered)
            }
            None => a_lower.as_ref(),
        };
        let done = chol.factorize_numeric_llt(
            &mut values,
            a,
            Side::Lower,
            Default::default(),
            Par::Seq,
            mem.scratch.stack(req),
            Default::default(),
        );
        match done {
            Ok(_) => Ok(Cholesky { symbolic, values }),
            Err(e) => {
                mem.values = values;
                Err(Error::Numerical(format!(
                    "Cholesky factorisation: matrix not positive definite ({e:?})"
                )))
            }
        }
    }

    /// Gives the factor's values back to `mem` for the next factorisation.
    pub fn recycle(self, mem: &mut FactorMemory) {
        mem.values = self.values;
    }

    /// Matrix size.
    pub fn n(&self) -> usize {
        self.symbolic.chol.nrows()
    }

    /// Scratch needed by one solve with `ncols` right-hand sides.
    pub fn solve_scratch(&self, ncols: usize) -> StackReq {
        self.llt().solve_in_place_scratch::<f64>(ncols, Par::Seq)
    }

    fn llt(&self) -> LltRef<'_, usize, f64> {
        LltRef::<'_, usize, f64>::new(&self.symbolic.chol, &self.values)
    }

    /// Where row `r` of the matrix is in the factor's order (the order of
    /// [`Cholesky::solve_many_in_factor_order`]'s vectors).
    pub fn factor_position(&self, r: usize) -> usize {
        self.symbolic.order.as_ref().map_or(r, |o| o.inv[r])
    }

    /// The matrix's row at each position of the factor's order (`None`:
    /// the matrix's own order).
    pub fn factor_rows(&self) -> Option<&[usize]> {
        self.symbolic.order.as_ref().map(|o| o.fwd.as_slice())
    }

    /// `out = x` in the factor's order (`x` one vector in the matrix's).
    ///
    /// The gather reads `x` in the factor's order, at random, which the
    /// hardware does not prefetch: `x` is first read in order, one value
    /// a cache line, so that it arrives at the memory's bandwidth rather
    /// than a line per miss. A step gathers every grain's right-hand side,
    /// written a step earlier and out of cache by then: 137 grains of
    /// `N_lobe = 42` (16 500 DOFs each) took 0.951 of the time with the
    /// read (geometric mean of six pairs side by side, cores swapped, the
    /// same numbers).
    pub fn to_factor_order(&self, x: &[f64], out: &mut [f64]) {
        match self.factor_rows() {
            Some(rows) => {
                let touched: f64 = x.iter().step_by(8).sum();
                std::hint::black_box(touched);
                out.iter_mut().zip(rows).for_each(|(o, &r)| *o = x[r])
            }
            None => out.copy_from_slice(x),
        }
    }

    /// `out = y` in the matrix's order (`y` one vector in the factor's).
    pub fn from_factor_order(&self, y: &[f64], out: &mut [f64]) {
        match self.factor_rows() {
            Some(rows) => y.iter().zip(rows).for_each(|(&v, &r)| out[r] = v),
            None => out.copy_from_slice(y),
        }
    }

    /// Solves `A x = b` in place (`x` holds `b` on entry), allocating nothing.
    pub fn solve_in_place(&self, x: &mut [f64], ws: &mut SolveWorkspace) {
        assert_eq!(x.len(), self.n(), "right-hand side length");
        self.solve_many_in_place(x, 1, ws);
    }

    /// Solves for several right-hand sides stored column-major in `x` (`n x k`).
    pub fn solve_many_in_place(&self, x: &mut [f64], k: usize, ws: &mut SolveWorkspace) {
        let n = self.n();
        if self.symbolic.order.is_none() {
            return self.solve_many_in_factor_order(x, k, ws);
        }
        let mut tmp = std::mem::take(&mut ws.1);
        tmp.resize(n * k, 0.0);
        for (t, xc) in tmp.chunks_exact_mut(n).zip(x.chunks_exact(n)) {
            self.to_factor_order(xc, t);
        }
        self.solve_many_in_factor_order(&mut tmp, k, ws);
        for (t, xc) in tmp.chunks_exact(n).zip(x.chunks_exact_mut(n)) {
            self.from_factor_order(t, xc);
        }
        ws.1 = tmp;
    }

    /// [`Cholesky::solve_many_in_place`] for right-hand sides already in
    /// the factor's order ([`Cholesky::factor_position`]), the solutions
    /// left in it: no permutation.
    pub fn solve_many_in_factor_order(&self, x: &mut [f64], k: usize, ws: &mut SolveWorkspace) {
        let n = self.n();
        let rhs = MatMut::from_column_major_slice_mut(&mut x[..n * k], n, k);
        self.llt()
            .solve_in_place_with_conj(Conj::No, rhs, Par::Seq, ws.0.stack(self.solve_scratch(k)));
    }

    /// Solves for `k` right-hand sides stored row by row in `x` (`n x k`,
    /// row `i` at `x[i k..(i + 1) k]`), in the factor's order: each entry
    /// of `L` meets the `k` values of one row at once, contiguous. At grain
    /// size, where most supernodes are small, this takes 40 right-hand
    /// sides two to three times faster than faer's column-major solve
    /// (`metagrain bench`), eight 1.4 to 1.7 times; below eight it is no
    /// faster (with one, 0.76 to 0.9 of faer's speed: a lane's sum is a
    /// chain of dependent subtractions). Every value is a sum of
    /// products (no fused multiply-add) taken in one fixed order, lane by
    /// lane, each lane alone: a column's solution is the same to the bit
    /// whatever the batch, the machine and the vector width the code runs
    /// at (AVX-512 or AVX2 where the CPU has it).
    pub fn solve_rows_in_factor_order(&self, x: &mut [f64], k: usize) {
        self.solve_rows_dispatch(x, k, Pass::Over(None), Pass::Over(None))
    }

    /// [`Cholesky::solve_rows_in_factor_order`] for right-hand sides whose
    /// non-zeros lie on the rows `reach` was made from
    /// ([`Cholesky::reach`]): the forward solve visits the reached
    /// supernodes alone (elsewhere it would compute zeros), and `x`'s
    /// values outside the reach are not read (taken as zero). The
    /// solutions are those of the full solve to the bit: a skipped
    /// supernode's values are zeros, and the products it would subtract
    /// are zeros. (The contact loads' solve up to model version 21; the
    /// bench's baseline for version 22's passes.)
    pub fn solve_rows_from_reach(&self, x: &mut [f64], k: usize, reach: &Reach) {
        self.forward_rows(x, k, Some(reach));
        // The skipped supernodes' forward values, zeros, not read from `x`
        // (each supernode's rows are read in the backward pass only after
        // it is solved, by the supernodes below it).
        let (begin, end) = (self.supernodal().supernode_begin(), self.supernodal().supernode_end());
        for s in (0..reach.reached.len()).filter(|&s| !reach.reached[s]) {
            x[begin[s] * k..end[s] * k].fill(0.0);
        }
        self.backward_rows(x, k, None);
    }

    /// The forward half of [`Cholesky::solve_rows_in_factor_order`], `L y =
    /// b`, over every supernode or over `reach`'s alone (for a right-hand
    /// side whose non-zeros lie on the rows it was made from: elsewhere
    /// the values of `y` are zeros, and `x` is neither read nor written
    /// there). The same operations, in the same order, as the whole solve's.
    pub fn forward_rows(&self, x: &mut [f64], k: usize, reach: Option<&Reach>) {
        self.solve_rows_dispatch(x, k, Pass::Over(reach), Pass::Skip)
    }

    /// The backward half of [`Cholesky::solve_rows_in_factor_order`], `L^T
    /// x = y` (`x` holds `y`), over every supernode or over `reach`'s
    /// alone: a reach holds every ancestor of its supernodes, so the
    /// solution on its rows reads `x` on its rows alone, and the values
    /// outside it are neither read nor written. The same operations, in
    /// the same order, as the whole solve's on those rows.
    pub fn backward_rows(&self, x: &mut [f64], k: usize, reach: Option<&Reach>) {
        self.solve_rows_dispatch(x, k, Pass::Skip, Pass::Over(reach))
    }

    fn check_reach(&self, pass: Pass) {
        if let Pass::Over(Some(reach)) = pass {
            assert_eq!(
                reach.reached.len(),
                self.supernodal().n_supernodes(),
                "a reach of another factor"
            );
        }
    }

    fn solve_rows_dispatch(&self, x: &mut [f64], k: usize, forward: Pass, backward: Pass) {
        self.solve_rows_at(super::simd::Width::widest(), x, k, forward, backward)
    }

    /// The row solve compiled for `width` (the same bits at every width).
    fn solve_rows_at(&self, width: super::simd::Width, x: &mut [f64], k: usize, forward: Pass, backward: Pass) {
        self.check_reach(forward);
        self.check_reach(backward);
        super::simd::run(
            width,
            #[inline(always)]
            || self.solve_rows(x, k, forward, backward),
        )
    }

    /// The supernodal structure of a grain factor.
    fn supernodal(&self) -> &faer::sparse::linalg::cholesky::supernodal::SymbolicSupernodalCholesky<usize> {
        match self.symbolic.chol.raw() {
            faer::sparse::linalg::cholesky::SymbolicCholeskyRaw::Supernodal(sn) => sn,
            faer::sparse::linalg::cholesky::SymbolicCholeskyRaw::Simplicial(_) => {
                unreachable!("grain factors are supernodal (analyse forces it)")
            }
        }
    }

    /// Where the forward solve `L y = b` can make `y` non-zero for a
    /// right-hand side `b` with its non-zeros on the matrix's rows `rows`
    /// (a grain's outer-boundary DOFs): the supernodes holding one of
    /// them, and every supernode a reached one updates (those holding a
    /// row of its pattern), which are its ancestors in the elimination
    /// tree.
    pub fn reach(&self, rows: &[usize]) -> Reach {
        let sn = self.supernodal();
        let (begin, end) = (sn.supernode_begin(), sn.supernode_end());
        let (rp, ri) = (sn.col_ptr_for_row_idx(), sn.row_idx());
        let (ns, n) = (sn.n_supernodes(), self.n());
        let mut of_row = vec![0usize; n];
        for s in 0..ns {
            of_row[begin[s]..end[s]].fill(s);
        }
        let mut reached = vec![false; ns];
        for &r in rows {
            reached[of_row[self.factor_position(r)]] = true;
        }
        // Patterns point forward (below the diagonal block): one pass in order.
        for s in 0..ns {
            if reached[s] {
                for &r in &ri[rp[s]..rp[s + 1]] {
                    reached[of_row[r]] = true;
                }
            }
        }
        let mut ranges: Vec<std::ops::Range<usize>> = Vec::new();
        let (mut values, vp) = (0usize, sn.col_ptr_for_val());
        for s in (0..ns).filter(|&s| reached[s]) {
            values += vp[s + 1] - vp[s];
            match ranges.last_mut() {
                Some(last) if last.end == begin[s] => last.end = end[s],
                _ => ranges.push(begin[s]..end[s]),
            }
        }
        Reach {
            reached,
            ranges,
            value_share: values as f64 / self.values.len().max(1) as f64,
        }
    }

    #[inline(always)]
    fn solve_rows(&self, x: &mut [f64], k: usize, forward: Pass, backward: Pass) {
        let n = self.n();
        assert_eq!(x.len(), n * k, "right-hand sides' length");
        let sn = self.supernodal();
        if k == 0 {
            return;
        }
        let (begin, end) = (sn.supernode_begin(), sn.supernode_end());
        let (rp, ri, vp) = (sn.col_ptr_for_row_idx(), sn.row_idx(), sn.col_ptr_for_val());
        let ns = sn.n_supernodes();
        // L y = b: each supernode's diagonal block, then its rows below.
        for s in 0..ns {
            if !forward.visits(s) {
                continue;
            }
            let (j0, w) = (begin[s], end[s] - begin[s]);
            let pattern = &ri[rp[s]..rp[s + 1]];
            let ld = w + pattern.len();
            let l = &self.values[vp[s]..vp[s + 1]];
            let (head, rest) = x.split_at_mut((j0 + w) * k);
            let top = &mut head[j0 * k..];
            for j in 0..w {
                let (done, now) = top.split_at_mut(j * k);
                let xj = &mut now[..k];
                rows_sub(xj, j, |i| &done[i * k..(i + 1) * k], |i| l[i * ld + j]);
                let d = 1.0 / l[j * ld + j];
                xj.iter_mut().for_each(|v| *v *= d);
            }
            let top: &[f64] = top;
            for (idx, &r) in pattern.iter().enumerate() {
                let o = (r - j0 - w) * k;
                rows_sub(
                    &mut rest[o..o + k],
                    w,
                    |j| &top[j * k..(j + 1) * k],
                    |j| l[j * ld + w + idx],
                );
            }
        }
        // L^T x = y, the supernodes in reverse.
        for s in (0..ns).rev() {
            if !backward.visits(s) {
                continue;
            }
            let (j0, w) = (begin[s], end[s] - begin[s]);
            let pattern = &ri[rp[s]..rp[s + 1]];
            let ld = w + pattern.len();
            let l = &self.values[vp[s]..vp[s + 1]];
            let (head, rest) = x.split_at_mut((j0 + w) * k);
            let rest: &[f64] = rest;
            let top = &mut head[j0 * k..];
            for j in 0..w {
                rows_sub(
                    &mut top[j * k..(j + 1) * k],
                    pattern.len(),
                    |idx| {
                        let o = (pattern[idx] - j0 - w) * k;
                        &rest[o..o + k]
                    },
                    |idx| l[j * ld + w + idx],
                );
            }
            for j in (0..w).rev() {
                let (now, later) = top.split_at_mut((j + 1) * k);
                let xj = &mut now[j * k..];
                rows_sub(xj, w - j - 1, |i| &later[i * k..(i + 1) * k], |i| l[j * ld + j + 1 + i]);
                let d = 1.0 / l[j * ld + j];
                xj.iter_mut().for_each(|v| *v *= d);
            }
        }
    }

    /// Number of stored values of the factor `L`.
    pub fn factor_nnz(&self) -> usize {
        self.values.len()
    }
}

/// `y -= sum_j c(j) row(j)` over `j < m` (each row `y.len()` long), each
/// lane's sum in the order of `j`: lanes 32, 16, 8, 4 and then one at a
/// time, every lane by the same operations (a lane's value does not depend
/// on how many there are).
#[inline(always)]
fn rows_sub<'a>(y: &mut [f64], m: usize, row: impl Fn(usize) -> &'a [f64], c: impl Fn(usize) -> f64) {
    let mut c0 = 0;
    lanes_from::<32>(y, &mut c0, m, &row, &c, true);
    lanes_from::<16>(y, &mut c0, m, &row, &c, false);
    lanes_from::<8>(y, &mut c0, m, &row, &c, false);
    lanes_from::<4>(y, &mut c0, m, &row, &c, false);
    lanes_from::<1>(y, &mut c0, m, &row, &c, true);
}

/// [`lanes_sub`] on the next `L` lanes from `c0` if there are as many
/// left (`repeat`: while there are), `c0` moved past them.
#[inline(always)]
fn lanes_from<'a, const L: usize>(
    y: &mut [f64],
    c0: &mut usize,
    m: usize,
    row: &impl Fn(usize) -> &'a [f64],
    c: &impl Fn(usize) -> f64,
    repeat: bool,
) {
    while *c0 + L <= y.len() {
        lanes_sub::<L>(y, *c0, m, row, c);
        *c0 += L;
        if !repeat {
            break;
        }
    }
}

/// [`rows_sub`] on the `L` lanes from `c0`, summed in registers.
#[inline(always)]
fn lanes_sub<'a, const L: usize>(
    y: &mut [f64],
    c0: usize,
    m: usize,
    row: &impl Fn(usize) -> &'a [f64],
    c: &impl Fn(usize) -> f64,
) {
    let mut acc = [0.0f64; L];
    acc.copy_from_slice(&y[c0..c0 + L]);
    for j in 0..m {
        let (a, r) = (c(j), &row(j)[c0..c0 + L]);
        for t in 0..L {
            acc[t] -= a * r[t];
        }
    }
    y[c0..c0 + L].copy_from_slice(&acc);
}

/// Which supernodes a pass of the row solve visits.
#[derive(Clone, Copy)]
enum Pass<'a> {
    /// None: the pass is not made.
    Skip,
    /// Every one (`None`) or a reach's.
    Over(Option<&'a Reach>),
}

impl Pass<'_> {
    #[inline(always)]
    fn visits(&self, s: usize) -> bool {
        match self {
            Pass::Skip => false,
            Pass::Over(None) => true,
            Pass::Over(Some(r)) => r.reached[s],
        }
    }
}

/// The part of a factor that a right-hand side with its non-zeros on a
/// few rows reaches in the forward solve ([`Cholesky::reach`]), for
/// [`Cholesky::forward_rows`], [`Cholesky::backward_rows`] and
/// [`Cholesky::solve_rows_from_reach`]. The default reaches nothing of
/// any factor (a solve from it is refused).
#[derive(Debug, Clone, Default)]
pub struct Reach {
    /// Whether each supernode is reached.
    reached: Vec<bool>,
    /// The reached supernodes' rows (in the factor's order), as ranges.
    ranges: Vec<std::ops::Range<usize>>,
    /// The reached supernodes' share of the factor's values.
    value_share: f64,
}

impl Reach {
    /// The reached rows of the factor's order, as ascending ranges: the
    /// only rows whose right-hand side values a solve from the reach reads.
    pub fn rows(&self) -> &[std::ops::Range<usize>] {
        &self.ranges
    }

    /// The reached supernodes' share of the factor's stored values (the
    /// forward solve's work from the reach, against a full one's).
    pub fn value_share(&self) -> f64 {
        self.value_share
    }
}

/// Caller-owned scratch memory for solves: make one per thread, reuse it
/// for every solve, and the solves allocate nothing (after the first
/// through a factor's own order). It grows to fit a larger solve: one kept
/// across factors of changing patterns (`Default`, empty) serves them all.
#[derive(Default)]
pub struct SolveWorkspace(Scratch, Vec<f64>);

impl SolveWorkspace {
    /// Scratch for solves with up to `ncols` right-hand sides with `factor`.
    pub fn new(factor: &Cholesky, ncols: usize) -> Self {
        SolveWorkspace(Scratch::with(factor.solve_scratch(ncols)), Vec::new())
    }
}

#[cfg(test)]
mod tests {
    use super::super::simd::Width;
    use super::*;

    /// A symmetric matrix of `nodes` nodes with node blocks on a random
    /// pattern (some blocks with single entries, some off-block gaps).
    fn random_blocks(nodes: usize, seed: u64) -> Csc {
        let mut state = seed;
        let mut next = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 11) as f64) / ((1u64 << 53) as f64) - 0.5
        };
        let n = 2 * nodes;
        let mut t = Vec::new();
        for i in 0..nodes {
            for j in 0..=i {
                if i != j && next() < 0.3 {
                    continue;
                }
                for a in 0..2 {
                    for b in 0..2 {
                        let (r, c) = (2 * i + a, 2 * j + b);
                        // A block with one entry left out now and then.
                        if r == c || next() > -0.4 {
                            let v = next() + if r == c { 4.0 } else { 0.0 };
                            t.push(Triplet::new(r, c, v));
                            if r != c {
                                t.push(Triplet::new(c, r, v));
                            }
                        }
                    }
                }
            }
        }
        // Diagonal blocks' upper entries mirror the lower ones.
        let a = from_triplets(n, &t).unwrap();
        let sym = a.symbolic();
        let (cp, ri, v) = (sym.col_ptr(), sym.row_idx(), a.val());
        let mut t2 = Vec::new();
        for j in 0..n {
            for p in cp[j]..cp[j + 1] {
                t2.push(Triplet::new(ri[p], j, 0.5 * v[p]));
                t2.push(Triplet::new(j, ri[p], 0.5 * v[p]));
            }
        }
        from_triplets(n, &t2).unwrap()
    }

    /// A mesh-like matrix: 2x2 node blocks on an `nx x ny` grid, each node
    /// coupled to its eight neighbours, diagonally dominant (symmetric
    /// positive definite); its factor has a grain factor's many small
    /// supernodes and a few large ones.
    fn grid_blocks(nx: usize, ny: usize) -> Csc {
        let node = |i: usize, j: usize| i * ny + j;
        let mut t = Vec::new();
        for i in 0..nx {
            for j in 0..ny {
                for (di, dj) in [(0, 0), (1, 0), (0, 1), (1, 1), (1, -1)] {
                    let (p, q) = (i + di, j as isize + dj);
                    if p >= nx || q < 0 || q as usize >= ny {
                        continue;
                    }
                    let (a, b) = (node(i, j), node(p, q as usize));
                    for r in 0..2 {
                        for c in 0..2 {
                            let v = if a == b {
                                if r == c {
                                    20.0 + (a % 7) as f64
                                } else {
                                    0.5
                                }
                            } else {
                                -1.0 + 0.1 * ((a + 3 * b + r + c) % 5) as f64
                            };
                            t.push(Triplet::new(2 * a + r, 2 * b + c, v));
                            if a != b {
                                t.push(Triplet::new(2 * b + c, 2 * a + r, v));
                            }
                        }
                    }
                }
            }
        }
        from_triplets(2 * nx * ny, &t).unwrap()
    }

    /// The row-major solve ([`Cholesky::solve_rows_in_factor_order`])
    /// against faer's column-major one, on a dense-ish and a mesh-like
    /// matrix, for batch sizes across its lane widths: the same solutions
    /// to round-off (they sum in other orders), residuals at round-off. A
    /// column's solution is the same to the bit whatever the batch and its
    /// place in it, and on the portable and AVX2 paths as on the one the
    /// CPU takes (AVX-512 where it has it).
    #[test]
    fn the_row_solve_equals_the_column_solve() {
        for a in [random_blocks(40, 7), grid_blocks(30, 20)] {
            let n = a.ncols();
            let lower = lower_triangle(&a).unwrap();
            let chol = Cholesky::factorize(analyse(&lower).unwrap(), &lower).unwrap();
            let mut ws = SolveWorkspace::default();
            let value = |i: usize, c: usize| ((i * 13 + c * 7) % 17) as f64 - 8.0;
            let mut alone: Vec<Vec<f64>> = Vec::new();
            for k in [1, 3, 8, 13, 40, 77] {
                let mut cols: Vec<f64> = (0..n * k).map(|p| value(p % n, p / n)).collect();
                chol.solve_many_in_factor_order(&mut cols, k, &mut ws);
                let mut rows: Vec<f64> = (0..n * k).map(|p| value(p / k, p % k)).collect();
                chol.solve_rows_in_factor_order(&mut rows, k);
                let scale = cols.iter().fold(0.0f64, |m, v| m.max(v.abs()));
                for c in 0..k {
                    for i in 0..n {
                        let (p, q) = (cols[c * n + i], rows[i * k + c]);
                        assert!((p - q).abs() <= 1e-13 * scale, "n {n} k {k}: {p} against {q}");
                    }
                }
                // The dispatch takes the widest vectors the CPU has; every
                // width gives the same bits.
                for width in [Width::Portable, Width::Avx2, Width::Avx512] {
                    if width.available() {
                        let mut at: Vec<f64> = (0..n * k).map(|p| value(p / k, p % k)).collect();
                        chol.solve_rows_at(width, &mut at, k, Pass::Over(None), Pass::Over(None));
                        assert!(
                            at.iter().zip(&rows).all(|(p, q)| p.to_bits() == q.to_bits()),
                            "n {n} k {k}: {width:?}"
                        );
                    }
                }
                if k == 1 {
                    alone = (0..77)
                        .map(|c| {
                            let mut x: Vec<f64> = (0..n).map(|i| value(i, c)).collect();
                            chol.solve_rows_in_factor_order(&mut x, 1);
                            x
                        })
                        .collect();
                }
                for (c, x) in alone.iter().enumerate().take(k) {
                    assert!(
                        (0..n).all(|i| rows[i * k + c].to_bits() == x[i].to_bits()),
                        "n {n} k {k} column {c}"
                    );
                }
            }
        }
    }

    /// A solve from the reach of a few rows (a grid's edge, a random
    /// pattern's first nodes) equals the full row solve of the same
    /// right-hand sides bit for bit, whatever the rows outside the reach
    /// hold (NaN here: one read would spread), and the reach leaves part
    /// of the factor out.
    #[test]
    fn a_solve_from_the_reach_is_the_full_solve_bit_for_bit() {
        let cases = [
            (grid_blocks(30, 20), (0..40).collect::<Vec<_>>()),
            (random_blocks(40, 7), vec![0, 1, 5, 6]),
        ];
        for (a, rows) in cases {
            let n = a.ncols();
            let lower = lower_triangle(&a).unwrap();
            let chol = Cholesky::factorize(analyse(&lower).unwrap(), &lower).unwrap();
            let reach = chol.reach(&rows);
            let share = reach.value_share();
            assert!(
                share > 0.0 && share < 1.0,
                "n {n}: the reach holds {share} of the factor"
            );
            let mut inside = vec![false; n];
            for r in reach.rows() {
                inside[r.clone()].fill(true);
            }
            assert!(
                rows.iter().all(|&r| inside[chol.factor_position(r)]),
                "n {n}: a row outside"
            );
            for k in [1, 3, 8, 13, 40] {
                let mut full = vec![0.0; n * k];
                for (j, &r) in rows.iter().enumerate() {
                    for c in 0..k {
                        full[chol.factor_position(r) * k + c] = ((j * 7 + c * 3) % 11) as f64 - 5.0;
                    }
                }
                let mut from_reach = full.clone();
                for (i, inside) in inside.iter().enumerate() {
                    if !inside {
                        from_reach[i * k..(i + 1) * k].fill(f64::NAN);
                    }
                }
                chol.solve_rows_in_factor_order(&mut full, k);
                chol.solve_rows_from_reach(&mut from_reach, k, &reach);
                assert!(full.iter().any(|v| *v != 0.0), "n {n} k {k}");
                assert!(
                    full.iter().zip(&from_reach).all(|(p, q)| p.to_bits() == q.to_bits()),
                    "n {n} k {k}"
                );
            }
        }
    }

    #[test]
    fn the_node_block_product_equals_the_compressed_column_product() {
        for (nodes, seed) in [(1, 1), (2, 2), (7, 3), (60, 4)] {
            let a = random_blocks(nodes, seed);
            let b = SymBlocks2::new(&a).unwrap();
            let x: Vec<f64> = (0..2 * nodes).map(|i| ((i * 37 % 11) as f64) - 5.0).collect();
            let (mut y0, mut y1) = (vec![0.0; 2 * nodes], vec![7.0; 2 * nodes]);
            matvec(&a, &x, &mut y0);
            b.product(&x, &mut y1);
            let scale = y0.iter().fold(1.0f64, |m, v| m.max(v.abs()));
            for (p, q) in y0.iter().zip(&y1) {
                assert!((p - q).abs() <= 1e-14 * scale, "{nodes} nodes: {p} against {q}");
            }
        }
        let odd = from_triplets(3, &[Triplet::new(0, 0, 1.0)]).unwrap();
        let e = SymBlocks2::new(&odd).unwrap_err().to_string();
        assert!(e.contains("even"), "{e}");
    }

    #[test]
    fn a_factor_in_its_own_order_solves_as_in_the_matrix_order() {
        // Diagonally dominant: symmetric positive definite.
        let a = random_blocks(40, 7);
        let n = a.ncols();
        let lower = lower_triangle(&a).unwrap();
        let chol = Cholesky::factorize(analyse(&lower).unwrap(), &lower).unwrap();
        let rows = chol.factor_rows().expect("analyse reorders");
        assert!(rows.iter().enumerate().any(|(i, &r)| i != r), "a non-trivial order");
        let b: Vec<f64> = (0..2 * n).map(|i| ((i * 13 % 17) as f64) - 8.0).collect();
        let mut ws = SolveWorkspace::new(&chol, 2);
        let mut x = b.clone();
        chol.solve_many_in_place(&mut x, 2, &mut ws);
        for c in 0..2 {
            let mut ax = vec![0.0; n];
            matvec(&a, &x[c * n..(c + 1) * n], &mut ax);
            let err = ax
                .iter()
                .zip(&b[c * n..])
                .map(|(p, q)| (p - q).abs())
                .fold(0.0, f64::max);
            assert!(err < 1e-12, "residual {err}");
        }
        // The same solves in the factor's order: the same numbers.
        let mut y: Vec<f64> = (0..2 * n).map(|k| b[(k / n) * n + rows[k % n]]).collect();
        chol.solve_many_in_factor_order(&mut y, 2, &mut ws);
        for (k, &xk) in x.iter().enumerate() {
            let (c, r) = (k / n, k % n);
            assert_eq!(y[c * n + chol.factor_position(r)], xk);
        }
    }

    /// Factors made one after another in one `FactorMemory`, of growing,
    /// shrinking and changing patterns, equal bit for bit those made
    /// afresh, and one growing `SolveWorkspace` (from empty) serves all of
    /// their solves; a matrix that is not positive definite fails cleanly
    /// and leaves the memory usable.
    #[test]
    fn factors_in_kept_memory_equal_fresh_ones() {
        let mut mem = FactorMemory::default();
        let mut ws = SolveWorkspace::default();
        for (nodes, seed) in [(5, 11), (40, 12), (3, 13), (40, 14), (60, 15), (5, 11)] {
            let lower = lower_triangle(&random_blocks(nodes, seed)).unwrap();
            let sym = analyse(&lower).unwrap();
            let fresh = Cholesky::factorize(sym.clone(), &lower).unwrap();
            let kept = Cholesky::factorize_in(sym, &lower, &mut mem).unwrap();
            assert_eq!(kept.values, fresh.values, "{nodes} nodes, seed {seed}");
            let b: Vec<f64> = (0..2 * nodes).map(|i| ((i * 7 % 5) as f64) - 2.0).collect();
            let (mut x, mut y) = (b.clone(), b.clone());
            kept.solve_in_place(&mut x, &mut ws);
            fresh.solve_in_place(&mut y, &mut SolveWorkspace::new(&fresh, 1));
            assert_eq!(x, y, "{nodes} nodes, seed {seed}");
            kept.recycle(&mut mem);
        }
        let bad = from_triplets(2, &[Triplet::new(0, 0, 1.0), Triplet::new(1, 1, -1.0)]).unwrap();
        let e = Cholesky::factorize_in(analyse(&bad).unwrap(), &bad, &mut mem)
            .unwrap_err()
            .to_string();
        assert!(e.contains("not positive definite"), "{e}");
        let lower = lower_triangle(&random_blocks(40, 12)).unwrap();
        let again = Cholesky::factorize_in(analyse(&lower).unwrap(), &lower, &mut mem).unwrap();
        let fresh = Cholesky::factorize(analyse(&lower).unwrap(), &lower).unwrap();
        assert_eq!(again.values, fresh.values);
    }
}
