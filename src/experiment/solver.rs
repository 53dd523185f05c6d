//! One time step (or load increment) of the whole cell:
//! predict -> detect -> solve contact -> correct -> record.
//!
//! Every grain is linear, so its contact-free increment `du_free` comes from
//! one solve with its shared factorisation, and the contact problem is posed
//! on the outer-boundary increments `z` alone:
//! `R(z) = z - b + S f(z) = 0`, with `b` the boundary part of `du_free`, `S`
//! the grains' boundary compliances (block diagonal; the top platen adds one
//! scalar compliance while it is force-driven) and `f` the contact forces.
//! Newton's matrix `I + S U W U^T` (U: one column per active normal or
//! sticking tangential constraint, W their penalties) is inverted with the
//! Woodbury identity: only the small dense `C = W^-1 + U^T S U` is factorised.
//! In dynamic mode a step's later Newton iterations reuse the factorisation
//! of an earlier one, bordered with the terms gained and lost since
//! ([`KeptC`], [`Border`]); in quasi-static mode an iteration reuses it
//! only for the very terms it was made of ([`Reuse`]).
//! The interior is recovered once per step with one more solve per grain.
//! Newton solves for the rows of `z` at the nodes near a contact alone (the
//! step's candidate contacts, found within `0.1 h` at the end of the step
//! before, see [`Candidate`]); the other rows follow from the converged
//! forces, `z = b - S f`, and a detection over every node then checks that
//! no contact was missed.
//! The tangent includes the coupling of sliding friction to the normal gap
//! (a non-symmetric term: `C` is factorised LU from `mu = 0.05`, below that
//! by Cholesky of its symmetric part and one step of refinement; left out
//! at low friction in quasi-static mode) and omits the terms of order
//! `g / l` from the rotation of segment normals, which costs Newton a
//! little of its quadratic convergence, never the answer (the residual is
//! exact).

use std::collections::{BTreeMap, BTreeSet};

use faer::sparse::{SparseColMat, SymbolicSparseColMat};
use faer::MatMut;

use crate::contact::{
    candidate_pairs, consistent, frozen, node_boundary, node_disk, node_wall, return_map, BodyBox, BodyNode, Contact,
    ContactId, Enforcement, FrictionState, Master, STICK_CAP,
};
use crate::error::{Error, Result};
use crate::fem::condensed::BoundaryCompliance;
use crate::fem::sparse::{Cholesky, FactorMemory, SolveWorkspace};
use crate::fem::{GrainStepper, Scheme};
use crate::geometry::{rotate, rotate_sc, Point};

use super::anderson::Anderson;
use super::params::{LinearSolver, SimulationParams};
use super::scene::{Grain, Scene};

/// How the top platen moves during a step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PlatenDrive {
    /// Free vertically under the external force `force_y` (N/m, negative
    /// downwards); horizontally frozen.
    Force {
        /// External vertical force (N/m).
        force_y: f64,
    },
    /// Moved by the prescribed increments (m).
    Prescribed {
        /// Horizontal increment.
        dx: f64,
    },
}

/// What one step did and measured.
#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
pub struct StepReport {
    /// Newton iterations (all augmentations).
    pub newton_iterations: usize,
    /// Augmented-Lagrangian updates.
    pub augmentations: usize,
    /// Horizontal force needed to drive the top platen (N/m).
    pub fx: f64,
    /// Vertical force on the top platen from its driver (N/m).
    pub fy: f64,
    /// Active node contacts at the end.
    pub active_contacts: usize,
    /// Worst penetration over the element size.
    pub max_penetration_rel: f64,
    /// Changes of the active set during the Newton iterations.
    pub active_set_changes: usize,
    /// Largest nodal value of the quasi-static regularisation force
    /// `c M du` on a grain, or `c m du` on the platen (N/m); 0 in dynamic mode.
    pub regularisation_force: f64,
    /// Largest moment of the quasi-static regularisation force `c M du`
    /// about a grain's centre (N m / m); 0 in dynamic mode.
    pub regularisation_moment: f64,
    /// Proximal iterations of a quasi-static increment (0 in dynamic mode).
    pub proximal_iterations: usize,
    /// Times a quasi-static increment was halved after a failure (0 in dynamic mode).
    pub cuts: usize,
    /// Rounds of a solve made again with corrected contact states
    /// (stick/slip, or a frozen normal state) after its Newton iteration
    /// converged; a quasi-static increment's over all its solves.
    pub rounds: usize,
}

/// A contact with its forces at the end of a step.
#[derive(Debug, Clone, Copy)]
pub struct ContactForce {
    /// The kinematics.
    pub contact: Contact,
    /// Normal force (N/m), >= 0.
    pub lambda: f64,
    /// Tangential force (N/m), the force on the slave being `-tau t`.
    pub tau: f64,
    /// Sticking (or frictionless).
    pub stick: bool,
    /// The elastic trial tangential force (N/m).
    pub trial: f64,
}

impl ContactForce {
    /// Its stick/slip state, to freeze.
    fn friction_state(&self) -> FrictionState {
        if self.stick {
            FrictionState::Stick
        } else {
            FrictionState::Slip(self.tau.signum())
        }
    }
}

/// One rank-one term `weight u v^T` of the contact tangent, `u` and `v`
/// sparse over the unknowns with the same pattern (`v = u` but for the
/// coupling of sliding friction to the normal force).
#[derive(Clone, Copy)]
struct Col {
    /// The contact, and whether this is its tangential term (stick).
    id: ContactId,
    tangential: bool,
    idx: [usize; 7],
    val: [f64; 7],
    vval: [f64; 7],
    len: usize,
    weight: f64,
}

impl Col {
    /// The same term of the same contact: the same kind, the same nodes
    /// (the same master segment) and, unless `low` (C from `v` alone,
    /// below `SLIP_COUPLING_MU`), the same symmetry (stick, slide).
    fn same_term(&self, other: &Col, low: bool) -> bool {
        self.id == other.id
            && self.tangential == other.tangential
            && self.idx[..self.len] == other.idx[..other.len]
            && (low || self.symmetric() == other.symmetric())
    }

    /// The same term ([`Col::same_term`]) with the same values, bit for bit.
    fn identical(&self, other: &Col) -> bool {
        let same = |a: &[f64], b: &[f64]| a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits());
        let n = self.len;
        self.same_term(other, true)
            && self.weight.to_bits() == other.weight.to_bits()
            && same(&self.val[..n], &other.val[..n])
            && same(&self.vval[..n], &other.vval[..n])
    }

    /// `v = u`: the term is symmetric.
    fn symmetric(&self) -> bool {
        self.val[..self.len] == self.vval[..self.len]
    }

    /// The term with `u = v` (a sliding contact's normal term without its
    /// friction coupling).
    fn symmetric_part(&self) -> Col {
        Col {
            val: self.vval,
            ..*self
        }
    }
}

/// Persistent state of the step solver across steps.
pub struct StepSolver {
    /// Committed tangential forces by contact (friction history).
    friction: BTreeMap<ContactId, f64>,
    /// Augmented-Lagrangian multipliers by contact.
    multipliers: BTreeMap<ContactId, f64>,
    /// The last converged step's boundary increments `z` (dynamic mode:
    /// the next step's predictor, the boundary moving on at its velocity).
    last_z: Vec<f64>,

    /// The contacts at the end of the last step.
    pub contacts: Vec<ContactForce>,
    /// Quasi-static mode: the regularisation `c` (1/s^2) of the grains' and
    /// the platen's rigid-body modes in the next solve, where it differs
    /// from the factorised `c0` (see [`crate::fem::condensed::RigidModes`]);
    /// `None` takes `c0`. Ignored in dynamic mode.
    pub rigid_regularisation: Option<f64>,
    /// Quasi-static mode: the boundary increments `z` the next solve starts
    /// from (taken by it; `None`: from no increment).
    pub qs_predictor: Option<Vec<f64>>,
    /// Quasi-static mode: the sum of the converged `z` of the solves since
    /// it was set to `Some` (an increment's whole boundary increment).
    pub qs_increment: Option<Vec<f64>>,
    /// Quasi-static mode: the rigid reference of the next solves (each
    /// grain's regularised rigid motion measured from this translation,
    /// the platen's from this move; set by `experiment::advance` for an
    /// increment's first solve). `None`: from no motion.
    pub qs_rigid_reference: Option<RigidMotion>,
    /// Quasi-static mode: the sum of the solves' rigid motions since it was
    /// set to `Some` (an increment's).
    pub qs_rigid_increment: Option<RigidMotion>,
    /// Quasi-static mode: an increment's first solve measures the rigid
    /// regularisation from the last increment's translations (see
    /// `experiment::advance`); `false` (unit tests): from no motion, as up
    /// to version 24.
    pub(crate) predict_rigid: bool,
    /// Quasi-static mode: the next solve's Newton tolerance as a multiple
    /// of the parameters' (1 but while the proximal iteration solves its
    /// repetitions far from equilibrium loosely, see `experiment::advance`).
    /// Ignored in dynamic mode.
    pub newton_tolerance_scale: f64,
    /// Quasi-static mode: the solve commits each contact's elastic trial
    /// tangential force instead of its return-mapped one, so that the next
    /// solve's trial is the increment's whole slip's (the proximal
    /// repetitions of one increment are one backward-Euler step of the
    /// friction law; `experiment::advance` sets it at friction of
    /// `SLIP_COUPLING_MU` and above). Ignored in dynamic mode.
    pub commit_trial: bool,
    /// Quasi-static mode: the contact states are corrected loosely (see
    /// [`LOOSE_ROUND`]); `false` (unit tests) corrects them as the dynamic
    /// mode does, every round solved to the full tolerance.
    loose_states: bool,
    /// Quasi-static mode, below `SLIP_COUPLING_MU` and not frictionless:
    /// the solves hold their contacts' geometry linearised (see
    /// [`Linearised`]); `false` (unit tests) solves every
    /// iterate on the exact geometry, as the dynamic mode does.
    linear_geometry: bool,
    /// The grains' contact-free increments `du_free` of the step, one
    /// column per grain (solved in place from their right-hand sides).
    batch: Batch,
    /// The loaded grains' responses `K_eff^-1 B^T f` to the step's contact
    /// forces, one column each.
    loads: Batch,
    /// The candidate contacts of the next step, found at the end of the
    /// last one (empty: found at the next step's predictor).
    candidates: Vec<Candidate>,
    /// What the factorisations of C keep from one to the next.
    c_memory: CMemory,
    /// The Newton loop's vectors, kept from step to step.
    work: Work,
    /// Quasi-static mode, low friction: the mixing history of the Newton
    /// iterates (cleared whenever the active set changes).
    anderson: Anderson,
    /// Dynamic mode: a step's later Newton iterations solve through the
    /// factorisation of C made in an earlier one, bordered with the terms
    /// the active set gained and lost (see the module docs); quasi-static
    /// mode: an iteration whose terms are bit for bit the last
    /// factorisation's solves through it (`Reuse::Identical`). Default
    /// `true`. `false`: every increment factorises C afresh, as up to
    /// version 16 (dynamic: the same converged steps within the Newton
    /// tolerance; quasi-static: the same numbers bit for bit).
    pub keep_c: bool,
    /// Every Newton iteration made so far, those of solves and steps that
    /// failed and were made again included (see
    /// [`StepSolver::newton_iterations_made`]).
    iterations_made: usize,
}

/// Quasi-static mode: a rigid motion of the packing, each grain's
/// translation (m, in its own frame: the rigid coordinates of its
/// translation modes, `Phi`'s first two columns) and the platen's vertical
/// move (m, force-driven). An increment's sums them over its solves
/// ([`StepSolver::qs_rigid_increment`]); the next increment's first solve
/// measures its rigid regularisation from them, scaled
/// ([`StepSolver::qs_rigid_reference`], see `experiment::advance`).
#[derive(Clone, Debug, PartialEq)]
pub struct RigidMotion {
    pub translations: Vec<[f64; 2]>,
    pub platen_dy: f64,
    /// The increment that made it.
    pub load: IncrementLoad,
}

/// The size of a quasi-static increment, by which the next one scales
/// its rigid reference: the platen's prescribed displacement (m) or the
/// change of its load (N/m).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum IncrementLoad {
    Displacement(f64),
    Force(f64),
}

impl IncrementLoad {
    /// `self / last` where both are of one kind and `self` is at most
    /// twice `last` in its direction (an increment after a cut one's
    /// halves is twice the last); `None` otherwise.
    pub fn ratio(self, last: IncrementLoad) -> Option<f64> {
        let r = match (self, last) {
            (Self::Displacement(a), Self::Displacement(b)) | (Self::Force(a), Self::Force(b)) => a / b,
            (Self::Displacement(_), Self::Force(_)) | (Self::Force(_), Self::Displacement(_)) => return None,
        };
        (r > 0.0 && r <= 2.0).then_some(r)
    }
}

impl RigidMotion {
    /// No motion of `n_grains` grains yet, over an increment of `load`.
    pub fn zero(n_grains: usize, load: IncrementLoad) -> Self {
        RigidMotion {
            translations: vec![[0.0; 2]; n_grains],
            platen_dy: 0.0,
            load,
        }
    }

    /// The motion times `s`.
    pub fn scaled(mut self, s: f64) -> Self {
        self.translations.iter_mut().flatten().for_each(|t| *t *= s);
        self.platen_dy *= s;
        self
    }

    /// Adds `t` to grain `g`'s translation.
    fn add(&mut self, g: usize, t: [f64; 2]) {
        if let Some(tg) = self.translations.get_mut(g) {
            tg[0] += t[0];
            tg[1] += t[1];
        }
    }

    /// `z += Phi_b t` over every grain's condensed DOFs.
    fn shift_boundary(&self, rigid: &crate::fem::condensed::RigidModes, z: &mut [f64]) {
        let nb = rigid.phi_b.len();
        for (t, zg) in self.translations.iter().zip(z.chunks_exact_mut(nb)) {
            for (zi, ph) in zg.iter_mut().zip(&rigid.phi_b) {
                *zi += ph[0] * t[0] + ph[1] * t[1];
            }
        }
    }
}

/// The vectors of a step's Newton loop (over `z` and over the contacts),
/// kept so that an iteration allocates none: the current iterate's
/// evaluation and residual, the trial's, the trial iterate and the
/// increment. An accepted trial swaps places with the current iterate.
#[derive(Default)]
struct Work {
    evaluation: Evaluation,
    ev: Evaluation,
    trial: Vec<f64>,
    r: Vec<f64>,
    rt: Vec<f64>,
    delta: Vec<f64>,
}

/// What the Newton increments keep from one iteration to the next: the
/// last LU analysis of C, the memory of C's Cholesky factors and their
/// solves, and two vectors over `z` (no allocation per iteration).
#[derive(Default)]
struct CMemory {
    lu: LuCache,
    /// The direct path's LU of the global system (see [`DirectLu`]).
    direct_lu: DirectLu,
    factor: FactorMemory,
    ws: SolveWorkspace,
    /// `U w` (or `(U - V) w`) over `z`, and its `S` product.
    u_w: Written,
    s_u_w: Vec<f64>,
    assembly: CAssembly,
    /// The symbolic analysis of the last symmetric C and the pattern it
    /// was made for: the same pattern gets the same analysis. Two
    /// consecutive quasi-static factorisations share their pattern two
    /// times in three (the iterations of a friction round keep their
    /// active set); dynamic ones hardly ever (35 of 845 on 39 peanuts),
    /// where the check costs a comparison of the two patterns.
    chol_analysis: Option<(Pattern, crate::fem::sparse::Symbolic)>,
    /// The last factorised C, for the iterations after (dynamic mode).
    kept: Option<KeptC>,
    /// A dropped kept C's memory (its vectors, their capacity), which the
    /// next factorisation fills afresh: no use as a factorisation.
    spare: Option<KeptC>,
    /// A later iteration's C through the kept one's factorisation.
    border: Border,
    /// Increments that factorised afresh (see [`StepSolver::factorisations`]).
    factorisations: usize,
}

/// The assembly of C's scratch (see [`tangent_increment`]).
#[derive(Default)]
struct CAssembly {
    /// The blocks each column touches.
    keys: Vec<[usize; 3]>,
    /// Each column's position in the elimination order.
    pos: Vec<usize>,
    /// Each block's parts of columns, in elimination order.
    parts: Vec<Vec<Part>>,
    /// Each column's parts: (block, index in its list), and how many.
    part_of: Vec<([(usize, usize); 3], usize)>,
    /// A column's entries from each of its blocks.
    runs: [Vec<(usize, f64)>; 3],
    /// C's compressed columns (column pointers, row indices, values).
    csc: (Vec<usize>, Vec<usize>, Vec<f64>),
    /// The last order of the column groups (see [`c_ordering`]).
    group_order: Option<GroupOrder>,
}

/// An elimination order of C's column groups and what it was made for.
struct GroupOrder {
    /// Made on the squared graph (for LU).
    squared: bool,
    /// The groups' blocks, in the order their first columns came.
    groups: Vec<[usize; 3]>,
    /// The groups in elimination order.
    order: Vec<usize>,
}

/// The sparsity pattern a kept analysis was made for ([`LuCache`],
/// [`DirectLu`], `CMemory::chol_analysis`): the same pattern gets the
/// same analysis.
#[derive(Default)]
struct Pattern {
    col_ptr: Vec<usize>,
    row_idx: Vec<usize>,
}

impl Pattern {
    fn of(sym: faer::sparse::SymbolicSparseColMatRef<'_, usize>) -> Self {
        Pattern {
            col_ptr: sym.col_ptr().to_vec(),
            row_idx: sym.row_idx().to_vec(),
        }
    }

    /// Whether `sym` has this pattern.
    fn is(&self, sym: faer::sparse::SymbolicSparseColMatRef<'_, usize>) -> bool {
        self.col_ptr == sym.col_ptr() && self.row_idx == sym.row_idx()
    }

    /// Made `sym`'s pattern, in this one's memory.
    fn set(&mut self, sym: faer::sparse::SymbolicSparseColMatRef<'_, usize>) {
        self.col_ptr.clear();
        self.col_ptr.extend_from_slice(sym.col_ptr());
        self.row_idx.clear();
        self.row_idx.extend_from_slice(sym.row_idx());
    }
}

/// The LU factorisation of a non-symmetric C (friction at or above
/// `SLIP_COUPLING_MU`), assembled in the elimination order of
/// [`c_ordering`] (C's pattern is structurally symmetric: two columns
/// couple where they share a grain, whatever the friction), factorised
/// supernodal with partial pivoting in that column order (faer's COLAMD
/// ordering, made afresh for each pattern, was 11 % of a 39-grain run at
/// `mu_p = 0.5`). Its symbolic part is kept with the pattern it was made
/// for and reused while C keeps that pattern (a contact's tangential
/// column has the same entries whether it sticks or slides), with the
/// numeric part's storage and the scratch. A cache only: the same
/// pattern gets the same analysis.
#[derive(Default)]
struct LuCache(Option<LuAnalysis>);

/// A symbolic supernodal LU factorisation, the pattern it was made for,
/// and the numeric storage and scratch that go with it.
struct LuAnalysis {
    pattern: Pattern,
    symbolic: faer::sparse::linalg::lu::supernodal::SymbolicSupernodalLu<usize>,
    numeric: faer::sparse::linalg::lu::supernodal::SupernodalLu<usize, f64>,
    /// The identity column order (forward and inverse), and the row
    /// pivoting's order.
    identity: Vec<usize>,
    row_perm: (Vec<usize>, Vec<usize>),
    /// The transpose's values (faer's numeric LU reads both), on the
    /// same pattern (C's is structurally symmetric), and where each of
    /// the matrix's values goes in them.
    t_val: Vec<f64>,
    t_pos: Vec<usize>,
    scratch: faer::dyn_stack::MemBuffer,
    /// The solves' scratch, and how many right-hand sides it fits.
    multi: Option<(usize, faer::dyn_stack::MemBuffer)>,
}

impl LuCache {
    /// Solves `a x = b` in place (`x` holds `b`) by partial-pivoting LU,
    /// `a`'s columns eliminated in their own order.
    #[cfg(test)]
    fn solve(&mut self, a: &SparseColMat<usize, f64>, x: &mut [f64]) -> Result<()> {
        self.factorize(a)?;
        self.solve_many(x, 1);
        Ok(())
    }

    /// Solves with the last factorisation for the `k` right-hand sides in
    /// `x` (column-major, `n x k`), in place.
    fn solve_many(&mut self, x: &mut [f64], k: usize) {
        use faer::dyn_stack::{MemBuffer, MemStack};
        use faer::perm::PermRef;
        use faer::sparse::linalg::lu::supernodal;
        let c = self.0.as_mut().expect("factorised first");
        let n = c.identity.len();
        if c.multi.as_ref().is_none_or(|(cap, _)| *cap < k) {
            let req = supernodal::solve_in_place_scratch::<usize, f64>(n, k, faer::Par::Seq);
            c.multi = Some((k, MemBuffer::new(req)));
        }
        let (_, buf) = c.multi.as_mut().expect("made above");
        let perm = PermRef::new_checked(&c.identity, &c.identity, n);
        c.numeric.solve_in_place_with_conj(
            PermRef::new_checked(&c.row_perm.0, &c.row_perm.1, n),
            perm,
            faer::Conj::No,
            MatMut::from_column_major_slice_mut(&mut x[..n * k], n, k),
            faer::Par::Seq,
            MemStack::new(buf),
        );
    }

    /// Factorises `a` (its columns eliminated in their own order) for
    /// [`LuCache::solve_many`].
    fn factorize(&mut self, a: &SparseColMat<usize, f64>) -> Result<()> {
        use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
        use faer::perm::PermRef;
        use faer::sparse::linalg::{lu::supernodal, qr};
        let sym = a.symbolic();
        let n = a.ncols();
        if !self.0.as_ref().is_some_and(|c| c.pattern.is(sym)) {
            let identity: Vec<usize> = (0..n).collect();
            let perm = PermRef::new_checked(&identity, &identity, n);
            let nnz = sym.row_idx().len();
            let mut buf = MemBuffer::new(StackReq::any_of(&[
                qr::col_etree_scratch::<usize>(n, n),
                qr::postorder_scratch::<usize>(n),
                // column_counts_ata's (5 n + n rows).
                StackReq::new::<usize>(6 * n),
                supernodal::factorize_supernodal_symbolic_lu_scratch::<usize>(n, n),
            ]));
            let stack = MemStack::new(&mut buf);
            let (cp, ri) = (sym.col_ptr(), sym.row_idx());
            // Entry (i, j) of the transpose is (j, i), met in column i's
            // list in the order of j: one cursor per column.
            let mut t_pos = vec![0usize; nnz];
            let mut next = cp[..n].to_vec();
            for j in 0..n {
                for p in cp[j]..cp[j + 1] {
                    let i = ri[p];
                    if next[i] >= cp[i + 1] || ri[next[i]] != j {
                        return Err(Error::Numerical(format!(
                            "the contact matrix C is not structurally symmetric (entry ({i}, {j}) without ({j}, {i}))"
                        )));
                    }
                    t_pos[p] = next[i];
                    next[i] += 1;
                }
            }
            let mut etree = vec![0usize; n];
            let mut post = vec![0usize; n];
            let mut col_counts = vec![0usize; n];
            let mut min_col = vec![0usize; n];
            let etree = qr::col_etree(sym, Some(perm), &mut etree, stack);
            qr::postorder(&mut post, etree, stack);
            qr::column_counts_ata(&mut col_counts, &mut min_col, sym, Some(perm), etree, &post, stack);
            let symbolic = supernodal::factorize_supernodal_symbolic_lu(
                sym,
                Some(perm),
                &min_col,
                etree,
                &col_counts,
                stack,
                Default::default(),
            )
            .map_err(|e| Error::Numerical(format!("symbolic LU of the contact matrix C ({e:?})")))?;
            let req = StackReq::any_of(&[
                StackReq::new::<usize>(n),
                supernodal::factorize_supernodal_numeric_lu_scratch::<usize, f64>(&symbolic, Default::default()),
            ]);
            self.0 = Some(LuAnalysis {
                pattern: Pattern::of(sym),
                symbolic,
                numeric: supernodal::SupernodalLu::new(),
                identity,
                row_perm: (vec![0; n], vec![0; n]),
                t_val: vec![0.0; nnz],
                t_pos,
                scratch: MemBuffer::new(req),
                multi: None,
            });
        }
        let c = self.0.as_mut().expect("made above");
        let perm = PermRef::new_checked(&c.identity, &c.identity, n);
        for (&p, &v) in c.t_pos.iter().zip(a.val()) {
            c.t_val[p] = v;
        }
        let at = faer::sparse::SparseColMatRef::new(sym, &c.t_val);
        supernodal::factorize_supernodal_numeric_lu(
            &mut c.row_perm.0,
            &mut c.row_perm.1,
            &mut c.numeric,
            a.as_ref(),
            at,
            perm,
            &c.symbolic,
            faer::Par::Seq,
            MemStack::new(&mut c.scratch),
            Default::default(),
        )
        .map_err(|e| Error::Numerical(format!("contact matrix C is singular ({e:?})")))?;
        Ok(())
    }
}

/// The direct path's sparse LU of its global system (`--solver direct`,
/// non-symmetric: the friction coupling factored exactly), faer's own
/// (COLAMD order, its choice of simplicial or supernodal), as a fresh
/// `sp_lu` makes it, but with the symbolic factorisation kept for the
/// pattern it was made for (which changes only with the contacts), and
/// the numeric storage and scratch kept from one factorisation to the
/// next: the same factors bit for bit, without the COLAMD order, the
/// analysis and the allocations of every iteration (a third of a
/// one-grain direct run before).
#[derive(Default)]
struct DirectLu(Option<DirectLuAnalysis>);

struct DirectLuAnalysis {
    pattern: Pattern,
    symbolic: faer::sparse::linalg::lu::SymbolicLu<usize>,
    numeric: faer::sparse::linalg::lu::NumericLu<usize, f64>,
    scratch: faer::dyn_stack::MemBuffer,
    /// The right-hand-side columns the scratch was sized for.
    rhs: usize,
}

impl DirectLu {
    /// Solves `a x = b` in place for the `k` columns of `x` (column-major,
    /// `x` holds `b`).
    fn solve(&mut self, a: &SparseColMat<usize, f64>, x: &mut [f64], k: usize, what: &str) -> Result<()> {
        use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
        use faer::sparse::linalg::lu;
        let sym = a.symbolic();
        if !self.0.as_ref().is_some_and(|c| c.pattern.is(sym)) {
            let symbolic = lu::factorize_symbolic_lu(sym, Default::default())
                .map_err(|e| Error::Numerical(format!("symbolic LU of the {what} ({e:?})")))?;
            self.0 = Some(DirectLuAnalysis {
                pattern: Pattern::of(sym),
                symbolic,
                numeric: lu::NumericLu::new(),
                scratch: MemBuffer::new(StackReq::empty()),
                rhs: 0,
            });
        }
        let c = self.0.as_mut().expect("made above");
        if c.rhs < k {
            c.scratch = MemBuffer::new(StackReq::any_of(&[
                c.symbolic
                    .factorize_numeric_lu_scratch::<f64>(faer::Par::Seq, Default::default()),
                c.symbolic.solve_in_place_scratch::<f64>(k, faer::Par::Seq),
            ]));
            c.rhs = k;
        }
        let n = x.len() / k;
        let factors = c
            .symbolic
            .factorize_numeric_lu(
                &mut c.numeric,
                a.as_ref(),
                faer::Par::Seq,
                MemStack::new(&mut c.scratch),
                Default::default(),
            )
            .map_err(|e| Error::Numerical(format!("{what} is singular ({e:?})")))?;
        factors.solve_in_place_with_conj(
            faer::Conj::No,
            MatMut::from_column_major_slice_mut(x, n, k),
            faer::Par::Seq,
            MemStack::new(&mut c.scratch),
        );
        Ok(())
    }
}

/// A [`Batch`]'s tiles: eight rows of eight columns (a cache line of each
/// row) moved between the rows and the staging copy at a time; a batch of
/// at least one tile is solved row by row, its rows padded to whole tiles.
const GROUP: usize = 8;

/// Several right-hand sides solved together with one factorisation, kept
/// across steps, each in the factor's own order
/// ([`Cholesky::factor_position`]). They come in and go out column by
/// column through a staging copy (the grains' vectors are put in and out of
/// the factor's order there). A batch of [`GROUP`] columns or more is
/// solved row by row (`n x k`, the `k` values of a row contiguous, by
/// [`Cholesky::forward_rows`] and [`Cholesky::backward_rows`]), moved to
/// and from the rows by tiles; a smaller one, where that solve is no faster
/// (one to seven grains), by faer's column-major solve in the staging copy
/// itself.
///
/// A step solves the grains' contact-free increments (`K_eff^-1 r`) and,
/// once Newton has the contact forces, their response (`K_eff^-1 B^T f`).
/// By rows it makes three passes over the whole factor, not four: the
/// free increments' forward pass ([`Batch::solve_staged`]), their outer
/// boundary's values from a backward pass over the boundary's reach alone
/// ([`Batch::free_boundary`]), the loads' forward pass over the reach
/// ([`Batch::solve_boundary_loads`]), and one backward pass of the
/// difference ([`Batch::stage_out`]): `du = L^-T (L^-1 r - L^-1 B^T f)`.
#[derive(Default)]
struct Batch {
    /// The columns row by row (a batch solved by rows).
    x: Vec<f64>,
    /// Columns.
    m: usize,
    /// Columns with the padding: the rows' length.
    k: usize,
    /// The columns one after the other.
    staged: Vec<f64>,
    ws: SolveWorkspace,
}

impl Batch {
    /// Room for `k` columns (of the factor's size), their values left to
    /// be set ([`Batch::staged_mut`] or [`Batch::set_boundary`]).
    fn columns(&mut self, factor: &Cholesky, m: usize) {
        // A batch solved by rows is padded to whole tiles (the solve's
        // lanes then full vectors), the padding zero: made so when the
        // rows are (re)made, and kept so, since nothing sets it and the
        // solve of zero is zero.
        let n = factor.n();
        let k = if m >= GROUP { m.div_ceil(GROUP) * GROUP } else { m };
        if (self.m, self.k) != (m, k) {
            self.x.clear();
        }
        (self.m, self.k) = (m, k);
        self.staged.resize(n * k, 0.0);
        if self.by_rows() {
            self.x.resize(n * k, 0.0);
        }
    }

    fn by_rows(&self) -> bool {
        self.k >= GROUP
    }

    /// Column `c` of the staging copy, to fill.
    fn staged_mut(&mut self, factor: &Cholesky, c: usize) -> &mut [f64] {
        let n = factor.n();
        &mut self.staged[c * n..(c + 1) * n]
    }

    /// Column `c` (after [`Batch::stage_out`]).
    fn staged(&self, factor: &Cholesky, c: usize) -> &[f64] {
        let n = factor.n();
        &self.staged[c * n..(c + 1) * n]
    }

    /// Where the columns are solved: the rows, or the staging copy (a
    /// batch solved in place).
    fn values(&self) -> &[f64] {
        if self.by_rows() {
            &self.x
        } else {
            &self.staged
        }
    }

    /// [`Batch::values`], to write.
    fn values_mut(&mut self) -> &mut [f64] {
        if self.by_rows() {
            &mut self.x
        } else {
            &mut self.staged
        }
    }

    /// Zeroes every column (to be set entry by entry, [`Batch::set_boundary`]).
    fn zero(&mut self) {
        self.values_mut().fill(0.0);
    }

    /// Where column `c`'s entry at factor row `i` is in [`Batch::values`].
    #[inline]
    fn index(&self, n: usize, c: usize, i: usize) -> usize {
        match self.by_rows() {
            true => i * self.k + c,
            false => c * n + i,
        }
    }

    /// Sets every column's entries at the matrix's rows `dofs` from the
    /// boundary vector `x` (column `c`'s from its block `x[nb c..nb (c +
    /// 1)]`, `nb = dofs.len()`), after [`Batch::zero`], instead of the
    /// staging copy; whether any was not zero. Row by row: by rows, the
    /// columns' entries of one row are contiguous.
    fn set_boundary(&mut self, factor: &Cholesky, dofs: &[usize], x: &[f64]) -> bool {
        let (nb, n) = (dofs.len(), factor.n());
        let mut any = false;
        for (j, &d) in dofs.iter().enumerate() {
            let i = factor.factor_position(d);
            for c in 0..self.m {
                let v = x[nb * c + j];
                if v != 0.0 {
                    let at = self.index(n, c, i);
                    self.values_mut()[at] = v;
                    any = true;
                }
            }
        }
        any
    }

    /// Every column's solved entries at the matrix's rows `dofs` into the
    /// boundary vector `out` (as [`Batch::set_boundary`] reads it).
    fn get_boundary(&self, factor: &Cholesky, dofs: &[usize], out: &mut [f64]) {
        let (nb, n) = (dofs.len(), factor.n());
        let values = self.values();
        for (j, &d) in dofs.iter().enumerate() {
            let i = factor.factor_position(d);
            for c in 0..self.m {
                out[nb * c + j] = values[self.index(n, c, i)];
            }
        }
    }

    /// Solves the columns of the staging copy in place; by rows, moved to
    /// the rows first, by tiles, and solved forward alone (the backward
    /// pass is [`Batch::stage_out`]'s, of the difference with the loads).
    fn solve_staged(&mut self, factor: &Cholesky) {
        if !self.by_rows() {
            return self.solve(factor);
        }
        let (m, k, n) = (self.m, self.k, factor.n());
        let (x, st) = (&mut self.x, &self.staged);
        for i0 in (0..n).step_by(GROUP) {
            let i1 = (i0 + GROUP).min(n);
            for c in 0..m {
                for (i, v) in (i0..i1).zip(&st[c * n + i0..c * n + i1]) {
                    x[i * k + c] = *v;
                }
            }
        }
        factor.forward_rows(&mut self.x[..n * k], k, None);
    }

    /// The solved columns' values at the outer-boundary DOFs `b.dofs` into
    /// `out` (as [`Batch::get_boundary`]). By rows, where the batch holds
    /// forward values ([`Batch::solve_staged`], [`Batch::solve_boundary_loads`]),
    /// from a backward pass over the boundary's reach alone, in place
    /// (`b.reach`: the boundary's rows, and every row their solution
    /// reads; the rows outside it neither read nor written).
    fn boundary_values(&mut self, factor: &Cholesky, b: &BoundaryCompliance, out: &mut [f64]) {
        if self.by_rows() {
            let k = self.k;
            factor.backward_rows(&mut self.x, k, Some(&b.reach));
        }
        self.get_boundary(factor, &b.dofs, out);
    }

    /// [`Batch::boundary_values`] of the free columns, leaving them as
    /// they are for [`Batch::stage_out`]: by rows, made on a copy of the
    /// reached rows in `scratch`, another batch of the factor.
    fn free_boundary(&self, factor: &Cholesky, b: &BoundaryCompliance, scratch: &mut Batch, out: &mut [f64]) {
        if !self.by_rows() {
            return self.get_boundary(factor, &b.dofs, out);
        }
        scratch.columns(factor, self.m);
        let k = self.k;
        for r in b.reach.rows() {
            scratch.x[r.start * k..r.end * k].copy_from_slice(&self.x[r.start * k..r.end * k]);
        }
        scratch.boundary_values(factor, b, out);
    }

    /// Solves the columns of a batch solved in place (fewer than
    /// [`GROUP`]) where they are: forward and backward by faer. A batch by
    /// rows makes its passes where the step needs them.
    fn solve(&mut self, factor: &Cholesky) {
        assert!(!self.by_rows(), "a batch by rows is solved pass by pass");
        let n = factor.n();
        if self.k > 0 {
            factor.solve_many_in_factor_order(&mut self.staged[..n * self.k], self.k, &mut self.ws)
        }
    }

    /// The solved columns, less `minus`'s (the boundary loads' batch, of
    /// the same shape, after [`Batch::solve_boundary_loads`]) if given,
    /// into the staging copy. By rows, where both hold forward values
    /// (`minus`'s non-zero on the rows of `reach` alone), the difference
    /// is taken there and solved backward, then moved out by tiles.
    fn stage_out(&mut self, factor: &Cholesky, minus: Option<&Batch>, reach: &crate::fem::sparse::Reach) {
        let (m, k, n) = (self.m, self.k, factor.n());
        if !self.by_rows() {
            if let Some(b) = minus {
                for (a, l) in self.staged[..n * m].iter_mut().zip(&b.staged) {
                    *a -= l;
                }
            }
            return;
        }
        if let Some(b) = minus {
            for r in reach.rows() {
                let rows = r.start * k..r.end * k;
                for (a, l) in self.x[rows.clone()].iter_mut().zip(&b.x[rows]) {
                    *a -= l;
                }
            }
        }
        factor.backward_rows(&mut self.x[..n * k], k, None);
        let (x, st) = (&self.x, &mut self.staged);
        for i0 in (0..n).step_by(GROUP) {
            let i1 = (i0 + GROUP).min(n);
            for c in 0..m {
                let out = &mut st[c * n + i0..c * n + i1];
                (i0..i1).zip(out).for_each(|(i, o)| *o = x[i * k + c]);
            }
        }
    }

    /// `K_eff^-1 B^T x` for every grain (column `g` for grain `g`'s block
    /// of the boundary vector `x`, `b.dofs.len()` values per grain, `b`
    /// the design's boundary compliance), solved at once; whether any
    /// block was loaded (if none, nothing is solved and the columns are
    /// zero). By rows, only the forward pass, over the boundary's reach
    /// alone: the reached rows are zeroed, the loads set, and
    /// [`Batch::stage_out`] takes them from there (the rows outside the
    /// reach hold whatever an earlier use left).
    fn solve_boundary_loads(&mut self, factor: &Cholesky, b: &BoundaryCompliance, x: &[f64], n_grains: usize) -> bool {
        self.columns(factor, n_grains);
        let (by_rows, k) = (self.by_rows(), self.k);
        match by_rows {
            true => b
                .reach
                .rows()
                .iter()
                .for_each(|r| self.x[r.start * k..r.end * k].fill(0.0)),
            false => self.zero(),
        }
        let loaded = self.set_boundary(factor, &b.dofs, x);
        match (loaded, by_rows) {
            (true, true) => factor.forward_rows(&mut self.x, k, Some(&b.reach)),
            (true, false) => self.solve(factor),
            (false, _) => {}
        }
        loaded
    }
}

struct Frame<'a> {
    scene: &'a Scene,
    params: &'a SimulationParams,
    n_outer: usize,
    n_grains: usize,
    platen_free: bool,
    dx_platen: f64,
    eps_n: f64,
    /// The reference linear algebra (`LinearSolver::Direct`).
    direct: bool,
    /// `(c0, c)`: the factorised and the rigid modes' regularisation
    /// (quasi-static mode; `(0, 0)` in dynamic mode).
    c_rigid: (f64, f64),
    pairs: Vec<(usize, usize)>,
    disks: Vec<(usize, Master)>,
    walls: Vec<(usize, Master)>,
    start_pos: Vec<Point>,
    /// The node contacts the Newton iterates look for (see [`Candidate`]).
    candidates: Vec<Candidate>,
    /// The outer nodes of the candidates (grain-major, `n_outer` per
    /// grain): the only rows of `z` Newton solves for (see [`mark_near`]).
    near: Vec<bool>,
    /// Per grain: the condensed DOFs of its near nodes (two per node), as
    /// ascending ranges.
    near_rows: Vec<Vec<std::ops::Range<usize>>>,
    /// A grain's condensed DOFs, all of them.
    all_rows: std::ops::Range<usize>,
}

/// A node contact the Newton iterates of a step look for: a slave node
/// against a master, with the master segment to search around (0 for a
/// disk or a wall). The candidates of a step are the contacts with a gap
/// below `NEAR_GAP_REL h` at the end of the step before, over every node;
/// a detection over every node at the converged increments checks that
/// none is missing (see [`escaped`]).
#[derive(Debug, Clone, Copy)]
struct Candidate {
    id: ContactId,
    segment: usize,
}

/// A grain's current centre (the mean of its outer nodes), reach (its
/// farthest outer node plus the detection band: only slave nodes within it
/// can touch the grain, however it deforms) and
/// rigid rotation (the outer boundary's mean rotation in the grain's frame,
/// which the segment guess must follow: a grain rolls freely where nothing
/// resists it, and a guess off by more than two segments finds a wrong one).
#[derive(Clone, Copy)]
struct Geometry {
    centre: Point,
    reach: f64,
    rotation: f64,
}

impl Frame<'_> {
    /// `1/c - 1/c0`: the extra compliance of every grain's rigid modes
    /// (quasi-static mode); 0 in dynamic mode or where `c = c0`.
    fn alpha_rigid(&self) -> f64 {
        rigid_alpha(self.c_rigid)
    }
    /// Grain `g`'s condensed DOFs in `rows`, as ascending ranges.
    fn runs(&self, g: usize, rows: Rows) -> &[std::ops::Range<usize>] {
        match rows {
            Rows::Near => &self.near_rows[g],
            Rows::All => std::slice::from_ref(&self.all_rows),
        }
    }
    fn nz(&self) -> usize {
        2 * self.n_outer * self.n_grains + usize::from(self.platen_free)
    }
    /// The rows of `z` Newton solves for, as ascending ranges: the near
    /// nodes' (see [`set_rows`]) and the platen's when it is free. A
    /// residual, a Newton increment and an `S` product on [`Rows::Near`]
    /// are zero on the others, and the iterates of a solve are equal
    /// there: what runs over a Newton vector runs over these rows alone.
    fn near_ranges(&self) -> impl Iterator<Item = std::ops::Range<usize>> + '_ {
        let nb = 2 * self.n_outer;
        let zp = self.zp();
        (self.near_rows.iter().enumerate())
            .flat_map(move |(g, rows)| rows.iter().map(move |r| nb * g + r.start..nb * g + r.end))
            .chain(self.platen_free.then_some(zp..zp + 1))
    }
    /// The largest magnitude of a vector over `z` that is zero off the
    /// near rows ([`Frame::near_ranges`]).
    fn near_norm(&self, v: &[f64]) -> f64 {
        #[cfg(test)]
        self.assert_near_only(v);
        self.near_ranges().fold(0.0, |m, r| m.max(inf_norm(&v[r])))
    }
    /// Unit tests: `v` is zero off the near rows.
    #[cfg(test)]
    fn assert_near_only(&self, v: &[f64]) {
        let mut near = vec![false; v.len()];
        self.near_ranges().flatten().for_each(|i| near[i] = true);
        let off = v.iter().zip(&near).position(|(x, n)| !n && *x != 0.0);
        assert!(off.is_none(), "a Newton vector not zero off the near rows, at {off:?}");
    }
    fn zp(&self) -> usize {
        2 * self.n_outer * self.n_grains
    }
    fn node_pos(&self, z: &[f64], g: usize, k: usize) -> Point {
        let o = 2 * (g * self.n_outer + k);
        self.scene.grains[g].position(&self.scene.design, k, [z[o], z[o + 1]])
    }

    /// Outer node `k` of grain `g` at boundary increments `z`: a near
    /// node's position as the detection found it in `pos`, another's made.
    fn near_node_pos(&self, z: &[f64], pos: &[Point], g: usize, k: usize) -> Point {
        let i = g * self.n_outer + k;
        match self.near[i] {
            true => pos[i],
            false => self.node_pos(z, g, k),
        }
    }

    /// Where a contact's node is at boundary increments `z`: a grain's
    /// node ([`Frame::near_node_pos`]), the top platen's displacement in
    /// the step, the origin for a fixed body.
    fn contact_node_pos(&self, z: &[f64], pos: &[Point], node: BodyNode) -> Point {
        match node {
            BodyNode::Grain { grain, pos: k } => self.near_node_pos(z, pos, grain as usize, k as usize),
            BodyNode::TopPlaten => [self.dx_platen, if self.platen_free { z[self.zp()] } else { 0.0 }],
            BodyNode::Fixed => [0.0; 2],
        }
    }

    /// The positions of contact `c`'s nodes (see [`Frame::contact_node_pos`]; zero past its `n_nodes`).
    fn contact_nodes_pos(&self, z: &[f64], pos: &[Point], c: &Contact) -> [Point; 3] {
        std::array::from_fn(|k| match k < c.n_nodes {
            true => self.contact_node_pos(z, pos, c.nodes[k]),
            false => [0.0; 2],
        })
    }
}

/// The history a step changes in a [`StepSolver`], kept to undo steps
/// (a quasi-static increment cut back, [`StepSolver::restore`]).
#[derive(Clone)]
pub struct Checkpoint {
    friction: BTreeMap<ContactId, f64>,
    multipliers: BTreeMap<ContactId, f64>,
    last_z: Vec<f64>,
    contacts: Vec<ContactForce>,
    candidates: Vec<Candidate>,
}

impl Default for StepSolver {
    fn default() -> Self {
        Self::new()
    }
}

impl StepSolver {
    /// A solver with no history.
    ///
    /// Sets faer's global parallelism to sequential: metagrain runs jobs in
    /// parallel (one per core), never one job on several threads, and
    /// faer's default thread pool otherwise spins (`sched_yield`) in every
    /// factorisation of the small contact matrix (8 % of a 39-grain run).
    pub fn new() -> Self {
        faer::set_global_parallelism(faer::Par::Seq);
        StepSolver {
            friction: BTreeMap::new(),
            multipliers: BTreeMap::new(),
            last_z: Vec::new(),

            contacts: Vec::new(),
            rigid_regularisation: None,
            qs_predictor: None,
            qs_increment: None,
            qs_rigid_reference: None,
            qs_rigid_increment: None,
            predict_rigid: true,
            newton_tolerance_scale: 1.0,
            commit_trial: false,
            batch: Batch::default(),
            loads: Batch::default(),
            candidates: Vec::new(),
            c_memory: CMemory::default(),
            work: Work::default(),
            anderson: Anderson::new(QS_ANDERSON_DEPTH),
            keep_c: true,
            loose_states: true,
            linear_geometry: true,
            iterations_made: 0,
        }
    }

    /// Every Newton iteration this solver has made: the reports' counts
    /// and those of the attempts that failed and were made again (a
    /// quasi-static solve retried at a higher regularisation, an
    /// increment or a step cut in halves), which no report counts. Kept
    /// through [`StepSolver::restore`].
    pub fn newton_iterations_made(&self) -> usize {
        self.iterations_made
    }

    /// The Newton increments so far that factorised their linear system
    /// (C, or the direct path's global system) afresh.
    pub fn factorisations(&self) -> usize {
        self.c_memory.factorisations
    }

    /// `(c0, c)`: the factorised regularisation and the rigid modes' one
    /// for the next solve (quasi-static; `(0, 0)` in dynamic mode).
    fn rigid_c(&self, scheme: Scheme) -> (f64, f64) {
        match scheme {
            Scheme::QuasiStatic {
                regularisation_per_s2: c0,
            } => (c0, self.rigid_regularisation.unwrap_or(c0)),
            Scheme::Newmark { .. } => (0.0, 0.0),
        }
    }

    /// Commits the last solve's return-mapped tangential forces (the end
    /// of a quasi-static increment whose solves committed trial forces).
    pub fn commit_friction_forces(&mut self) {
        self.friction = self.contacts.iter().map(|c| (c.contact.id, c.tau)).collect();
    }

    /// The history the next steps will change.
    pub fn checkpoint(&self) -> Checkpoint {
        Checkpoint {
            friction: self.friction.clone(),
            multipliers: self.multipliers.clone(),
            last_z: self.last_z.clone(),
            contacts: self.contacts.clone(),
            candidates: self.candidates.clone(),
        }
    }

    /// Back to a checkpoint's history (the scene's state is the caller's to
    /// restore); no quasi-static predictor, rigid reference or increment
    /// pending.
    pub fn restore(&mut self, c: Checkpoint) {
        self.friction = c.friction;
        self.multipliers = c.multipliers;
        self.last_z = c.last_z;
        self.contacts = c.contacts;
        self.candidates = c.candidates;
        self.qs_predictor = None;
        self.qs_increment = None;
        self.qs_rigid_reference = None;
        self.qs_rigid_increment = None;
    }

    /// Advances the scene by one step with the platen driven by `drive`.
    /// `label` names the step in a failure's diagnostic.
    pub fn step(
        &mut self,
        scene: &mut Scene,
        params: &SimulationParams,
        drive: PlatenDrive,
        label: &str,
    ) -> Result<StepReport> {
        let n_outer = scene.design.n_outer();
        let n_grains = scene.grains.len();
        let model = scene.design.model.clone();
        let factor = scene.design.factor.clone();
        // A kept C serves the iterations of the step it was made in (kept
        // from the step before, the first iteration of a step needed more
        // iterations than it saved factorisations: 39 peanuts 2431 Newton
        // iterations against 2270).
        self.c_memory.drop_kept();
        // Predict: each grain's contact-free increment, all grains' solves
        // at once (one pass over the shared factor for every right-hand side).
        {
            let mut stepper = GrainStepper::new(&model, &factor);
            let n = model.n_dofs();
            let zero = vec![0.0; n];
            self.batch.columns(&factor.cholesky, n_grains);
            for (g, grain) in scene.grains.iter().enumerate() {
                let rhs = match &grain.prepared {
                    Some(p) => p.rhs.as_slice(),
                    None => stepper.effective_rhs(&grain.state, &zero),
                };
                factor
                    .cholesky
                    .to_factor_order(rhs, self.batch.staged_mut(&factor.cholesky, g));
            }
            self.batch.solve_staged(&factor.cholesky);
        }
        let scene_ref: &Scene = scene;
        let (platen_free, dx_platen) = match drive {
            PlatenDrive::Force { .. } => (true, 0.0),
            PlatenDrive::Prescribed { dx } => (false, dx),
        };
        let h = params.mesh.size_m;
        // Quasi-static: the rigid modes' regularisation of this solve, and
        // its Newton tolerance (a fraction of the element size).
        let (c0, c_rigid) = self.rigid_c(factor.scheme);
        let tolerance_rel = match factor.scheme {
            Scheme::QuasiStatic { .. } => params.newton.tolerance_rel * self.newton_tolerance_scale,
            Scheme::Newmark { .. } => params.newton.tolerance_rel,
        };
        let mut frame = Frame {
            scene: scene_ref,
            params,
            n_outer,
            n_grains,
            platen_free,
            dx_platen,
            eps_n: frame_eps(params),
            direct: params.newton.linear_solver == LinearSolver::Direct,
            c_rigid: (c0, c_rigid),

            pairs: Vec::new(),
            disks: Vec::new(),
            walls: Vec::new(),
            start_pos: Vec::with_capacity(n_grains * n_outer),
            candidates: Vec::new(),
            near: Vec::new(),
            near_rows: Vec::new(),
            all_rows: 0..2 * n_outer,
        };
        let nz = frame.nz();
        let zero_z = vec![0.0; nz];
        for g in 0..n_grains {
            for k in 0..n_outer {
                frame.start_pos.push(frame.node_pos(&zero_z, g, k));
            }
        }
        // b: the contact-free boundary increments; the platen's own compliance.
        let mut b = vec![0.0; nz];
        let compliance = &scene_ref.design.compliance;
        (self.batch).free_boundary(&factor.cholesky, compliance, &mut self.loads, &mut b);
        let mut s_platen = 0.0;
        if let PlatenDrive::Force { force_y } = drive {
            let p = &scene_ref.platen;
            let (m, c) = (p.mass_kg_m, p.damping_n_s_m2);
            let (k_p, rhs) = match factor.scheme.newmark_rule() {
                // m a + c v = F + f, average acceleration:
                // (4 m / dt^2 + 2 c / dt) dy = F + f + m (4 v / dt + a) + c v
                // (NewmarkRule's in general).
                Some(rule) => (rule.effective_mass(m, c), rule.step_force(force_y, m, c, p.vy, p.ay)),
                None => (c_rigid * m, force_y),
            };
            s_platen = 1.0 / k_p;
            b[frame.zp()] = rhs / k_p;
        }
        // Quasi-static: the rigid modes' regularisation `c M P (du - Phi t)`
        // measured from the reference translation `t`: its right-hand side
        // `c M Phi t` moves the contact-free increment by `A^-1 c M Phi t =
        // Phi t` exactly (`A Phi = c M Phi`); the platen's alike.
        let dynamic = matches!(factor.scheme, Scheme::Newmark { .. });
        let reference = self.qs_rigid_reference.clone().filter(|_| !dynamic);
        if let Some(reference) = &reference {
            reference.shift_boundary(&scene_ref.design.rigid, &mut b);
            if frame.platen_free {
                b[frame.zp()] += reference.platen_dy;
            }
        }
        broad_phase(&mut frame);

        // Newton on z. Dynamic mode: from the last step's increments (the
        // boundary moving on at its last velocity, in each grain's frame);
        // on a first step, and on the first after the platen's drive
        // changed (another `z`), from no increment (a free-flight predictor
        // would carry a force-driven platen through the grains). Up to
        // version 15 it started from the increments under the last step's
        // contact forces held, `b - S f`: a residual about 6 times larger
        // on a shear step (2.5e-6 against 3.9e-7 m on five peanuts), so
        // that most steps needed a second iteration and many a third.
        // Quasi-static mode: from no increment, or a strain increment from
        // the last one's (`qs_predictor`, a secant predictor), the contacts
        // as they are. There a forces-held predictor moved a grain by its
        // out-of-balance force over its rigid-mode stiffness `c m` alone,
        // micrometres into its neighbours (a repeated solve of five grains
        // started with contact forces 100 times the last ones), and Newton
        // needed tens of iterations and changes of the active set to undo
        // it; with the contacts in the linearisation from the start it
        // needs few changes.
        let mut z = if dynamic && self.last_z.len() == nz {
            std::mem::take(&mut self.last_z)
        } else {
            vec![0.0; nz]
        };
        if let Some(p) = self.qs_predictor.take() {
            if p.len() == nz && !dynamic {
                z = p;
            }
        }
        // The candidate contacts, and the nodes near another body: Newton
        // solves for their increments alone (the others follow from the
        // contact forces, `z = b - S f`, once converged), checked against
        // a detection over every node.
        let cands = if self.candidates.is_empty() {
            candidates(&frame, &z)
        } else {
            std::mem::take(&mut self.candidates)
        };
        mark_near(&mut frame, &cands);
        set_rows(&mut frame);
        frame.candidates = cands;
        let mut extensions = 0;
        // The residual is a displacement: where a body is nearly free (the
        // force-driven platen, a grain's rigid motion in quasi-static mode)
        // its compliance multiplies the round-off of the contact forces, so
        // the tolerance is never set below that floor.
        let mass = scene.design.mass_kg_m.max(1e-300);
        let rigid_compliance = match factor.scheme.newmark_rule() {
            Some(rule) => rule.dt * rule.dt / (rule.inv_beta * mass),
            None => 1.0 / (c_rigid * mass),
        };
        let compliance = s_platen.max(rigid_compliance);
        let floor = 100.0 * f64::EPSILON * frame_eps(params) * h * params.radius_m * compliance;
        let tol = (tolerance_rel * h).max(floor);
        let mut report = StepReport::default();
        let mut history: Vec<f64> = Vec::new();
        let max_aug = match params.contact.enforcement {
            Enforcement::Penalty => 0,
            Enforcement::AugmentedLagrangian { .. } => 20,
        };
        let Work {
            mut evaluation,
            mut ev,
            mut trial,
            mut r,
            mut rt,
            mut delta,
        } = std::mem::take(&mut self.work);
        let low_friction = params.contact.friction < SLIP_COUPLING_MU;
        // Quasi-static, below SLIP_COUPLING_MU but not frictionless: the
        // contacts' geometry linearised (see Linearised), until a tight
        // solve's states hold.
        let frictionless = params.contact.friction == 0.0;
        let mut held = Held {
            geometry: (self.linear_geometry && !dynamic && low_friction && !frictionless).then(Vec::new),
            ..Held::default()
        };
        let loose_solve = self.newton_tolerance_scale > 1.0;
        // The Newton iterations when the geometry was last linearised.
        let mut linearised_at = 0;
        let mut flips: BTreeMap<ContactId, usize> = BTreeMap::new();
        let mut normal_flips: BTreeMap<ContactId, usize> = BTreeMap::new();
        let mut rounds = 0;
        // A developer's trace of the line search: MG_DEBUG=TEXT prints every
        // trial of the steps whose label contains TEXT (read once a step).
        let trace = std::env::var("MG_DEBUG").is_ok_and(|t| label.contains(t.as_str()));
        // What the Newton tolerance resolves of a trial tangential force.
        let precision = |c: &ContactForce| {
            10.0 * params.contact.tangential_ratio * frame_eps(params) * c.contact.tributary_m * tolerance_rel * h
        };
        // Up to version 15 a dynamic step's first linearisation kept the
        // last step's contacts closed and their stick/slip states (from the
        // forces-held predictor, about 60 of the 700 node contacts of a
        // 39-grain shear step, the nearly unloaded edges of the contact
        // zones, opened by the round-off of their gap). From the last
        // step's increments the contacts the predictor opens are opening:
        // keeping them closed cost iterations (39 peanuts 2304 with it
        // against 2163 without, 137 peanuts 4560 against 4200; one and five
        // peanuts and 39 grains at mu = 0.5 within 3 % either way), and it
        // is gone.
        // The Newton vectors over `z` are zero off the near rows, which
        // only grow within a step, so they are made zero once a step and
        // from there written on the near rows alone (their `S` products,
        // the increments, the trial iterates, their norms).
        for v in [&mut r, &mut rt, &mut delta, &mut self.c_memory.s_u_w] {
            v.clear();
            v.resize(nz, 0.0);
        }
        // Quasi-static, below SLIP_COUPLING_MU: a round that follows a
        // correction of the contact states is solved to LOOSE_ROUND times
        // the tolerance, then on to the tolerance once its states hold.
        let loose_states = self.loose_states && !dynamic && low_friction;
        let mut loose_round = false;
        let tight = tol;
        loop {
            let tol = if loose_round { LOOSE_ROUND * tight } else { tight };
            let mut seen: Vec<(ActiveSet, f64)> = Vec::new();
            let mut last_set: Option<ActiveSet> = None;
            // A trial iterate differs from `z` on the near rows alone.
            trial.clone_from(&z);
            self.evaluate(&frame, &z, &mut held, &mut evaluation);
            let mut toggles: BTreeMap<ContactId, usize> = BTreeMap::new();
            // Quasi-static, below SLIP_COUPLING_MU: the iterates of one
            // active set are mixed (see QS_ANDERSON_DEPTH); a round starts
            // a new history.
            let mut mixed_set: Option<ActiveSet> = None;
            let mut closed: BTreeSet<ContactId> = evaluation.forces.iter().map(|c| c.contact.id).collect();
            residual(&frame, s_platen, &z, &b, &evaluation.f.v, &mut r);
            let mut rnorm = frame.near_norm(&r);
            for it in 0.. {
                history.push(rnorm);
                let set = ActiveSet::of(&evaluation.forces);
                if last_set.as_ref().is_some_and(|l| *l != set) {
                    report.active_set_changes += 1;
                }
                // The residual is a displacement and Newton's matrix
                // `I + S U W V^T` has no eigenvalue below 1, so a residual
                // within the tolerance bounds the error as well: no extra
                // iteration for the increment criterion.
                if rnorm <= tol {
                    break;
                }
                if it >= params.newton.max_iterations {
                    return Err(self.diagnostic(
                        label,
                        "did not converge",
                        &history,
                        report.active_set_changes,
                        &evaluation,
                    ));
                }
                // Cycling: an earlier active set comes back with the
                // residual no lower than when it was seen (a slowly but
                // steadily converging solve is not cut short: 1 of 5
                // high-friction failures on five grains went through).
                if it >= 10 && last_set.as_ref() != Some(&set) && seen.iter().any(|(s, r)| *s == set && rnorm >= *r) {
                    return Err(self.diagnostic(
                        label,
                        "active set is cycling",
                        &history,
                        report.active_set_changes,
                        &evaluation,
                    ));
                }
                seen.push((set, rnorm));
                last_set = Some(set);
                // Keep the master segment of every grain-grain contact met so far.
                for c in &evaluation.forces {
                    if let (Master::Grain(_), BodyNode::Grain { pos, .. }) = (c.contact.id.master, c.contact.nodes[1]) {
                        held.segments.entry(c.contact.id).or_insert(pos as usize);
                    }
                }
                // Freeze the stick/slip state of every contact met so far,
                // once the iterate is near the solution (or after a few
                // iterations): frozen where first met, far from it, states
                // would need a round of correction each.
                if rnorm <= FREEZE_RESIDUAL * tol || it >= FREEZE_ITERATIONS {
                    for c in &evaluation.forces {
                        held.friction.entry(c.contact.id).or_insert(c.friction_state());
                    }
                }
                // Newton increment by Woodbury (`reuse`: through the kept C
                // where it still serves).
                let increment = |cm: &mut CMemory, delta: &mut Vec<f64>, reuse: Reuse| {
                    newton_increment(&frame, s_platen, &evaluation.cols, &r, cm, delta, reuse)
                };
                let reuse = match (self.keep_c, dynamic) {
                    (false, _) => Reuse::Fresh,
                    (true, true) => Reuse::Bordered,
                    (true, false) => Reuse::Identical,
                };
                let mut reused = increment(&mut self.c_memory, &mut delta, reuse)?;
                let mut mixed = false;
                if !dynamic && low_friction {
                    if mixed_set != Some(set) {
                        self.anderson.clear();
                        mixed_set = Some(set);
                    }
                    mixed = self.anderson.mix(&z, &mut delta);
                }
                // Quasi-static: a body held by contacts alone is nearly free
                // under the small regularisation, and a linearisation that
                // has a contact open throws it far off. No Newton iterate
                // moves anything more than `QS_STEP_LIMIT_REL h` (a trust
                // region: the physical increments are smaller).
                let limit = |delta: &mut Vec<f64>| {
                    let dnorm = frame.near_norm(delta);
                    if dynamic || dnorm <= QS_STEP_LIMIT_REL * h {
                        return dnorm;
                    }
                    let scale = QS_STEP_LIMIT_REL * h / dnorm;
                    delta.iter_mut().for_each(|d| *d *= scale);
                    dnorm * scale
                };
                let mut dnorm = limit(&mut delta);
                // Backtracking line search on the residual norm.
                let mut alpha = 1.0;
                let rnorm_before = rnorm;
                let mut stalled = false;
                loop {
                    for rows in frame.near_ranges() {
                        for i in rows {
                            trial[i] = z[i] + alpha * delta[i];
                        }
                    }
                    self.evaluate(&frame, &trial, &mut held, &mut ev);
                    residual(&frame, s_platen, &trial, &b, &ev.f.v, &mut rt);
                    let rtn = frame.near_norm(&rt);
                    // A full step on the kept C that contracts the
                    // residual too little with the active set unchanged:
                    // the increment is made again on a fresh C.
                    if reused
                        && alpha == 1.0
                        && rtn > tol
                        && rtn > KEPT_CONTRACTION * rnorm
                        && ActiveSet::of(&ev.forces) == set
                    {
                        if trace {
                            eprintln!("it {it} kept C: rnorm {rnorm:.3e} rtn {rtn:.3e}, made afresh");
                        }
                        self.c_memory.drop_kept();
                        reused = increment(&mut self.c_memory, &mut delta, Reuse::Fresh)?;
                        dnorm = limit(&mut delta);
                        continue;
                    }
                    // Stalled within STALL_FACTOR of the tolerance (the
                    // tangent omits small friction and rotation terms, so
                    // Newton converges only linearly near the solution at
                    // high friction): the iterate is kept as converged.
                    if alpha < 1.0 / 16.0 && rtn > rnorm && rnorm <= STALL_FACTOR * tol {
                        stalled = true;
                        break;
                    }
                    if trace {
                        let cur: BTreeSet<(ContactId, bool)> =
                            evaluation.forces.iter().map(|c| (c.contact.id, c.stick)).collect();
                        let new: BTreeSet<(ContactId, bool)> =
                            ev.forces.iter().map(|c| (c.contact.id, c.stick)).collect();
                        let imax = rt
                            .iter()
                            .enumerate()
                            .fold((0, 0.0f64), |m, (i, v)| if v.abs() > m.1 { (i, v.abs()) } else { m })
                            .0;
                        let icur = r
                            .iter()
                            .enumerate()
                            .fold((0, 0.0f64), |m, (i, v)| if v.abs() > m.1 { (i, v.abs()) } else { m })
                            .0;
                        eprintln!("it {it} round {rounds} kept {reused} alpha {alpha} rnorm {rnorm:.3e} rtn {rtn:.3e} dnorm {dnorm:.3e} forces {}->{} gained {:?} lost {:?} argmax r {icur} -> {imax}",
                            evaluation.forces.len(), ev.forces.len(),
                            new.difference(&cur).collect::<Vec<_>>(), cur.difference(&new).collect::<Vec<_>>());
                    }
                    // A full step that changes the active set is taken
                    // even when the residual grows (the new contacts'
                    // penetrations enter it): the next iteration linearises
                    // about the new set, as a primal-dual active-set method
                    // does. Only in the first FREE_STEPS iterations of a
                    // solve, and in dynamic mode only (inertia keeps every
                    // body's compliance small; quasi-static rigid modes are
                    // nearly free); backtracking keeps the rest monotone.
                    let free = alpha == 1.0
                        && dynamic
                        && rounds == 0
                        && it < FREE_STEPS
                        && rtn.is_finite()
                        && ev.forces.len() != evaluation.forces.len();
                    if free || rtn <= (1.0 - 1e-4 * alpha) * rnorm || alpha < 1.0 / 16.0 || rtn <= tol {
                        std::mem::swap(&mut z, &mut trial);
                        std::mem::swap(&mut evaluation, &mut ev);
                        std::mem::swap(&mut r, &mut rt);
                        rnorm = rtn;
                        break;
                    }
                    // A mixed step that does not lower the residual: the
                    // Newton increment itself instead, from a full step.
                    if mixed {
                        delta.clear();
                        delta.extend_from_slice(self.anderson.last_increment());
                        dnorm = limit(&mut delta);
                        mixed = false;
                        continue;
                    }
                    alpha *= 0.5;
                }
                report.newton_iterations += 1;
                self.iterations_made += 1;
                // A step on the kept C that was cut back or lowered the
                // residual by less than half: the next increment is made on
                // a fresh C (a kept C serves only while it converges).
                if reused && (alpha < 1.0 || rnorm > KEPT_PROGRESS * rnorm_before) {
                    self.c_memory.drop_kept();
                }
                if stalled {
                    break;
                }
                // Contacts that keep opening and closing are frozen closed.
                let now: BTreeSet<ContactId> = evaluation.forces.iter().map(|c| c.contact.id).collect();
                for id in now.symmetric_difference(&closed) {
                    let t = toggles.entry(*id).or_insert(0);
                    *t += 1;
                    if *t >= NORMAL_TOGGLES && !held.normal.contains_key(id) {
                        held.normal.insert(*id, true);
                    }
                }
                closed = now;
            }
            // Frozen normal states: release a frozen-closed contact in
            // tension, close a frozen-open one that penetrates.
            // A contact whose frozen state has flipped NORMAL_STATE_FLIPS
            // times in this step sits at the kink (zero gap, zero force):
            // it stays closed, its tension bounded by the force of a
            // penetration of 10 tolerances (5e-3 N/m at the defaults),
            // instead of cycling between the two until the step fails
            // (one 39-grain run at mu = 0.9 did, on its last step).
            let mut normal_changed = false;
            let slack = 10.0 * frame_eps(params) * tolerance_rel * h * h;
            for c in &evaluation.forces {
                if held.normal.get(&c.contact.id) == Some(&true)
                    && c.lambda < -slack * c.contact.tributary_m / h
                    && normal_flips.get(&c.contact.id).copied().unwrap_or(0) < NORMAL_STATE_FLIPS
                {
                    held.normal.insert(c.contact.id, false);
                    *normal_flips.entry(c.contact.id).or_insert(0) += 1;
                    normal_changed = true;
                }
            }
            for &(id, gap) in &evaluation.inactive {
                if gap < -tolerance_rel * h * 10.0 {
                    held.normal.insert(id, true);
                    *normal_flips.entry(id).or_insert(0) += 1;
                    normal_changed = true;
                }
            }
            // Friction: correct the states of contacts that break Coulomb's law.
            let mut friction_changed = false;
            if params.contact.friction > 0.0 {
                for c in &evaluation.forces {
                    let st = held
                        .friction
                        .get(&c.contact.id)
                        .copied()
                        .unwrap_or(FrictionState::Stick);
                    if matches!(st, FrictionState::Locked(_)) {
                        continue;
                    }
                    if let Some(fix) = consistent(st, c.trial, params.contact.friction, c.lambda, precision(c)) {
                        // A contact that keeps flipping sits on the cone's
                        // edge: it is locked there for the rest of the step.
                        let n = flips.entry(c.contact.id).or_insert(0);
                        *n += 1;
                        let next = if *n >= 4 {
                            FrictionState::Locked(c.trial.signum())
                        } else {
                            fix
                        };
                        held.friction.insert(c.contact.id, next);
                        friction_changed = true;
                    }
                }
            }
            // Repeat the solve with the corrected states until none changes.
            if normal_changed || friction_changed {
                loose_round = loose_states;
                rounds += 1;
                if rounds > MAX_ROUNDS {
                    let what = format!("contact states did not settle in {MAX_ROUNDS} rounds");
                    return Err(self.diagnostic(label, &what, &history, report.active_set_changes, &evaluation));
                }
                continue;
            }
            // The states hold: a loose round is solved on to the tolerance.
            if loose_round {
                loose_round = false;
                continue;
            }
            // A tight solve goes on from the linearised geometry with the
            // exact one (unless no iteration moved off the point it was
            // linearised at, where the two agree).
            if held.geometry.is_some() && !loose_solve {
                held.geometry = None;
                if report.newton_iterations > linearised_at {
                    continue;
                }
            }
            // Augmented Lagrangian: update multipliers until the penetration is small.
            if let Enforcement::AugmentedLagrangian { tolerance } = params.contact.enforcement {
                let worst = evaluation.forces.iter().map(|c| -c.contact.gap).fold(0.0, f64::max) / h;
                if worst > tolerance && report.augmentations < max_aug {
                    self.multipliers = evaluation.forces.iter().map(|c| (c.contact.id, c.lambda)).collect();
                    report.augmentations += 1;
                    continue;
                }
            }
            // The nodes left out: their increments from the contact forces;
            // where one of them carries a contact or is about to, it joins
            // the near nodes and the solve goes on from there.
            let z_all = complete(&frame, s_platen, &z, &b, &evaluation.f.v);
            let next = detect_all(&frame, &z_all, NEAR_GAP_REL * h);
            let (missing, off) = escaped(&frame, &next, &evaluation);
            z = z_all;
            if !missing.is_empty() || !off.is_empty() {
                extensions += 1;
                if extensions > MAX_EXTENSIONS {
                    let what = format!("the candidate contacts did not settle in {MAX_EXTENSIONS} extensions");
                    return Err(self.diagnostic(label, &what, &history, report.active_set_changes, &evaluation));
                }
                if trace {
                    eprintln!(
                        "extension {extensions}: missing {:?} off {:?}",
                        missing.iter().map(|c| (c.id, c.segment)).collect::<Vec<_>>(),
                        off
                    );
                }
                mark_near(&mut frame, &missing);
                for c in missing {
                    match frame.candidates.binary_search_by_key(&c.id, |k| k.id) {
                        Ok(i) => frame.candidates[i] = c,
                        Err(i) => frame.candidates.insert(i, c),
                    }
                }
                for i in off {
                    frame.near[i] = true;
                }
                set_rows(&mut frame);
                // A loose solve linearises afresh where it goes on from.
                if let Some(g) = held.geometry.as_mut() {
                    g.clear();
                    linearised_at = report.newton_iterations;
                }
                continue;
            }
            self.candidates = next.iter().map(Candidate::of).collect();
            break;
        }
        drop(frame);
        report.rounds = rounds;
        // Correct: recover each grain's interior and advance.
        let (force, moment) = self.correct(scene, &z, &evaluation.f.v, drive, &factor, reference.as_ref());
        report.regularisation_force = force;
        report.regularisation_moment = moment;
        // Record.
        for c in &evaluation.forces {
            for k in 0..c.contact.n_nodes {
                if c.contact.nodes[k] == BodyNode::TopPlaten {
                    let w = c.contact.weights[k];
                    // The driver's force on the platen balances the grains':
                    // it equals the contact's internal force on the platen node.
                    report.fx += -c.lambda * w * c.contact.normal[0] + c.tau * w * c.contact.tangent[0];
                    report.fy += -c.lambda * w * c.contact.normal[1] + c.tau * w * c.contact.tangent[1];
                }
            }
            report.max_penetration_rel = report.max_penetration_rel.max(-c.contact.gap / h);
        }
        report.active_contacts = evaluation.forces.len();
        self.friction = if params.contact.friction > 0.0 {
            let commit_trial = self.commit_trial && !dynamic;
            (evaluation.forces.iter())
                .map(|c| (c.contact.id, if commit_trial { c.trial } else { c.tau }))
                .collect()
        } else {
            BTreeMap::new()
        };
        if let Enforcement::AugmentedLagrangian { .. } = params.contact.enforcement {
            self.multipliers = evaluation.forces.iter().map(|c| (c.contact.id, c.lambda)).collect();
        }
        if let Some(acc) = self.qs_increment.as_mut() {
            if acc.len() == z.len() {
                acc.iter_mut().zip(&z).for_each(|(a, d)| *a += d);
            } else {
                *acc = z.clone();
            }
        }
        // The converged increments become the next step's predictor (the
        // contacts' vectors they replace are the next evaluation's to fill).
        self.last_z = z;
        // Quasi-static mode turns frames at the end of an increment
        // (`experiment::advance`), not between its proximal solves.
        if let (Some(threshold), true) = (params.corotation_threshold_rad, dynamic) {
            self.turn_frames(scene, threshold);
        }
        std::mem::swap(&mut self.contacts, &mut evaluation.forces);
        self.work = Work {
            evaluation,
            ev,
            trial,
            r,
            rt,
            delta,
        };
        Ok(report)
    }

    /// Co-rotational frames: every grain whose outer boundary has turned
    /// by more than `threshold` (rad) in its frame has the frame turned
    /// with it ([`Grain::turn_frame`]), and its part of the predictors
    /// (the last boundary increments; in quasi-static mode also the
    /// increment's, the next increment's predictor) is turned into the new
    /// frame. At the end of every step in dynamic mode, of every increment
    /// in quasi-static mode.
    ///
    /// Newmark scheme: a turned grain's next step is prepared here, its
    /// state's images made by five products with its matrices and the
    /// right-hand side from them, so that the step itself and its
    /// correction take the images' path (one product with `K`). Left to
    /// the next step, its preparation took a pass over the matrices in the
    /// predictor and two in the correction, and the images besides.
    pub fn turn_frames(&mut self, scene: &mut Scene, threshold: f64) {
        let Scene { design, grains, .. } = scene;
        let nb = 2 * design.n_outer();
        let rule = design.factor.scheme.newmark_rule();
        // Made at the first turn of the step (most steps turn no grain).
        let mut prepare: Option<(GrainStepper, Vec<f64>)> = None;
        for (g, grain) in grains.iter_mut().enumerate() {
            let phi = Grain::boundary_rotation(design, &grain.state.u, None);
            if phi.abs() <= threshold {
                continue;
            }
            grain.turn_frame(design, phi);
            if let Some(rule) = &rule {
                let (stepper, zero) = prepare.get_or_insert_with(|| {
                    let stepper = GrainStepper::new(&design.model, &design.factor);
                    (stepper, vec![0.0; design.model.n_dofs()])
                });
                let images = crate::fem::StateImages::of(&design.model, &grain.state, rule);
                let (rhs, kinetic) = stepper.effective_rhs_from_images(&images, &grain.state.v, zero);
                grain.prepared = Some(super::scene::Prepared {
                    rhs: rhs.to_vec(),
                    kinetic,
                    images: Some(images),
                });
            }
            let back = (-phi).sin_cos();
            let increment = self.qs_increment.as_deref_mut().unwrap_or_default();
            for z in [self.last_z.as_mut_slice(), increment] {
                if let Some(dz) = z.get_mut(nb * g..nb * (g + 1)) {
                    crate::fem::turn_pairs(back, dz);
                }
            }
            if let Some(t) = self.qs_rigid_increment.as_mut().and_then(|m| m.translations.get_mut(g)) {
                crate::fem::turn_pairs(back, t);
            }
        }
    }

    fn diagnostic(&self, label: &str, what: &str, history: &[f64], changes: usize, ev: &Evaluation) -> Error {
        let hist: Vec<String> = history.iter().map(|r| format!("{r:.3e}")).collect();
        Error::Numerical(format!(
            "Newton {what} at {label}: residual history (m) [{}]; {changes} active-set changes; {} active contacts at the last iterate",
            hist.join(", "),
            ev.forces.len()
        ))
    }

    /// Contacts, forces and the tangent columns at boundary increments `z`.
    fn evaluate(&self, fr: &Frame, z: &[f64], held: &mut Held, out: &mut Evaluation) {
        let Held {
            friction: states,
            normal,
            segments,
            geometry,
        } = held;
        let max_gap = DETECT_GAP_REL * fr.params.mesh.size_m;
        let mut contacts = std::mem::take(&mut out.contacts);
        detect_candidates(
            fr,
            z,
            segments,
            geometry.as_mut(),
            max_gap,
            &mut out.positions,
            &mut contacts,
        );
        out.detected.clear();
        out.detected.extend(contacts.iter().map(|c| c.id));
        // The contacts come in id order (the candidates' order): each map
        // is walked once instead of searched per contact.
        debug_assert!(contacts.windows(2).all(|w| w[0].id < w[1].id));
        let mut multipliers = Cursor::new(&self.multipliers);
        let mut committed = Cursor::new(&self.friction);
        let mut normal = Cursor::new(normal);
        let mut states = Cursor::new(states);
        let mu = fr.params.contact.friction;
        // A frozen stick force is held within STICK_CAP mu lambda at high friction only.
        let stick_cap = if mu >= SLIP_COUPLING_MU {
            STICK_CAP
        } else {
            f64::INFINITY
        };
        out.f.zeroed(z.len());
        out.forces.clear();
        out.cols.clear();
        out.inactive.clear();
        let (f, forces, cols, inactive) = (&mut out.f, &mut out.forces, &mut out.cols, &mut out.inactive);
        let positions = &out.positions;
        for c in contacts.drain(..) {
            let eps = fr.eps_n * c.tributary_m;
            let linear = multipliers.get(&c.id).copied().unwrap_or(0.0) - eps * c.gap;
            // The penalty law, C1-smoothed over a force band of
            // `eps NORMAL_SMOOTHING_REL h` around its kink, and its slope.
            let band = eps * NORMAL_SMOOTHING_REL * fr.params.mesh.size_m;
            let frozen_normal = normal.get(&c.id).copied();
            let (lambda, slope) = match frozen_normal {
                Some(true) => (linear, eps),
                Some(false) => {
                    inactive.push((c.id, c.gap));
                    continue;
                }
                None if linear >= band => (linear, eps),
                None if linear <= -band => (0.0, 0.0),
                None => (
                    (linear + band).powi(2) / (4.0 * band),
                    eps * (linear + band) / (2.0 * band),
                ),
            };
            if lambda == 0.0 || slope <= 1e-12 * eps {
                continue;
            }
            let mut trial = 0.0;
            // A contact frozen closed hovers at zero gap, where the cone
            // `mu lambda` is nil: it carries no friction.
            let hovering = frozen_normal == Some(true);
            let (tau, stick) = if mu > 0.0 && lambda > 0.0 && !hovering {
                let mut ds = 0.0;
                for k in 0..c.n_nodes {
                    let x = fr.contact_node_pos(z, positions, c.nodes[k]);
                    let x0 = match c.nodes[k] {
                        BodyNode::Grain { grain, pos } => fr.start_pos[grain as usize * fr.n_outer + pos as usize],
                        _ => [0.0; 2],
                    };
                    ds += c.weights[k] * (c.tangent[0] * (x[0] - x0[0]) + c.tangent[1] * (x[1] - x0[1]));
                }
                let tau_n = committed.get(&c.id).copied().unwrap_or(0.0);
                let eps_t = fr.params.contact.tangential_ratio * eps;
                let fo = match states.get(&c.id).copied() {
                    Some(st) => frozen(st, tau_n + eps_t * ds, mu, lambda, stick_cap),
                    None => return_map(tau_n, eps_t, ds, mu, lambda),
                };
                trial = tau_n + eps_t * ds;
                (fo.tau, fo.stick)
            } else {
                (0.0, true)
            };
            // Internal force on node k: -lambda w_k n + tau w_k t.
            let mut ncol = Col {
                id: c.id,
                tangential: false,
                idx: [0; 7],
                val: [0.0; 7],
                vval: [0.0; 7],
                len: 0,
                weight: slope,
            };
            let mut tcol = Col {
                tangential: true,
                weight: fr.params.contact.tangential_ratio * eps,
                ..ncol
            };
            for k in 0..c.n_nodes {
                let w = c.weights[k];
                let rk = [
                    -lambda * w * c.normal[0] + tau * w * c.tangent[0],
                    -lambda * w * c.normal[1] + tau * w * c.tangent[1],
                ];
                match c.nodes[k] {
                    BodyNode::Grain { grain, pos } => {
                        let (sn, cs) = fr.scene.grains[grain as usize].sin_cos;
                        let back = (-sn, cs);
                        let o = 2 * (grain as usize * fr.n_outer + pos as usize);
                        let rl = rotate_sc(rk, back);
                        f.add(o, rl[0]);
                        f.add(o + 1, rl[1]);
                        let nl = rotate_sc([w * c.normal[0], w * c.normal[1]], back);
                        let tl = rotate_sc([w * c.tangent[0], w * c.tangent[1]], back);
                        push(&mut ncol, o, nl[0]);
                        push(&mut ncol, o + 1, nl[1]);
                        push(&mut tcol, o, tl[0]);
                        push(&mut tcol, o + 1, tl[1]);
                    }
                    BodyNode::TopPlaten if fr.platen_free => {
                        f.add(fr.zp(), rk[1]);
                        push(&mut ncol, fr.zp(), w * c.normal[1]);
                        push(&mut tcol, fr.zp(), w * c.tangent[1]);
                    }
                    _ => {}
                }
            }
            if mu > 0.0 && lambda > 0.0 && !hovering {
                if stick {
                    // d(tau T)/dx = eps T T^T.
                    cols.push(tcol);
                } else {
                    // Sliding: tau = mu lambda sgn (or, at high friction, a
                    // held stick force, STICK_CAP mu lambda sgn), so
                    // d(tau T)/dx = -(tau / lambda) slope T N^T, and the
                    // contact's term is slope (N - (tau / lambda) T) N^T:
                    // one column, `u` and `v` apart (see
                    // `tangent_increment` for how C is solved then).
                    let sg = -tau / lambda;
                    for e in 0..ncol.len {
                        ncol.val[e] += sg * tcol.val[e];
                    }
                }
            }
            cols.push(ncol);
            forces.push(ContactForce {
                contact: c,
                lambda,
                tau,
                stick,
                trial,
            });
        }
        out.contacts = contacts;
    }

    fn correct(
        &mut self,
        scene: &mut Scene,
        z: &[f64],
        f: &[f64],
        drive: PlatenDrive,
        factor: &crate::fem::StepFactor,
        reference: Option<&RigidMotion>,
    ) -> (f64, f64) {
        let cs = self.rigid_c(factor.scheme);
        let (c_rigid, alpha) = (cs.1, rigid_alpha(cs));
        let n_grains = scene.grains.len();
        let model = scene.design.model.clone();
        let compliance = scene.design.compliance.clone();
        let dofs = &compliance.dofs;
        let rigid = scene.design.rigid.clone();
        let nb = dofs.len();
        let mut stepper = GrainStepper::new(&model, factor);
        let n = model.n_dofs();
        let zero = vec![0.0; n];
        let (mut max_force, mut max_moment) = (0.0f64, 0.0f64);
        let mut mdu = vec![0.0; n];
        // The contact forces' response of every grain, solved at once, and
        // du = du_free - K_eff^-1 B^T f, in the factor's order (the
        // contact-free increment is not needed after).
        let loaded = self
            .loads
            .solve_boundary_loads(&factor.cholesky, &compliance, f, n_grains);
        (self.batch).stage_out(&factor.cholesky, loaded.then_some(&self.loads), &compliance.reach);
        let mut du = vec![0.0; n];
        for (g, grain) in scene.grains.iter_mut().enumerate() {
            factor
                .cholesky
                .from_factor_order(self.batch.staged(&factor.cholesky, g), &mut du);
            if let Scheme::QuasiStatic {
                regularisation_per_s2: c0,
            } = factor.scheme
            {
                // The rigid modes' extra compliance under their lowered
                // regularisation: `(1/c - 1/c0) Phi m^-1 Phi^T` times the
                // grain's load, the contact forces (its effective
                // right-hand side `-K u` has no rigid part: `K Phi = 0`).
                if alpha != 0.0 {
                    let q = rigid.boundary_coordinates(&f[nb * g..nb * (g + 1)]);
                    rigid.add_full(q.map(|v| -alpha * v), &mut du);
                }
                // The regularisation force and its moment about the grain
                // centre (`du` so far is the motion from the rigid
                // reference, which it then joins).
                crate::fem::sparse::matvec(model.mass(), &du, &mut mdu);
                let (force, moment, q) = rigid.regularisation_force(c0, c_rigid, &mut mdu);
                max_moment = max_moment.max(moment.abs());
                max_force = max_force.max(force);
                let t = reference.map_or([0.0; 2], |r| r.translations[g]);
                if reference.is_some() {
                    rigid.add_full([t[0], t[1], 0.0], &mut du);
                }
                if let Some(acc) = self.qs_rigid_increment.as_mut() {
                    acc.add(g, [q[0] + t[0], q[1] + t[1]]);
                }
            }
            match (&mut grain.prepared, factor.scheme) {
                // Newmark: the state's images advance by one product with
                // K, and the next right-hand side is their combination. The
                // increment solved `K_eff du = rhs - B f`.
                (Some(p), Scheme::Newmark { .. }) if p.images.is_some() => {
                    let img = p.images.as_mut().expect("just checked");
                    for (j, &d) in dofs.iter().enumerate() {
                        p.rhs[d] -= f[nb * g + j];
                    }
                    p.kinetic = stepper.advance_with_images(&mut grain.state, img, &du, &mut p.rhs, None);
                }
                // The first step (or a quasi-static one): the next
                // right-hand side and this state's kinetic energy from one
                // pass over the grain's matrices.
                (prepared, scheme) => {
                    stepper.advance(&mut grain.state, &du);
                    let (rhs, kinetic) = stepper.effective_rhs_and_kinetic(&grain.state, &zero);
                    *prepared = Some(super::scene::Prepared {
                        rhs: rhs.to_vec(),
                        kinetic,
                        images: (scheme.newmark_rule())
                            .map(|rule| crate::fem::StateImages::of(&model, &grain.state, &rule)),
                    });
                }
            }
        }
        let p = &mut scene.platen;
        match drive {
            PlatenDrive::Force { .. } => {
                let dy = z[2 * scene.design.n_outer() * n_grains];
                (p.vy, p.ay) = match factor.scheme.newmark_rule() {
                    Some(rule) => rule.rates(dy, p.vy, p.ay),
                    None => (0.0, 0.0),
                };
                p.y += dy;
                if let Scheme::QuasiStatic { .. } = factor.scheme {
                    let from = reference.map_or(0.0, |r| r.platen_dy);
                    max_force = max_force.max(c_rigid * p.mass_kg_m * (dy - from).abs());
                    if let Some(acc) = self.qs_rigid_increment.as_mut() {
                        acc.platen_dy += dy;
                    }
                }
            }
            PlatenDrive::Prescribed { dx } => {
                p.x += dx;
                p.vy = 0.0;
                p.ay = 0.0;
            }
        }
        (max_force, max_moment)
    }
}

/// The active set of an evaluation (which contacts carry a force, which of
/// them stick), as a size and a 64-bit FNV-1a hash: contacts come in a
/// canonical order (pair, then slave node), so equal sets give equal
/// signatures, and comparing them costs nothing.
#[derive(Clone, Copy, PartialEq, Eq)]
struct ActiveSet(usize, u64);

impl ActiveSet {
    fn of(forces: &[ContactForce]) -> Self {
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        let mut eat = |x: u64| {
            for b in x.to_le_bytes() {
                h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
            }
        };
        for c in forces {
            let id = c.contact.id;
            let master = match id.master {
                Master::Grain(g) => u64::from(g),
                Master::BottomDisk(k) => (1 << 32) | u64::from(k),
                Master::TopDisk(k) => (2 << 32) | u64::from(k),
                Master::LeftWall => 3 << 32,
                Master::RightWall => 4 << 32,
            };
            eat((u64::from(id.grain) << 32) | u64::from(id.pos));
            eat(master << 1 | u64::from(c.stick));
        }
        ActiveSet(forces.len(), h)
    }
}

/// Lookups in a map by contact, the ids asked in increasing order: the map
/// is walked once, not searched for each.
struct Cursor<'a, V>(std::iter::Peekable<std::collections::btree_map::Iter<'a, ContactId, V>>);

impl<'a, V> Cursor<'a, V> {
    fn new(map: &'a BTreeMap<ContactId, V>) -> Self {
        Cursor(map.iter().peekable())
    }

    /// The value at `id`, which is no lower than any id asked before.
    fn get(&mut self, id: &ContactId) -> Option<&'a V> {
        while self.0.next_if(|(k, _)| *k < id).is_some() {}
        match self.0.peek() {
            Some((k, v)) if *k == id => Some(*v),
            _ => None,
        }
    }
}

/// What a step holds of its contacts while it solves, by contact.
#[derive(Default)]
struct Held {
    /// Frozen stick/slip states.
    friction: BTreeMap<ContactId, FrictionState>,
    /// Frozen open (`false`) or closed (`true`) normal states.
    normal: BTreeMap<ContactId, bool>,
    /// The master segment of every grain-grain contact met so far.
    segments: BTreeMap<ContactId, usize>,
    /// While the solve holds its contacts' geometry linearised, each
    /// contact's where it was first met (see [`Linearised`]), by its
    /// candidate's position in the frame's candidates (empty until the
    /// first evaluation, and again after the candidates grew); `None`: the
    /// exact geometry.
    geometry: Option<Vec<Option<Linearised>>>,
}

/// A contact's geometry held linear in the boundary increments: its
/// normal, tangent, nodes and weights where a solve first met it, its gap
/// [`Contact::linearised_gap`] from its nodes' positions `at` there.
///
/// Quasi-static mode, below `SLIP_COUPLING_MU`: a solve holds every
/// contact's geometry so until its contact states hold, then a solve to
/// the full Newton tolerance goes on with the exact geometry to the
/// tolerance (an increment ends on such a solve, so in the exact
/// equilibrium), while a loose one (`newton_tolerance_scale` above 1, an
/// increment's early repetitions) ends on it; the next repetition
/// linearises afresh where it starts, and so does the rest of a solve
/// after its candidates grew. On the exact geometry a Newton step that
/// turns a nearly free grain moves its contact points by second-order
/// amounts (the normal's turn, a node's slide along its segment) that
/// the penalty stiffness turns into forces of the order of the contact
/// forces, and the line search cuts the step; on the linearised geometry
/// the residual is piecewise linear. Five peanuts: 6444 + 303 Newton
/// iterations against 10 232 + 826 (counted + in failed attempts); 39
/// peanuts 25 111 + 3705 against 31 385 + 6111; `G` within 5e-4. Every
/// solve ending on the linearised geometry instead took 4792 + 10 on five
/// peanuts but ended 1.2e3 proximal tolerances (median) off the exact
/// contact forces. At and above `SLIP_COUPLING_MU` (an increment one
/// backward-Euler step of the friction law) it moved five grains' `G` by
/// 1.4 % at `mu_p = 0.5`, and the geometry is exact there. Frictionless
/// it is exact too (version 26, measured in the model versions' log at
/// [`crate::experiment::DYNAMIC_MODEL_VERSION`]): there the linearised
/// phase settles no stick/slip state and cost 39 peanuts 3.4 times the
/// iterations.
#[derive(Clone, Copy)]
struct Linearised {
    contact: Contact,
    at: [Point; 3],
}

/// The contact forces at one iterate, with the tangent's terms. Its
/// vectors are reused by the next evaluation made into it.
#[derive(Default)]
struct Evaluation {
    f: Written,
    forces: Vec<ContactForce>,
    cols: Vec<Col>,
    /// Contacts frozen open, with their gaps.
    inactive: Vec<(ContactId, f64)>,
    /// Every contact the detection found (by id), with a force or not.
    detected: Vec<ContactId>,
    /// The detection's scratch: the near nodes' positions, the contacts found.
    positions: Vec<Point>,
    contacts: Vec<Contact>,
}

/// A vector over `z` written at few entries (contact forces, a Newton
/// increment's `U w`): made zero again where it was last written, not over
/// its whole length (at 137 grains 69 000 values, every evaluation).
#[derive(Default)]
struct Written {
    v: Vec<f64>,
    /// The entries written since the last [`Written::zeroed`] (repeats allowed).
    at: Vec<usize>,
}

impl Written {
    /// Zero, of length `n`.
    fn zeroed(&mut self, n: usize) -> &mut Self {
        if self.v.len() == n {
            for &o in &self.at {
                self.v[o] = 0.0;
            }
        } else {
            self.v.clear();
            self.v.resize(n, 0.0);
        }
        self.at.clear();
        self
    }

    /// `v[o] += x`.
    fn add(&mut self, o: usize, x: f64) {
        self.v[o] += x;
        self.at.push(o);
    }
}

/// Friction coefficient from which `C` (non-symmetric through the coupling
/// of a sliding contact's force to its normal gap) is factorised LU; below
/// it, the coupling is a perturbation of order `mu` of the symmetric `C`,
/// solved by its Cholesky factorisation and one step of refinement. Also
/// where frozen stick forces are capped ([`STICK_CAP`]).
pub(super) const SLIP_COUPLING_MU: f64 = 0.05;

/// How a Newton increment may use the kept factorisation of C.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Reuse {
    /// C factorised afresh.
    Fresh,
    /// The kept factorisation where it is of the same terms bit for bit
    /// (quasi-static mode: an iteration after a cut step on the
    /// linearised geometry has the last one's active set, states and
    /// terms), else afresh: the same increments as `Fresh`, bit for bit.
    Identical,
    /// The kept factorisation bordered with the terms gained and lost
    /// since (dynamic mode, see [`KeptC`]), else afresh.
    Bordered,
}

/// A Newton increment larger than this many residuals is taken along a
/// nearly singular direction of the non-symmetric tangent (healthy
/// iterations at `mu_p` 0.9 stay below 1; the cycling ones seen were
/// above 60).
const SINGULAR_STEP: f64 = 10.0;

/// Terms of C gained and lost since the kept factorisation beyond which an
/// increment factorises C afresh (see [`KeptC`]), and beyond which share
/// of the kept terms (one in this many): where a border replaces much of
/// C, its solve loses digits (five grains at `mu_p = 0.5`, 30 of 41
/// terms: 5e-8 from a fresh factorisation, against 2e-15 typically) and
/// saves little.
const KEPT_MAX_CHANGES: usize = 32;
const KEPT_MIN_SHARE: usize = 4;

/// A full step on the kept C that leaves more than this fraction of the
/// residual, the active set unchanged, is made again on a fresh C.
const KEPT_CONTRACTION: f64 = 0.05;

/// A step on the kept C that leaves more than this fraction of the
/// residual (or is cut back) ends the kept C's use.
const KEPT_PROGRESS: f64 = 0.5;

/// Largest Newton iterate change in quasi-static mode, over the element size.
const QS_STEP_LIMIT_REL: f64 = 0.1;

/// Quasi-static mode, below `SLIP_COUPLING_MU`: a round of a solve that
/// follows a correction of the contacts' stick/slip or normal states is
/// solved to this multiple of the Newton tolerance, and only once its
/// states hold on to the tolerance itself (the states then checked again).
/// Each correction moves the solution by far more than the tolerance, and
/// Newton converges only linearly there (about 0.5 an iteration, the
/// tangent lacking the contacts' geometric terms): a round solved tight
/// that the next correction undoes lost 5 to 10 iterations. The solve
/// still ends tight, its states consistent there: the same solution, to
/// the tolerance (tested). Version 23, against 22 (Newton iterations
/// counted + in failed attempts; `G` MPa): 39 peanuts (seed 1) 44 736 +
/// 6366 -> 31 385 + 6111, `G` 0.132439 both; five peanuts 11 352 + 520 ->
/// 10 232 + 826, 0.084608 -> 0.084638; five donuts 10 930 + 967 -> 9563 +
/// 1265, 0.103089 -> 0.103057; one donut 2029 + 181 -> 2037 + 174,
/// 0.307384 -> 0.307417; one grain of `N_lobe = 42`, `A = 0.30` 3159 +
/// 1255 -> 2825 + 24. At 100 times: 39 peanuts 34 851 + 5979; at 1e4: 29
/// 355 + 6005 (`G` 0.132456); at 1e5: 34 225 + 6491. At and above
/// `SLIP_COUPLING_MU` the solves are as before: there an increment's
/// repetitions are one backward-Euler step of the friction law, and with
/// the variant below the loose rounds moved five grains' `G` by 0.6 %
/// (`mu_p = 0.5`) and 3.5 % (0.9, `N_lobe = 8`) for no fewer
/// iterations. Tried with it and dropped: the proximal repetitions
/// solved loosely left with the stick/slip states they froze, uncorrected
/// (39 peanuts 29 423 + 6075 with both), which commits tangential forces
/// off Coulomb's law into the friction history: one donut's `G` fell to
/// 0.305885 (-0.5 %).
const LOOSE_ROUND: f64 = 1000.0;

/// Quasi-static mode, below `SLIP_COUPLING_MU`: how many past iterates of
/// one active set the Newton iteration mixes ([`Anderson`]). Depths 1 to 5
/// took five peanuts 12515, 11217, 11352, 11372 and 12415 Newton
/// iterations, five donuts 11294, 11592, 10930, 11926 and 12396, against
/// 15148 and 14419 unmixed (version 13). At high friction, where the
/// repetitions commit trial forces, mixing moved five grains' `G` by 0.5 to
/// 1.4 % (another of the frictional equilibria) for 6 to 12 % fewer
/// iterations; it is left out there.
const QS_ANDERSON_DEPTH: usize = 3;

/// A Newton solve whose line search finds no decrease with the residual
/// within this factor of the tolerance (1e-5 h at the default tolerance) is
/// taken as converged: at mu = 0.5 to 0.9 the inexact friction tangent
/// stalls Newton at 1e-6 to 1e-5 h in some steps (five N = 4 grains at
/// mu = 0.5 stalled at 5.6e-10 m and failed at 10x). G does not move with
/// the tolerance there: 0.653491 MPa at 1e-6 h, 0.653476 at 1e-7 h.
const STALL_FACTOR: f64 = 100.0;

/// Stick/slip states are frozen once the residual is within this factor of
/// the tolerance ...
const FREEZE_RESIDUAL: f64 = 1e3;
/// ... or after this many Newton iterations of a solve.
const FREEZE_ITERATIONS: usize = 8;

/// Newton iterations of a solve in which a full step that changes the
/// active set is accepted whatever the residual does.
const FREE_STEPS: usize = 2;

/// Changes of a contact's frozen open/closed state within one step after
/// which it is kept closed.
const NORMAL_STATE_FLIPS: usize = 4;

/// Solves with corrected stick/slip and open/closed states before a step fails.
const MAX_ROUNDS: usize = 30;

/// Half-width, over the element size, of the gap band in which the penalty
/// law's kink at `g = 0` is smoothed (C1, quadratic): Newton then converges
/// quadratically on a contact that hovers at zero gap. The force at `g = 0`
/// is `eps l (this h) / 4`, about 1.6e-3 N/m at the defaults. Up to model
/// version 12 the band was 1e-7: ten times wider, it held more of the
/// contacts at the edges of the contact zones on its curved part, where
/// the warm-started first linearisation of a step (linear laws, up to
/// version 15) is off, and a step took a third iteration more often (39
/// peanuts 2755 -> 2528 Newton iterations, 137: 5007 -> 4487; `G` within
/// 1e-5; 1e-9 and 1e-10 gave 2533 and 2509, 1e-6 and 1e-5 3506 and 4583).
const NORMAL_SMOOTHING_REL: f64 = 1e-8;

/// Contacts are detected up to this gap over the element size, so that one
/// frozen closed can still be followed when it opens slightly.
const DETECT_GAP_REL: f64 = 0.05;

/// The node contacts with a gap below this (over the element size) at the
/// end of a step (at the predictor on a first step) are the next step's
/// candidates, their nodes near: Newton solves for them (twice the
/// detection band: a node moves micrometres in a dynamic step).
const NEAR_GAP_REL: f64 = 0.1;

/// Near nodes are widened by this many nodes along the boundary on each side.
const NEAR_WIDENING: usize = 1;

/// Times the near nodes may grow within one step before it fails.
const MAX_EXTENSIONS: usize = 5;

/// Changes of a contact's open/closed state within one Newton solve after
/// which it is frozen closed (a penalty law with a kink at `g = 0` can
/// otherwise make Newton alternate between its two sides).
const NORMAL_TOGGLES: usize = 3;

/// The normal penalty pressure per unit penetration, `factor E / h` (Pa/m).
fn frame_eps(params: &SimulationParams) -> f64 {
    params.contact.penalty_factor * params.material.youngs_pa / params.mesh.size_m
}

fn push(c: &mut Col, i: usize, v: f64) {
    c.idx[c.len] = i;
    c.val[c.len] = v;
    c.vval[c.len] = v;
    c.len += 1;
}

fn inf_norm(v: &[f64]) -> f64 {
    v.iter().fold(0.0, |m, x| m.max(x.abs()))
}

/// Which rows of `z` a product fills.
#[derive(Clone, Copy, PartialEq)]
enum Rows {
    /// The near nodes' rows (and the platen's); 0 on the others.
    Near,
    /// Every row.
    All,
}

/// `S x` over z (block diagonal: each grain's compliance, and the
/// platen's) on the rows `rows`.
fn apply_s(fr: &Frame, s_platen: f64, x: &[f64], rows: Rows) -> Vec<f64> {
    let mut y = Vec::new();
    apply_s_into(fr, s_platen, x, rows, &mut y);
    y
}

/// [`apply_s`] into `y` (its memory reused). On [`Rows::Near`], a `y` of
/// `x`'s length is taken to be zero off the near rows, as such a product
/// leaves it (and the near rows only grow within a step): only the near
/// rows are made zero before the product.
fn apply_s_into(fr: &Frame, s_platen: f64, x: &[f64], rows: Rows, y: &mut Vec<f64>) {
    if fr.direct {
        y.clear();
        y.extend(apply_s_by_solves(fr, s_platen, x));
        if rows == Rows::Near {
            keep_near(fr, y);
        }
        return;
    }
    let cmp = &fr.scene.design.compliance;
    let nb = 2 * fr.n_outer;
    if rows == Rows::Near && y.len() == x.len() {
        #[cfg(test)]
        fr.assert_near_only(y);
        fr.near_ranges().for_each(|r| y[r].fill(0.0));
    } else {
        y.clear();
        y.resize(x.len(), 0.0);
    }
    for g in 0..fr.n_grains {
        cmp.apply_sparse_runs_add(&x[nb * g..nb * (g + 1)], fr.runs(g, rows), &mut y[nb * g..nb * (g + 1)]);
    }
    add_rigid(fr, x, y, rows);
    if fr.platen_free {
        y[fr.zp()] = s_platen * x[fr.zp()];
    }
}

/// Zeroes the rows of the grains' nodes that are not near.
fn keep_near(fr: &Frame, y: &mut [f64]) {
    for (i, near) in fr.near.iter().enumerate() {
        if !near {
            y[2 * i] = 0.0;
            y[2 * i + 1] = 0.0;
        }
    }
}

/// `y += alpha Phi_b m^-1 Phi_b^T x` on every loaded grain, on the rows
/// `rows`: the rigid modes' extra compliance (quasi-static mode, lowered
/// rigid regularisation).
fn add_rigid(fr: &Frame, x: &[f64], y: &mut [f64], rows: Rows) {
    if fr.alpha_rigid() == 0.0 {
        return;
    }
    let nb = 2 * fr.n_outer;
    let rigid = &fr.scene.design.rigid;
    for g in 0..fr.n_grains {
        let xg = &x[nb * g..nb * (g + 1)];
        if xg.iter().any(|v| *v != 0.0) {
            rigid.add_boundary_runs(fr.alpha_rigid(), xg, fr.runs(g, rows), &mut y[nb * g..nb * (g + 1)]);
        }
    }
}

/// `S x` without the condensed compliance: `B K_eff^-1 B^T x`, one solve
/// per loaded grain (the direct path).
fn apply_s_by_solves(fr: &Frame, s_platen: f64, x: &[f64]) -> Vec<f64> {
    let design = &fr.scene.design;
    let chol = &design.factor.cholesky;
    let mut batch = Batch::default();
    let mut y = vec![0.0; x.len()];
    if batch.solve_boundary_loads(chol, &design.compliance, x, fr.n_grains) {
        batch.boundary_values(chol, &design.compliance, &mut y);
    }
    add_rigid(fr, x, &mut y, Rows::All);
    if fr.platen_free {
        y[fr.zp()] = s_platen * x[fr.zp()];
    }
    y
}

/// The Newton increment of the direct path, `delta = -(I + S A) ^-1 r` with
/// `A = U W V^T`, through the global system: `(K + B A B^T) w = -B A r`,
/// `delta = -r - B^T w` (`K`: every grain's `K_eff` and the platen's
/// stiffness; `B`: the embedding of the boundary increments), factored
/// afresh.
fn newton_increment_direct(fr: &Frame, s_platen: f64, cols: &[Col], r: &[f64], lu: &mut DirectLu) -> Result<Vec<f64>> {
    let mut delta: Vec<f64> = r.iter().map(|v| -v).collect();
    if cols.is_empty() {
        return Ok(delta);
    }
    let design = &fr.scene.design;
    let dofs = &design.compliance.dofs;
    let n = design.model.n_dofs();
    let nb = 2 * fr.n_outer;
    let zp = fr.zp();
    let total = fr.n_grains * n + usize::from(fr.platen_free);
    let map = |i: usize| {
        if i >= zp {
            fr.n_grains * n
        } else {
            (i / nb) * n + dofs[i % nb]
        }
    };
    let symmetric = cols.iter().all(Col::symmetric);
    // A r, in the boundary space.
    let mut ar = vec![0.0; r.len()];
    for c in cols {
        let vr: f64 = (0..c.len).map(|e| c.vval[e] * r[c.idx[e]]).sum();
        for e in 0..c.len {
            ar[c.idx[e]] += c.weight * c.val[e] * vr;
        }
    }
    // K + B A B^T as triplets (the lower triangle when symmetric).
    let k_lower = design.model.combination_lower(design.factor.c_k, design.factor.c_m);
    let mut t: Vec<faer::sparse::Triplet<usize, usize, f64>> = Vec::new();
    for g in 0..fr.n_grains {
        let o = g * n;
        for col in 0..n {
            let range = k_lower.col_ptr()[col]..k_lower.col_ptr()[col + 1];
            for (row, v) in k_lower.row_idx()[range.clone()].iter().zip(&k_lower.val()[range]) {
                t.push(faer::sparse::Triplet::new(o + row, o + col, *v));
                if !symmetric && *row != col {
                    t.push(faer::sparse::Triplet::new(o + col, o + row, *v));
                }
            }
        }
    }
    if fr.platen_free {
        t.push(faer::sparse::Triplet::new(total - 1, total - 1, 1.0 / s_platen));
    }
    for c in cols {
        for e in 0..c.len {
            for f in 0..c.len {
                let (row, col) = (map(c.idx[e]), map(c.idx[f]));
                if !symmetric || row >= col {
                    t.push(faer::sparse::Triplet::new(row, col, c.weight * c.val[e] * c.vval[f]));
                }
            }
        }
    }
    let a = crate::fem::sparse::from_triplets(total, &t)?;
    let mut w = vec![0.0; total];
    for (i, v) in ar.iter().enumerate() {
        if *v != 0.0 {
            w[map(i)] -= v;
        }
    }
    if fr.alpha_rigid() == 0.0 {
        solve_sparse(&a, symmetric, &mut w, 1, "global contact system", lu)?;
    } else {
        // The grains' matrices with their rigid modes regularised by `c`
        // instead of `c0`: `A - Y D Y^T`, `Y = M Phi` on each grain,
        // `D = (c0 - c) m^-1`; solved by Woodbury with the sparse `A`:
        // `w = A^-1 v + A^-1 Y (D^-1 - Y^T A^-1 Y)^-1 Y^T A^-1 v`.
        let rigid = &design.rigid;
        let k = 3 * fr.n_grains;
        let mut x = vec![0.0; total * (1 + k)];
        x[..total].copy_from_slice(&w);
        for g in 0..fr.n_grains {
            for j in 0..3 {
                let col = &mut x[total * (1 + 3 * g + j)..total * (2 + 3 * g + j)];
                for (d, mp) in rigid.m_phi.iter().enumerate() {
                    col[g * n + d] = mp[j];
                }
            }
        }
        solve_sparse(&a, symmetric, &mut x, 1 + k, "global contact system", lu)?;
        // D^-1 = m / (c0 - c).
        let (c0, c) = fr.c_rigid;
        let d_inv_scale = 1.0 / (c0 - c);
        let mut e = nalgebra::DMatrix::<f64>::zeros(k, k);
        let mut yv = nalgebra::DVector::<f64>::zeros(k);
        for g in 0..fr.n_grains {
            for i in 0..3 {
                let ym = |col: usize| -> f64 { (0..n).map(|d| rigid.m_phi[d][i] * x[total * col + g * n + d]).sum() };
                yv[3 * g + i] = ym(0);
                for gg in 0..fr.n_grains {
                    for j in 0..3 {
                        e[(3 * g + i, 3 * gg + j)] = -ym(1 + 3 * gg + j);
                    }
                }
                for j in 0..3 {
                    e[(3 * g + i, 3 * g + j)] += d_inv_scale * rigid.m[i][j];
                }
            }
        }
        let coef = e.lu().solve(&yv).ok_or_else(|| {
            Error::Numerical("the rigid-mode Woodbury matrix of the global system is singular".into())
        })?;
        w.copy_from_slice(&x[..total]);
        for (c, v) in coef.iter().enumerate() {
            let col = &x[total * (1 + c)..total * (2 + c)];
            for (wi, ci) in w.iter_mut().zip(col) {
                *wi += v * ci;
            }
        }
    }
    for (i, d) in delta.iter_mut().enumerate() {
        *d -= w[map(i)];
    }
    keep_near(fr, &mut delta);
    Ok(delta)
}

/// The residual `z - b + S f` on the near rows (0 on the others), into `r`.
fn residual(fr: &Frame, s_platen: f64, z: &[f64], b: &[f64], f: &[f64], r: &mut Vec<f64>) {
    apply_s_into(fr, s_platen, f, Rows::Near, r);
    for o in fr.near_ranges().flatten() {
        r[o] += z[o] - b[o];
    }
}

/// `z` on the near rows, `b - S f` on the others: the boundary increments
/// of every node once Newton has solved for the near ones.
fn complete(fr: &Frame, s_platen: f64, z: &[f64], b: &[f64], f: &[f64]) -> Vec<f64> {
    let sf = apply_s(fr, s_platen, f, Rows::All);
    let mut out: Vec<f64> = b.iter().zip(&sf).map(|(b, s)| b - s).collect();
    for (i, _) in fr.near.iter().enumerate().filter(|(_, near)| **near) {
        out[2 * i] = z[2 * i];
        out[2 * i + 1] = z[2 * i + 1];
    }
    if fr.platen_free {
        out[fr.zp()] = z[fr.zp()];
    }
    out
}

/// What the candidates of a converged solve missed: the contacts of a
/// detection over every node at the completed increments (`next`, sorted
/// by id) within the penalty law's force band that the candidates' own
/// detection did not find, and the outer nodes (grain-major) outside the
/// near set that a converged force acts on.
fn escaped(fr: &Frame, next: &[Contact], ev: &Evaluation) -> (Vec<Candidate>, Vec<usize>) {
    let band = NORMAL_SMOOTHING_REL * fr.params.mesh.size_m;
    let missing = next
        .iter()
        .filter(|c| c.gap < band && ev.detected.binary_search(&c.id).is_err())
        .map(Candidate::of)
        .collect();
    let n = fr.n_outer;
    let mut off: Vec<usize> = ev
        .forces
        .iter()
        .flat_map(|c| c.contact.nodes[..c.contact.n_nodes].iter())
        .filter_map(|node| match *node {
            BodyNode::Grain { grain, pos } => Some(grain as usize * n + pos as usize),
            _ => None,
        })
        .filter(|&i| !fr.near[i])
        .collect();
    off.sort_unstable();
    off.dedup();
    (missing, off)
}

/// A column's entries within one block, with block-local indices.
#[derive(Clone, Copy)]
struct Part {
    /// The column's position in C's elimination order.
    k: usize,
    n: usize,
    local: [usize; 7],
    val: [f64; 7],
    vval: [f64; 7],
    /// `Phi_b^T` of `val` and of `vval` over the grain (the rigid modes'
    /// coordinates of the part; used when `alpha_rigid()` is not 0).
    pu: [f64; 3],
    pv: [f64; 3],
}

/// The Newton increment `delta` of `(I + S U W V^T) delta = -r` over the
/// tangent's terms `cols`.
///
/// Below `SLIP_COUPLING_MU` in quasi-static mode the friction coupling is
/// left out (the symmetric tangent: Newton loses a factor of about mu per
/// iteration): there the grains' rigid modes, nearly free, make the
/// coupling no small perturbation of `C`, and its refinement
/// ([`tangent_increment`]) cost five donuts 2.5 times their time.
///
/// With the friction coupling at high friction the tangent can be
/// nearly singular: an increment far larger than the residual (with the
/// symmetric tangent, whose eigenvalues are at least 1, it is no larger)
/// points along that direction, and the line search only crawls. Such an
/// increment is made again on the symmetric tangent.
fn newton_increment(
    fr: &Frame,
    s_platen: f64,
    cols: &[Col],
    r: &[f64],
    cm: &mut CMemory,
    delta: &mut Vec<f64>,
    reuse: Reuse,
) -> Result<bool> {
    let symmetric = || -> Vec<Col> { cols.iter().map(Col::symmetric_part).collect() };
    let low = fr.params.contact.friction < SLIP_COUPLING_MU;
    if low && !matches!(fr.scene.design.factor.scheme, Scheme::Newmark { .. }) {
        return tangent_increment(fr, s_platen, &symmetric(), r, cm, delta, reuse);
    }
    let reused = tangent_increment(fr, s_platen, cols, r, cm, delta, reuse)?;
    if low || cols.iter().all(Col::symmetric) || fr.near_norm(delta) <= SINGULAR_STEP * fr.near_norm(r) {
        return Ok(reused);
    }
    tangent_increment(fr, s_platen, &symmetric(), r, cm, delta, reuse)
}

/// The increment of [`newton_increment`] on the terms `cols` as they are,
/// into `delta`, by Woodbury for the Newton matrix `I + S U W V^T`:
/// `delta = -r + S U C^-1 V^T r`, `C = W^-1 + V^T S U`; through the
/// kept C as `reuse` allows (see [`Reuse`], [`KeptC`]). Returns whether
/// it solved through a kept C bordered (no factorisation made, and the
/// increment exact only if the border was empty); `false` for a fresh
/// factorisation or the kept one of the same terms.
fn tangent_increment(
    fr: &Frame,
    s_platen: f64,
    cols: &[Col],
    r: &[f64],
    cm: &mut CMemory,
    delta: &mut Vec<f64>,
    reuse: Reuse,
) -> Result<bool> {
    if fr.direct {
        delta.clear();
        delta.extend(newton_increment_direct(fr, s_platen, cols, r, &mut cm.direct_lu)?);
        cm.factorisations += 1;
        return Ok(false);
    }
    let m = cols.len();
    // `delta`, as `r`, is zero off the near rows (see Frame::near_ranges).
    if delta.len() != r.len() {
        delta.clear();
        delta.resize(r.len(), 0.0);
    }
    #[cfg(test)]
    fr.assert_near_only(delta);
    for i in fr.near_ranges().flatten() {
        delta[i] = -r[i];
    }
    if m == 0 {
        return Ok(false);
    }
    // Below SLIP_COUPLING_MU, C is assembled from `v` on both sides (the
    // symmetric C0 = W^-1 + V^T S V) and the friction coupling `U - V`
    // (order mu) enters by one step of refinement below.
    let low = fr.params.contact.friction < SLIP_COUPLING_MU;
    let all_symmetric = cols.iter().all(Col::symmetric);
    let coupled = low && !all_symmetric;
    let mode = CMode {
        symmetric: low || all_symmetric,
        low,
        s_platen: s_platen.to_bits(),
        alpha_rigid: fr.alpha_rigid().to_bits(),
        nz: r.len(),
    };
    let mut kept = cm.kept.take();
    // The kept factorisation is of these very terms (Cholesky only): it is
    // this C, and its increment is the fresh one's, bit for bit.
    let identical = reuse == Reuse::Identical
        && kept.as_ref().is_some_and(|k| {
            k.mode == mode
                && k.chol.is_some()
                && k.cols.len() == m
                && k.cols.iter().zip(cols).all(|(a, b)| a.identical(b))
        });
    let reused = reuse == Reuse::Bordered
        && kept.as_ref().is_some_and(|k| k.mode == mode)
        && cm.border.build(
            fr,
            s_platen,
            cols,
            kept.as_ref().expect("checked"),
            &mut cm.lu,
            &mut cm.ws,
        );
    if identical {
        cm.border.identity(m);
    } else if !reused {
        if let Some(c) = kept.as_mut().and_then(|k| k.chol.take()) {
            c.recycle(&mut cm.factor);
        }
        let memory = kept.take().or_else(|| cm.spare.take());
        kept = Some(factorise_c(fr, s_platen, cols, cm, mode, memory)?);
        cm.factorisations += 1;
        cm.border.identity(m);
    }
    let k = kept.as_ref().expect("kept or made");
    let border = &mut cm.border;
    let slot = std::mem::take(&mut border.slot);
    // The terms as the solve sees them: a kept term by its kept values
    // (below SLIP_COUPLING_MU, `u` is the kept `v` with the current
    // friction coupling `u - v`).
    let col = |q: usize| -> &Col {
        match slot[q] {
            Some(q0) => &k.cols[q0],
            None => &cols[q],
        }
    };
    let u_val = |q: usize, e: usize| -> f64 {
        let (c, now) = (col(q), &cols[q]);
        match (low, c.vval[e] == now.vval[e]) {
            (true, true) => now.val[e],
            (true, false) => c.vval[e] + (now.val[e] - now.vval[e]),
            (false, _) => c.val[e],
        }
    };
    // V^T x over the current terms.
    let v_t = |x: &[f64], out: &mut Vec<f64>| {
        out.clear();
        out.extend((0..m).map(|q| {
            let c = col(q);
            (0..c.len).map(|e| c.vval[e] * x[c.idx[e]]).sum::<f64>()
        }));
    };
    let mut y = Vec::with_capacity(m);
    v_t(r, &mut y);
    let mut w = vec![0.0; m];
    border.solve(k, &slot, &mut cm.lu, &mut cm.ws, &y, &mut w);
    #[cfg(test)]
    if reused {
        let eff: Vec<Col> = (0..m).map(|q| *col(q)).collect();
        tests::check_border(
            fr,
            s_platen,
            mode,
            &eff,
            &y,
            &w,
            border.gained.len() + border.lost.len(),
        );
    }
    if coupled {
        // C = C0 + V^T S (U - V): w -= C0^-1 V^T S (U - V) w, which
        // leaves an error of order mu^2 in w (Newton then contracts by
        // about mu^2 instead of mu per iteration near the solution).
        let q = cm.u_w.zeroed(r.len());
        for (c, &wq) in cols.iter().zip(&w) {
            for e in 0..c.len {
                q.add(c.idx[e], (c.val[e] - c.vval[e]) * wq);
            }
        }
        apply_s_into(fr, s_platen, &q.v, Rows::Near, &mut cm.s_u_w);
        v_t(&cm.s_u_w, &mut y);
        let mut dw = vec![0.0; m];
        border.solve(k, &slot, &mut cm.lu, &mut cm.ws, &y, &mut dw);
        for (wi, d) in w.iter_mut().zip(&dw) {
            *wi -= d;
        }
    }
    let g = cm.u_w.zeroed(r.len());
    for (q, &wq) in w.iter().enumerate() {
        let c = col(q);
        for e in 0..c.len {
            g.add(c.idx[e], u_val(q, e) * wq);
        }
    }
    apply_s_into(fr, s_platen, &g.v, Rows::Near, &mut cm.s_u_w);
    for i in fr.near_ranges().flatten() {
        delta[i] += cm.s_u_w[i];
    }
    cm.border.slot = slot;
    cm.kept = kept;
    Ok(reused)
}

/// C for the terms `cols`, assembled and factorised afresh (`kept`: a kept
/// C whose memory to reuse, its factor already recycled).
fn factorise_c(
    fr: &Frame,
    s_platen: f64,
    cols: &[Col],
    cm: &mut CMemory,
    mode: CMode,
    mut kept: Option<KeptC>,
) -> Result<KeptC> {
    let m = cols.len();
    let CMode { low, symmetric, .. } = mode;
    let nb = 2 * fr.n_outer;
    let cmp = &fr.scene.design.compliance;
    let n_blocks = fr.n_grains + 1;
    let zp = fr.zp();
    // The block (grain, or the platen) of an entry, and its index there.
    let block = |i: usize| if i >= zp { (fr.n_grains, 0) } else { (i / nb, i % nb) };
    let asm = &mut cm.assembly;
    // The blocks each column touches (at most 3), in the order its entries
    // meet them.
    asm.keys.clear();
    asm.keys.extend(cols.iter().map(|c| col_blocks(fr, c).0));
    // C is sparse: two columns couple only through a grain (or the platen)
    // they both touch. It is assembled column by column straight into
    // compressed-column form in its elimination order (column `k` of the
    // assembled matrix is constraint `order[k]`, so the factorisation and
    // its solve permute nothing); when symmetric, only its lower triangle
    // (the Cholesky factorisation reads no more).
    let order = c_ordering(&asm.keys, n_blocks, !symmetric, &mut asm.group_order)?;
    let pos = &mut asm.pos;
    pos.clear();
    pos.resize(m, 0);
    for (k, &q) in order.iter().enumerate() {
        pos[q] = k;
    }
    // Each column's entries grouped by the block they touch, with
    // block-local indices; the columns visited in elimination order, so
    // each block's parts come in the order of their columns' positions (a
    // column's entries over one block come out sorted and, symmetric,
    // those below the diagonal start at its own part), and the column is
    // a merge of at most three sorted runs.
    let parts = &mut asm.parts;
    parts.iter_mut().for_each(Vec::clear);
    parts.resize_with(n_blocks, Vec::new);
    let part_of = &mut asm.part_of;
    part_of.clear();
    part_of.resize(m, ([(0, 0); 3], 0));
    for (k, &q) in order.iter().enumerate() {
        let c = &cols[q];
        for e in 0..c.len {
            let (bl, local) = block(c.idx[e]);
            let list = &mut parts[bl];
            if list.last().is_none_or(|p| p.k != k) {
                let (slots, n) = &mut part_of[q];
                slots[*n] = (bl, list.len());
                *n += 1;
                list.push(Part {
                    k,
                    n: 0,
                    local: [0; 7],
                    val: [0.0; 7],
                    vval: [0.0; 7],
                    pu: [0.0; 3],
                    pv: [0.0; 3],
                });
            }
            let p = list.last_mut().expect("just pushed");
            p.local[p.n] = local;
            p.val[p.n] = if low { c.vval[e] } else { c.val[e] };
            p.vval[p.n] = c.vval[e];
            p.n += 1;
        }
    }
    let alpha = fr.alpha_rigid();
    if alpha != 0.0 {
        let phi_b = &fr.scene.design.rigid.phi_b;
        for list in &mut parts[..fr.n_grains] {
            for p in list.iter_mut() {
                for e in 0..p.n {
                    let ph = phi_b[p.local[e]];
                    for ((u, v), f) in p.pu.iter_mut().zip(p.pv.iter_mut()).zip(ph) {
                        *u += f * p.val[e];
                        *v += f * p.vval[e];
                    }
                }
            }
        }
    }
    let rigid = &fr.scene.design.rigid;
    let (mut col_ptr, mut row_idx, mut values) = std::mem::take(&mut asm.csc);
    col_ptr.clear();
    row_idx.clear();
    values.clear();
    let runs = &mut asm.runs;
    col_ptr.push(0);
    for (k, &q) in order.iter().enumerate() {
        let c = &cols[q];
        let (slots, n_runs) = part_of[q];
        for (run, &(bl, kk)) in runs.iter_mut().zip(&slots[..n_runs]) {
            run.clear();
            let b = &parts[bl][kk];
            // alpha m^-1 Phi_b^T u_q: the rigid modes' extra compliance.
            let mq = if alpha != 0.0 && bl < fr.n_grains {
                rigid.times_m_inv(b.pu).map(|v| alpha * v)
            } else {
                [0.0; 3]
            };
            let list = &parts[bl];
            let first = if symmetric { kk } else { 0 };
            if bl == fr.n_grains {
                let vb: f64 = b.val[..b.n].iter().sum();
                for a in &list[first..] {
                    let va: f64 = a.vval[..a.n].iter().sum();
                    run.push((a.k, va * s_platen * vb));
                }
            } else {
                // (V^T S U)_aq over this grain: a few entries of S (a
                // part has 2, 4 or 6 of them: one to three nodes).
                let above = &list[first..];
                match b.n {
                    2 => grain_terms::<2>(&cmp.s, nb, b, above, mq, run),
                    4 => grain_terms::<4>(&cmp.s, nb, b, above, mq, run),
                    6 => grain_terms::<6>(&cmp.s, nb, b, above, mq, run),
                    _ => grain_terms::<0>(&cmp.s, nb, b, above, mq, run),
                }
            }
        }
        // The diagonal's W^-1, then the merge (a row met in two blocks, a
        // column sharing two grains with this one, sums).
        let start = row_idx.len();
        if n_runs == 0 {
            row_idx.push(k);
            values.push(1.0 / c.weight);
        }
        let mut heads = [0usize; 3];
        loop {
            let mut next = usize::MAX;
            for (run, &h) in runs.iter().zip(&heads).take(n_runs) {
                if let Some(&(row, _)) = run.get(h) {
                    next = next.min(row);
                }
            }
            if next == usize::MAX {
                break;
            }
            let mut v = if next == k { 1.0 / c.weight } else { 0.0 };
            for (run, h) in runs.iter().zip(heads.iter_mut()).take(n_runs) {
                if let Some(&(row, x)) = run.get(*h) {
                    if row == next {
                        v += x;
                        *h += 1;
                    }
                }
            }
            row_idx.push(next);
            values.push(v);
        }
        debug_assert!(row_idx[start..].windows(2).all(|w| w[0] < w[1]));
        debug_assert!(!symmetric || row_idx.get(start) == Some(&k));
        col_ptr.push(row_idx.len());
    }
    let cmat = SparseColMat::<usize, f64>::new(SymbolicSparseColMat::new_checked(m, m, col_ptr, None, row_idx), values);
    let result = (|| -> Result<KeptC> {
        let chol = if symmetric {
            let cached = (cm.chol_analysis.as_ref())
                .filter(|(pattern, _)| pattern.is(cmat.symbolic()))
                .map(|(_, sym)| sym.clone());
            #[cfg(test)]
            let hit = cached.is_some();
            let sym = match cached {
                Some(sym) => Ok(sym),
                None => crate::fem::sparse::analyse_in_order(&cmat).inspect(|sym| {
                    let (pattern, kept) = (cm.chol_analysis).get_or_insert_with(|| (Pattern::default(), sym.clone()));
                    pattern.set(cmat.symbolic());
                    *kept = sym.clone();
                }),
            };
            let chol = sym
                .and_then(|sym| Cholesky::factorize_in(sym, &cmat, &mut cm.factor))
                .map_err(|e| Error::Numerical(format!("contact matrix C is not positive definite ({e})")))?;
            #[cfg(test)]
            tests::check_analysis(&cmat, &chol, hit);
            Some(chol)
        } else {
            cm.lu.factorize(&cmat)?;
            None
        };
        let k = kept.get_or_insert_with(KeptC::default);
        k.mode = mode;
        k.cols.clear();
        k.cols.extend_from_slice(cols);
        k.pos.clone_from(&asm.pos);
        k.on_block.iter_mut().for_each(Vec::clear);
        k.on_block.resize_with(n_blocks, Vec::new);
        for (q, key) in asm.keys.iter().enumerate() {
            for &bl in key.iter().take_while(|&&bl| bl != usize::MAX) {
                k.on_block[bl].push(q);
            }
        }
        k.chol = chol;
        Ok(kept.take().expect("made above"))
    })();
    let (pattern, values) = cmat.into_parts();
    let (_, _, col_ptr, _, row_idx) = pattern.into_parts();
    cm.assembly.csc = (col_ptr, row_idx, values);
    result
}

/// What a kept C was made for ([`KeptC`]): a Cholesky or an LU
/// factorisation, assembled from `v` on both sides or not (below
/// `SLIP_COUPLING_MU` it always is), the platen's compliance, the length
/// of `z`. Another mode factorises afresh.
#[derive(Clone, Copy, PartialEq, Default)]
struct CMode {
    symmetric: bool,
    /// Below `SLIP_COUPLING_MU`: C from `v` on both sides.
    low: bool,
    s_platen: u64,
    /// The rigid modes' extra compliance ([`Frame::alpha_rigid`]; 0 in
    /// dynamic mode): a quasi-static solve's own, which C's terms hold.
    alpha_rigid: u64,
    nz: usize,
}

/// A factorised C and the tangent's terms it was assembled from, kept for
/// the Newton iterations that follow: a later iteration's C differs from it
/// by the terms that came or went with the active set (a few a step) and by
/// the small change of every kept term's geometry over an iterate's move
/// (micrometres against segments of 0.13 mm), which the kept tangent
/// leaves out. Its increment is then that of a nearby tangent, solved
/// exactly ([`Border`]); the residual is exact, so the solution is the
/// same, and an iteration that does not contract enough is made again on
/// a fresh tangent (see `KEPT_CONTRACTION`).
#[derive(Default)]
struct KeptC {
    mode: CMode,
    /// The terms, in their evaluation's order (by contact, a tangential
    /// term before its normal one).
    cols: Vec<Col>,
    /// Each term's position in C's elimination order.
    pos: Vec<usize>,
    /// The terms touching each block (grain, then the platen).
    on_block: Vec<Vec<usize>>,
    /// The Cholesky factor (symmetric C); `None`: the LU in [`LuCache`].
    chol: Option<Cholesky>,
}

/// A later iteration's C through a kept one's factorisation `C0` (terms
/// `F`, kept or lost): the terms gained bordered on, the lost ones held at
/// zero by multipliers,
/// `[C0 B E_l; B_l C_gg 0; E_l^T 0 0] [w_F; w_g; mu] = [y_F; y_g; 0]`,
/// solved by eliminating `w_F = x0 - X s` (`x0 = C0^-1 y_F`,
/// `X = C0^-1 [B E_l]`) and the small dense system
/// `Q s = [B_l; E_l^T] x0 - [y_g; 0]`, `Q = [B_l; E_l^T] X - [C_gg 0; 0 0]`.
/// A term is kept where its contact, kind and nodes (and, from
/// `SLIP_COUPLING_MU` on, its symmetry) are those of a kept term: its kept
/// values stand for it (the tangent a little off, its inverse exact).
#[derive(Default)]
struct Border {
    /// Each current term's kept term (`None`: gained).
    slot: Vec<Option<usize>>,
    /// The gained terms (current indices) and the lost ones (kept indices).
    gained: Vec<usize>,
    lost: Vec<usize>,
    /// `X`, `m0 x p` column-major, rows in C0's elimination order.
    x: Vec<f64>,
    /// `B_l`'s rows (`p_g` of them over C0's elimination order): their
    /// non-zeros (a gained term couples only to the kept terms on its
    /// grains, some 70 of 2400 at 137 grains), and where each row starts.
    bl: Vec<(usize, f64)>,
    bl_start: Vec<usize>,
    /// The LU factors of `Q` (`p x p`, row-major) and their row pivots.
    q: Vec<f64>,
    piv: Vec<usize>,
    /// Scratch over C0's terms: right-hand sides, and a visit mark.
    y0: Vec<f64>,
    mark: Vec<usize>,
    t: Vec<f64>,
}

impl CMemory {
    /// Drops the kept C (the next increment factorises afresh).
    fn drop_kept(&mut self) {
        if let Some(mut k) = self.kept.take() {
            if let Some(c) = k.chol.take() {
                c.recycle(&mut self.factor);
            }
            self.spare = Some(k);
        }
    }
}

/// The blocks (grains, then the platen) a term of C touches, at most
/// three, in the order its entries meet them (`usize::MAX` after), and
/// how many.
fn col_blocks(fr: &Frame, c: &Col) -> ([usize; 3], usize) {
    let (nb, zp) = (2 * fr.n_outer, fr.zp());
    let mut key = [usize::MAX; 3];
    let mut n = 0;
    for &i in &c.idx[..c.len] {
        let bl = if i >= zp { fr.n_grains } else { i / nb };
        if !key[..n].contains(&bl) {
            key[n] = bl;
            n += 1;
        }
    }
    (key, n)
}

/// `(V^T S U)_ab`: term `a`'s `v` against term `b`'s values `bu` through
/// the blocks they share (without the diagonal's `W^-1`; dynamic mode:
/// no rigid-mode compliance).
fn c_entry(fr: &Frame, s_platen: f64, a: &Col, b: &Col, bu: &[f64; 7]) -> f64 {
    let (nb, zp) = (2 * fr.n_outer, fr.zp());
    let s = &fr.scene.design.compliance.s;
    let mut v = 0.0;
    for e in 0..a.len {
        let i = a.idx[e];
        for (&j, &bf) in b.idx[..b.len].iter().zip(bu) {
            let sij = if i >= zp || j >= zp {
                if i >= zp && j >= zp {
                    s_platen
                } else {
                    continue;
                }
            } else if i / nb != j / nb {
                continue;
            } else {
                s[(i % nb) * nb + j % nb]
            };
            v += a.vval[e] * sij * bf;
        }
    }
    v
}

impl Border {
    /// No border: the current terms are the kept C's, in its order.
    fn identity(&mut self, m: usize) {
        self.slot.clear();
        self.slot.extend((0..m).map(Some));
        self.gained.clear();
        self.lost.clear();
    }

    /// Matches the current terms `cols` against the kept C's and, where at
    /// most `KEPT_MAX_CHANGES` differ, factors the border; `false`: C is
    /// to be factorised afresh.
    fn build(
        &mut self,
        fr: &Frame,
        s_platen: f64,
        cols: &[Col],
        k: &KeptC,
        lu: &mut LuCache,
        ws: &mut SolveWorkspace,
    ) -> bool {
        let (m, m0) = (cols.len(), k.cols.len());
        self.slot.clear();
        self.gained.clear();
        self.lost.clear();
        let order = |c: &Col| (c.id, !c.tangential);
        let (mut i, mut j) = (0, 0);
        while i < m || j < m0 {
            let ord = match (cols.get(i), k.cols.get(j)) {
                (Some(a), Some(b)) => order(a).cmp(&order(b)),
                (Some(_), None) => std::cmp::Ordering::Less,
                _ => std::cmp::Ordering::Greater,
            };
            match ord {
                std::cmp::Ordering::Equal => {
                    if cols[i].same_term(&k.cols[j], k.mode.low) {
                        self.slot.push(Some(j));
                    } else {
                        self.slot.push(None);
                        self.gained.push(i);
                        self.lost.push(j);
                    }
                    i += 1;
                    j += 1;
                }
                std::cmp::Ordering::Less => {
                    self.slot.push(None);
                    self.gained.push(i);
                    i += 1;
                }
                std::cmp::Ordering::Greater => {
                    self.lost.push(j);
                    j += 1;
                }
            }
        }
        let (pg, p) = (self.gained.len(), self.gained.len() + self.lost.len());
        if p == 0 {
            return true;
        }
        if p > KEPT_MAX_CHANGES.min(m0 / KEPT_MIN_SHARE) || fr.alpha_rigid() != 0.0 {
            return false;
        }
        let u_of = |c: &Col| if k.mode.low { c.vval } else { c.val };
        // P = [B E_l] and B_l, over the kept terms sharing a block.
        self.x.clear();
        self.x.resize(m0 * p, 0.0);
        self.bl.clear();
        self.bl_start.clear();
        self.mark.clear();
        self.mark.resize(m0, usize::MAX);
        for (jj, &q) in self.gained.iter().enumerate() {
            self.bl_start.push(self.bl.len());
            let b = &cols[q];
            let bu = u_of(b);
            let (blocks, nbl) = col_blocks(fr, b);
            for &bl in &blocks[..nbl] {
                for &a0 in &k.on_block[bl] {
                    if self.mark[a0] == jj {
                        continue;
                    }
                    self.mark[a0] = jj;
                    let a = &k.cols[a0];
                    let pa = k.pos[a0];
                    self.x[jj * m0 + pa] = c_entry(fr, s_platen, a, b, &bu);
                    self.bl.push((pa, c_entry(fr, s_platen, b, a, &u_of(a))));
                }
            }
            // In C0's order: the sums below add what a dense row would, in
            // its order (the same rounding).
            let start = self.bl_start[jj];
            self.bl[start..].sort_unstable_by_key(|&(t, _)| t);
        }
        self.bl_start.push(self.bl.len());
        for (ii, &l) in self.lost.iter().enumerate() {
            self.x[(pg + ii) * m0 + k.pos[l]] = 1.0;
        }
        k.solve(lu, ws, &mut self.x, p);
        // Q, row-major.
        self.q.clear();
        self.q.resize(p * p, 0.0);
        for jj in 0..pg {
            let row = &self.bl[self.bl_start[jj]..self.bl_start[jj + 1]];
            for col in 0..p {
                let xc = &self.x[col * m0..(col + 1) * m0];
                let mut v: f64 = row.iter().map(|&(t, a)| a * xc[t]).sum();
                if col < pg {
                    let (a, b) = (&cols[self.gained[jj]], &cols[self.gained[col]]);
                    v -= c_entry(fr, s_platen, a, b, &u_of(b));
                    if jj == col {
                        v -= 1.0 / a.weight;
                    }
                }
                self.q[jj * p + col] = v;
            }
        }
        for (ii, &l) in self.lost.iter().enumerate() {
            for col in 0..p {
                self.q[(pg + ii) * p + col] = self.x[col * m0 + k.pos[l]];
            }
        }
        lu_in_place(&mut self.q, p, &mut self.piv)
    }

    /// `w = C^-1 y` over the current terms (`y`, `w` in their order), C
    /// as [`Border::build`] made it.
    fn solve(
        &mut self,
        k: &KeptC,
        slot: &[Option<usize>],
        lu: &mut LuCache,
        ws: &mut SolveWorkspace,
        y: &[f64],
        w: &mut [f64],
    ) {
        let m0 = k.cols.len();
        let (pg, p) = (self.gained.len(), self.gained.len() + self.lost.len());
        self.y0.clear();
        self.y0.resize(m0, 0.0);
        for (q, slot) in slot.iter().enumerate() {
            if let Some(q0) = slot {
                self.y0[k.pos[*q0]] = y[q];
            }
        }
        k.solve(lu, ws, &mut self.y0, 1);
        if p > 0 {
            self.t.clear();
            for jj in 0..pg {
                let row = &self.bl[self.bl_start[jj]..self.bl_start[jj + 1]];
                let v: f64 = row.iter().map(|&(t, a)| a * self.y0[t]).sum();
                self.t.push(v - y[self.gained[jj]]);
            }
            for &l in &self.lost {
                self.t.push(self.y0[k.pos[l]]);
            }
            lu_solve(&self.q, p, &self.piv, &mut self.t);
            for (col, &sv) in self.t.iter().enumerate() {
                for (y0, x) in self.y0.iter_mut().zip(&self.x[col * m0..(col + 1) * m0]) {
                    *y0 -= x * sv;
                }
            }
            for (jj, &q) in self.gained.iter().enumerate() {
                w[q] = self.t[jj];
            }
        }
        for (q, slot) in slot.iter().enumerate() {
            if let Some(q0) = slot {
                w[q] = self.y0[k.pos[*q0]];
            }
        }
    }
}

impl KeptC {
    /// Solves `C0 x = b` in place for `k` right-hand sides (column-major,
    /// in C0's elimination order).
    fn solve(&self, lu: &mut LuCache, ws: &mut SolveWorkspace, x: &mut [f64], k: usize) {
        match &self.chol {
            Some(c) => c.solve_many_in_place(x, k, ws),
            None => lu.solve_many(x, k),
        }
    }
}

/// LU factorisation with partial pivoting of the dense `n x n` row-major
/// `a`, in place; `false` where a pivot is zero or not finite.
fn lu_in_place(a: &mut [f64], n: usize, piv: &mut Vec<usize>) -> bool {
    piv.clear();
    for c in 0..n {
        let p = (c..n)
            .max_by(|&i, &j| a[i * n + c].abs().total_cmp(&a[j * n + c].abs()))
            .expect("rows left");
        let d = a[p * n + c];
        if d == 0.0 || !d.is_finite() {
            return false;
        }
        piv.push(p);
        if p != c {
            for k in 0..n {
                a.swap(c * n + k, p * n + k);
            }
        }
        for i in c + 1..n {
            let l = a[i * n + c] / d;
            a[i * n + c] = l;
            for k in c + 1..n {
                a[i * n + k] -= l * a[c * n + k];
            }
        }
    }
    true
}

/// Solves with [`lu_in_place`]'s factors, `b` in place.
fn lu_solve(a: &[f64], n: usize, piv: &[usize], b: &mut [f64]) {
    for (c, &p) in piv.iter().enumerate() {
        b.swap(c, p);
    }
    for i in 0..n {
        for k in 0..i {
            b[i] -= a[i * n + k] * b[k];
        }
    }
    for i in (0..n).rev() {
        for k in i + 1..n {
            b[i] -= a[i * n + k] * b[k];
        }
        b[i] /= a[i * n + i];
    }
}

/// The entries `(V^T S U)_ab + pv_a . mq` of C's column of the part `b`
/// over one grain (compliance `s`, row-major of order `nb`), for the parts
/// `above` of that grain, pushed to `run` as `(row, value)`. `N` is the
/// number of `b`'s entries (0: any), known at compile time for the
/// common parts (the inner loop then unrolls over `b`'s rows: without it
/// 39 peanuts took 11.04 to 11.38 s against 10.69 to 11.01 s side by
/// side), the sums in the same order either way.
fn grain_terms<const N: usize>(
    s: &[f64],
    nb: usize,
    b: &Part,
    above: &[Part],
    mq: [f64; 3],
    run: &mut Vec<(usize, f64)>,
) {
    let n = if N == 0 { b.n } else { N };
    // `S` is symmetric (exactly: it is stored symmetrised), so `S_ij` is
    // read from `b`'s rows, the same few for every part: they stay in
    // cache, where the rows of the other parts' entries are scattered
    // over the whole matrix.
    let rows: [&[f64]; 7] = std::array::from_fn(|f| {
        if f < n {
            &s[b.local[f] * nb..(b.local[f] + 1) * nb]
        } else {
            &[]
        }
    });
    let (rows, bv) = (&rows[..n], &b.val[..n]);
    for a in above {
        let mut acc = 0.0;
        for e in 0..a.n {
            let i = a.local[e];
            let mut inner = 0.0;
            for (row, &v) in rows.iter().zip(bv) {
                inner += row[i] * v;
            }
            acc += a.vval[e] * inner;
        }
        run.push((a.k, acc + a.pv[0] * mq[0] + a.pv[1] * mq[1] + a.pv[2] * mq[2]));
    }
}

/// A fill-reducing elimination order of C. Its columns that touch the same
/// blocks (grains, the platen) have the same pattern, so AMD runs on the
/// quotient graph of those groups (about 150 for 39 grains, against some
/// 800 columns and 30000 entries), and each group's columns follow each
/// other in that order: what AMD on C itself finds, through its
/// supervariables, at a fraction of the cost.
///
/// The groups' order depends on the groups alone (their blocks, in the
/// order their first columns come, and `squared`), which hold through most
/// iterations when contacts come and go within a grain pair: it is kept
/// in `kept` and reused for the same groups (the same AMD input, so the
/// same order).
fn c_ordering(
    keys: &[[usize; 3]],
    n_blocks: usize,
    squared: bool,
    kept: &mut Option<GroupOrder>,
) -> Result<Vec<usize>> {
    let m = keys.len();
    let mut group_of = vec![0usize; m];
    let mut groups: std::collections::HashMap<[usize; 3], usize> = std::collections::HashMap::new();
    let mut group_blocks: Vec<[usize; 3]> = Vec::new();
    for (q, key) in keys.iter().enumerate() {
        let mut key = *key;
        key.sort_unstable();
        group_of[q] = *groups.entry(key).or_insert_with(|| {
            group_blocks.push(key);
            group_blocks.len() - 1
        });
    }
    let mut members: Vec<Vec<usize>> = vec![Vec::new(); group_blocks.len()];
    for (q, &g) in group_of.iter().enumerate() {
        members[g].push(q);
    }
    let group_order = match kept {
        Some(k) if k.squared == squared && k.groups == group_blocks => k.order.clone(),
        _ => {
            let order = group_ordering(&group_blocks, n_blocks, squared)?;
            *kept = Some(GroupOrder {
                squared,
                groups: group_blocks,
                order: order.clone(),
            });
            order
        }
    };
    Ok(group_order
        .into_iter()
        .flat_map(|g| std::mem::take(&mut members[g]))
        .collect())
}

/// AMD on the graph of the column groups `group_blocks` (adjacent through
/// a block they share; `squared`: or through a group adjacent to both).
fn group_ordering(group_blocks: &[[usize; 3]], n_blocks: usize, squared: bool) -> Result<Vec<usize>> {
    // Groups on each block, then groups adjacent through a block.
    let mut on_block: Vec<Vec<usize>> = vec![Vec::new(); n_blocks];
    for (g, key) in group_blocks.iter().enumerate() {
        for &bl in key.iter().filter(|&&b| b != usize::MAX) {
            on_block[bl].push(g);
        }
    }
    let adjacent: Vec<Vec<usize>> = group_blocks
        .iter()
        .enumerate()
        .map(|(g, key)| {
            let mut a: Vec<usize> = key
                .iter()
                .filter(|&&b| b != usize::MAX)
                .flat_map(|&bl| on_block[bl].iter().copied())
                .filter(|&h| h != g)
                .collect();
            a.sort_unstable();
            a.dedup();
            a
        })
        .collect();
    // For LU the pattern of C^T C (groups two apart), whose Cholesky
    // structure bounds the factors under any row pivoting.
    let adjacent = if squared {
        adjacent
            .iter()
            .enumerate()
            .map(|(g, a)| {
                let mut a2: Vec<usize> = a
                    .iter()
                    .flat_map(|&h| adjacent[h].iter().copied())
                    .chain(a.iter().copied())
                    .filter(|&h| h != g)
                    .collect();
                a2.sort_unstable();
                a2.dedup();
                a2
            })
            .collect()
    } else {
        adjacent
    };
    crate::fem::sparse::amd_order(&adjacent)
}

/// Solves `a x = b` in place (`x` holds `b`): supernodal Cholesky of the
/// lower triangle `a` when `symmetric` (the columns of one grain's
/// constraints couple densely, so supernodes pay), else LU of the full `a`
/// (its analysis kept in `lu`).
fn solve_sparse(
    a: &SparseColMat<usize, f64>,
    symmetric: bool,
    x: &mut [f64],
    k: usize,
    what: &str,
    lu: &mut DirectLu,
) -> Result<()> {
    if symmetric {
        let chol = crate::fem::sparse::analyse(a)
            .and_then(|sym| Cholesky::factorize(sym, a))
            .map_err(|e| Error::Numerical(format!("{what} is not positive definite ({e})")))?;
        let mut ws = SolveWorkspace::new(&chol, k);
        chol.solve_many_in_place(x, k, &mut ws);
    } else {
        lu.solve(a, x, k, what)?;
    }
    Ok(())
}

/// Candidate body pairs for this step: grain pairs (none for one grain),
/// grain-disk pairs and grains near a wall.
fn broad_phase(fr: &mut Frame) {
    let scene = fr.scene;
    let r = fr.params.radius_m;
    let margin = 0.25 * r;
    let n_outer = fr.n_outer;
    let dofs = &scene.design.compliance.dofs;
    let centres: Vec<Point> = scene
        .grains
        .iter()
        .map(|g| {
            let (mut mx, mut my) = (0.0, 0.0);
            for k in 0..n_outer {
                mx += g.state.u[dofs[2 * k]];
                my += g.state.u[dofs[2 * k + 1]];
            }
            let m = rotate([mx / n_outer as f64, my / n_outer as f64], g.theta);
            [g.centre[0] + m[0], g.centre[1] + m[1]]
        })
        .collect();
    let ng = centres.len();
    let mut bodies: Vec<BodyBox> = centres.iter().map(|&c| BodyBox { centre: c, radius_m: r }).collect();
    let nb = scene.bottom.len();
    bodies.extend(scene.bottom.iter().map(|d| BodyBox {
        centre: d.centre,
        radius_m: d.radius_m,
    }));
    bodies.extend((0..scene.top_ref.len()).map(|k| BodyBox {
        centre: scene.top_disk_centre(k, 0.0),
        radius_m: scene.top_ref[k].radius_m,
    }));
    for (i, j) in candidate_pairs(&bodies, margin) {
        if i >= ng {
            continue; // disk-disk
        }
        if j < ng {
            fr.pairs.push((i, j));
        } else if j < ng + nb {
            fr.disks.push((i, Master::BottomDisk((j - ng) as u32)));
        } else {
            fr.disks.push((i, Master::TopDisk((j - ng - nb) as u32)));
        }
    }
    let lx = scene.layout.width_m();
    for (i, c) in centres.iter().enumerate() {
        if c[0] - r - margin < 0.0 {
            fr.walls.push((i, Master::LeftWall));
        }
        if c[0] + r + margin > lx {
            fr.walls.push((i, Master::RightWall));
        }
    }
}

/// The identity of the contact of grain `g`'s outer node `k` with `master`, and that node.
fn slave_node(g: usize, k: usize, master: Master) -> (ContactId, BodyNode) {
    (
        ContactId {
            grain: g as u32,
            pos: k as u32,
            master,
        },
        BodyNode::Grain {
            grain: g as u32,
            pos: k as u32,
        },
    )
}

/// `1/c - 1/c0` for `(c0, c)` (0 in dynamic mode, `(0, 0)`).
fn rigid_alpha((c0, c): (f64, f64)) -> f64 {
    if c > 0.0 {
        1.0 / c - 1.0 / c0
    } else {
        0.0
    }
}

/// Narrow phase over every outer node at boundary increments `z`: every
/// node contact with a gap below `max_gap`, by id.
fn detect_all(fr: &Frame, z: &[f64], max_gap: f64) -> Vec<Contact> {
    let scene = fr.scene;
    let d = &scene.design;
    let n = fr.n_outer;
    // Room for about what the candidates found (the last detection's
    // contacts): pushed one by one into an empty vector, they grew it
    // about eleven times a step on 39 peanuts (callgrind: 7083 growths
    // over 646 steps, 0.6 % of the instructions in their copies).
    let mut out = Vec::with_capacity(fr.candidates.len() + fr.candidates.len() / 4 + 16);
    let pos = positions(fr, z);
    let geom = geometry(fr, z, &pos, max_gap);
    for &(a, bgr) in &fr.pairs {
        for (slave, master) in [(a, bgr), (bgr, a)] {
            let mpts = &pos[master * n..(master + 1) * n];
            let Geometry { centre: c, reach, .. } = geom[master];
            for k in 0..n {
                let xs = pos[slave * n + k];
                let dx = [xs[0] - c[0], xs[1] - c[1]];
                if dx[0] * dx[0] + dx[1] * dx[1] > reach * reach {
                    continue;
                }
                let guess = segment_guess(fr, &geom, master, xs);
                let (id, sn) = slave_node(slave, k, Master::Grain(master as u32));
                let point = |j: usize| mpts[j];
                if let Some(ct) = node_boundary(
                    id,
                    sn,
                    xs,
                    master as u32,
                    point,
                    n,
                    guess,
                    None,
                    max_gap,
                    d.tributary_m[k],
                ) {
                    out.push(ct);
                }
            }
        }
    }
    for &(g, m) in &fr.disks {
        let Some((centre, radius, node)) = disk(fr, z, m) else {
            continue;
        };
        for k in 0..n {
            let (id, sn) = slave_node(g, k, m);
            if let Some(ct) = node_disk(id, sn, pos[g * n + k], centre, radius, node, max_gap, d.tributary_m[k]) {
                out.push(ct);
            }
        }
    }
    let lx = scene.layout.width_m();
    for &(g, m) in &fr.walls {
        let x = if m == Master::LeftWall { 0.0 } else { lx };
        for k in 0..n {
            let (id, sn) = slave_node(g, k, m);
            if let Some(ct) = node_wall(id, sn, pos[g * n + k], x, max_gap, d.tributary_m[k]) {
                out.push(ct);
            }
        }
    }
    out.sort_unstable_by_key(|c| c.id);
    out
}

/// The master segment of grain `master` that the point `xs` faces (by the
/// angle about the grain's centre, following its rigid rotation).
fn segment_guess(fr: &Frame, geom: &[Geometry], master: usize, xs: Point) -> usize {
    let d = &fr.scene.design;
    let Geometry {
        centre: c, rotation, ..
    } = geom[master];
    let mut ang = (xs[1] - c[1]).atan2(xs[0] - c[0]) - fr.scene.grains[master].theta - rotation;
    let a0 = d.outer_angle[0];
    ang = a0 + (ang - a0).rem_euclid(2.0 * std::f64::consts::PI);
    d.outer_angle.partition_point(|&p| p <= ang).saturating_sub(1)
}

/// Narrow phase over the step's candidates at boundary increments `z`:
/// the node contacts with a gap below `max_gap`, in the candidates' order,
/// into `out` (`pos`: scratch). A grain-grain contact met earlier in the
/// step keeps its master segment (`segments`), else the five segments
/// around the candidate's are searched. With `geometry` (by candidate), a
/// contact whose geometry is held there takes its linearised gap, and one
/// met for the first time is held there.
#[allow(clippy::too_many_arguments)]
fn detect_candidates(
    fr: &Frame,
    z: &[f64],
    segments: &BTreeMap<ContactId, usize>,
    mut geometry: Option<&mut Vec<Option<Linearised>>>,
    max_gap: f64,
    pos: &mut Vec<Point>,
    out: &mut Vec<Contact>,
) {
    let scene = fr.scene;
    let d = &scene.design;
    let n = fr.n_outer;
    let lx = scene.layout.width_m();
    out.clear();
    // The near nodes' positions, once (a candidate's slave node is near,
    // and so are most of the master nodes its segment search visits);
    // only those are read.
    pos.resize(fr.near.len(), [0.0; 2]);
    for (i, _) in fr.near.iter().enumerate().filter(|(_, near)| **near) {
        pos[i] = fr.node_pos(z, i / n, i % n);
    }
    let at = |g: usize, k: usize| fr.near_node_pos(z, pos, g, k);
    if let Some(m) = geometry.as_deref_mut() {
        if m.is_empty() {
            m.resize(fr.candidates.len(), None);
        }
        debug_assert_eq!(m.len(), fr.candidates.len(), "the held geometry is the candidates'");
    }
    // The candidates come in id order: the kept segments are walked once.
    let mut kept_segments = Cursor::new(segments);
    for (i, cand) in fr.candidates.iter().enumerate() {
        let id = cand.id;
        // A linearised contact: its held geometry, its gap from its nodes' motion.
        if let Some(lin) = geometry.as_deref().and_then(|m| m[i].as_ref()) {
            let gap = (lin.contact).linearised_gap(&lin.at, &fr.contact_nodes_pos(z, pos, &lin.contact));
            if gap < max_gap {
                out.push(Contact { gap, ..lin.contact });
            }
            continue;
        }
        let (g, k) = (id.grain as usize, id.pos as usize);
        let (_, sn) = slave_node(g, k, id.master);
        let xs = at(g, k);
        let tributary = d.tributary_m[k];
        let found = match id.master {
            Master::Grain(m) => {
                let point = |j: usize| at(m as usize, j);
                let kept = kept_segments.get(&id).copied();
                node_boundary(id, sn, xs, m, point, n, cand.segment, kept, max_gap, tributary)
            }
            Master::BottomDisk(_) | Master::TopDisk(_) => disk(fr, z, id.master)
                .and_then(|(centre, radius, node)| node_disk(id, sn, xs, centre, radius, node, max_gap, tributary)),
            Master::LeftWall => node_wall(id, sn, xs, 0.0, max_gap, tributary),
            Master::RightWall => node_wall(id, sn, xs, lx, max_gap, tributary),
        };
        if let (Some(c), Some(m)) = (&found, geometry.as_deref_mut()) {
            let at = fr.contact_nodes_pos(z, pos, c);
            m[i] = Some(Linearised { contact: *c, at });
        }
        out.extend(found);
    }
}

/// Every outer node's position at boundary increments `z` (grain-major).
fn positions(fr: &Frame, z: &[f64]) -> Vec<Point> {
    (0..fr.n_grains)
        .flat_map(|g| (0..fr.n_outer).map(move |k| (g, k)))
        .map(|(g, k)| fr.node_pos(z, g, k))
        .collect()
}

/// The centre, radius and platen node of the disk `m` at boundary
/// increments `z` (`None` if `m` is not a disk).
fn disk(fr: &Frame, z: &[f64], m: Master) -> Option<(Point, f64, BodyNode)> {
    let scene = fr.scene;
    let dy = if fr.platen_free { z[fr.zp()] } else { 0.0 };
    match m {
        Master::BottomDisk(k) => Some((
            scene.bottom[k as usize].centre,
            scene.bottom[k as usize].radius_m,
            BodyNode::Fixed,
        )),
        Master::TopDisk(k) => {
            let c = scene.top_disk_centre(k as usize, dy);
            Some((
                [c[0] + fr.dx_platen, c[1]],
                scene.top_ref[k as usize].radius_m,
                BodyNode::TopPlaten,
            ))
        }
        _ => None,
    }
}

/// Every grain's [`Geometry`] at boundary increments `z` (its outer nodes
/// at `pos`), for a detection band `band`.
fn geometry(fr: &Frame, z: &[f64], pos: &[Point], band: f64) -> Vec<Geometry> {
    let n = fr.n_outer;
    (0..fr.n_grains)
        .map(|g| {
            let pts = &pos[g * n..(g + 1) * n];
            let (mut cx, mut cy) = (0.0, 0.0);
            for p in pts {
                cx += p[0];
                cy += p[1];
            }
            let c = [cx / n as f64, cy / n as f64];
            let r2 = pts
                .iter()
                .map(|p| (p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2))
                .fold(0.0, f64::max);
            Geometry {
                centre: c,
                reach: r2.sqrt() + band,
                rotation: Grain::boundary_rotation(
                    &fr.scene.design,
                    &fr.scene.grains[g].state.u,
                    Some(&z[2 * n * g..2 * n * (g + 1)]),
                ),
            }
        })
        .collect()
}

/// The candidate contacts at boundary increments `z`: every node contact
/// with a gap below `NEAR_GAP_REL h`, over every node, by id.
fn candidates(fr: &Frame, z: &[f64]) -> Vec<Candidate> {
    let gap = NEAR_GAP_REL * fr.params.mesh.size_m;
    detect_all(fr, z, gap).iter().map(Candidate::of).collect()
}

impl Candidate {
    fn of(c: &Contact) -> Self {
        let segment = match c.nodes[1] {
            BodyNode::Grain { pos, .. } if c.n_nodes == 3 => pos as usize,
            _ => 0,
        };
        Candidate { id: c.id, segment }
    }
}

/// Marks the outer nodes of the candidates `cands` near: the slave node
/// and, against a grain, the master segment's two nodes, each widened by
/// `NEAR_WIDENING` nodes along its boundary on either side (the pairing
/// may move to a neighbouring segment within a step).
fn mark_near(fr: &mut Frame, cands: &[Candidate]) {
    let n = fr.n_outer;
    let w = NEAR_WIDENING.min(n / 2);
    if fr.near.len() != n * fr.n_grains {
        fr.near = vec![false; n * fr.n_grains];
    }
    let mut mark = |g: usize, k: usize, span: usize| {
        for o in 0..=span + 2 * w {
            fr.near[g * n + (k + n + o - w) % n] = true;
        }
    };
    for c in cands {
        mark(c.id.grain as usize, c.id.pos as usize, 0);
        if let Master::Grain(m) = c.id.master {
            mark(m as usize, c.segment, 1);
        }
    }
}

/// The near rows from the near nodes.
fn set_rows(fr: &mut Frame) {
    let n = fr.n_outer;
    fr.near_rows = (0..fr.n_grains)
        .map(|g| {
            let mut runs: Vec<std::ops::Range<usize>> = Vec::new();
            for k in (0..n).filter(|&k| fr.near[g * n + k]) {
                match runs.last_mut() {
                    Some(r) if r.end == 2 * k => r.end = 2 * k + 2,
                    _ => runs.push(2 * k..2 * k + 2),
                }
            }
            runs
        })
        .collect();
}

#[cfg(test)]
mod tests {
    use super::*;
    use faer::prelude::Solve;

    thread_local! {
        /// On: (increments checked, of them with terms gained or lost, the
        /// worst relative difference).
        static BORDER_CHECK: std::cell::Cell<Option<(usize, usize, f64)>> = const { std::cell::Cell::new(None) };
    }

    /// With the check on, solves `C w = y` for the terms `eff` as the
    /// kept C's increment saw them (a kept term by its kept values) by a
    /// fresh factorisation, and records how far the bordered solve's `w`
    /// is from it.
    pub(super) fn check_border(fr: &Frame, s_platen: f64, mode: CMode, eff: &[Col], y: &[f64], w: &[f64], p: usize) {
        let Some((n, changed, worst)) = BORDER_CHECK.get() else {
            return;
        };
        let mut cm = CMemory::default();
        let fresh = factorise_c(fr, s_platen, eff, &mut cm, mode, None).expect("fresh C");
        let mut y0 = vec![0.0; eff.len()];
        for (q, &p) in fresh.pos.iter().enumerate() {
            y0[p] = y[q];
        }
        fresh.solve(&mut cm.lu, &mut cm.ws, &mut y0, 1);
        let scale = y0.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        let diff = (fresh.pos.iter().enumerate()).fold(0.0f64, |a, (q, &p)| a.max((w[q] - y0[p]).abs()));
        BORDER_CHECK.set(Some((n + 1, changed + usize::from(p > 0), worst.max(diff / scale))));
    }

    thread_local! {
        /// On: (factorisations of C, of them through a kept analysis).
        static ANALYSIS_CHECK: std::cell::Cell<Option<(usize, usize)>> = const { std::cell::Cell::new(None) };
    }

    /// With the check on, factorises C again on a fresh analysis of its
    /// pattern and asserts that it solves as `chol` does, bit for bit
    /// (`hit`: `chol` was made on the kept analysis).
    pub(super) fn check_analysis(cmat: &SparseColMat<usize, f64>, chol: &Cholesky, hit: bool) {
        let Some((n, hits)) = ANALYSIS_CHECK.get() else {
            return;
        };
        let fresh = crate::fem::sparse::analyse_in_order(cmat)
            .and_then(|sym| Cholesky::factorize(sym, cmat))
            .expect("fresh factorisation");
        let m = cmat.ncols();
        let y: Vec<f64> = (0..m).map(|i| 1.0 + (i % 7) as f64 / 7.0).collect();
        let (mut a, mut b) = (y.clone(), y);
        chol.solve_in_place(&mut a, &mut SolveWorkspace::new(chol, 1));
        fresh.solve_in_place(&mut b, &mut SolveWorkspace::new(&fresh, 1));
        assert!(
            a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()),
            "C's factorisation on the kept analysis (hit: {hit}) solves otherwise than on a fresh one"
        );
        ANALYSIS_CHECK.set(Some((n + 1, hits + usize::from(hit))));
    }

    /// A round solved to `LOOSE_ROUND` times the tolerance after a
    /// correction of the contact states, and on to the tolerance once its
    /// states hold, ends where rounds solved tight throughout end: along a
    /// quasi-static shear of five grains, the first repetition of each of
    /// five increments (at `c = 1e6`, after the increment's first solve),
    /// made both ways from the same state, reaches the same boundary to
    /// two tolerances (at most 1.01 here at version 24, 1.03 at 23) and the
    /// same platen force to 1e-6 (at most 1.4e-7; 1.6e-7), in fewer Newton
    /// iterations (171 against 201; 258 against 321), the five having
    /// corrected their contact states in 19 rounds (22; asserted at least
    /// 5: the loose rounds were made). Tried by hand at version 23: the
    /// loose rounds left without the final tight pass fail it (366
    /// tolerances apart).
    #[test]
    fn loose_rounds_end_where_tight_rounds_end() {
        let p = crate::experiment::tests::five_peanuts_quasi_static();
        let (mut scene, mut solver, _) = crate::experiment::compressed(&p).unwrap();
        let dx = 0.0005 * scene.layout.height_m();
        let tol = p.newton.tolerance_rel * p.mesh.size_m;
        // A solve at the rigid regularisation `c`, the platen moved by `dx`.
        let solve = |scene: &mut Scene, solver: &mut StepSolver, loose: bool, c: f64, dx: f64| {
            solver.loose_states = loose;
            solver.rigid_regularisation = Some(c);
            let made = solver.newton_iterations_made();
            let rep = (solver.step(scene, &p, PlatenDrive::Prescribed { dx }, "shear solve")).unwrap();
            (rep.fx, solver.newton_iterations_made() - made, rep.rounds)
        };
        let (mut its_loose, mut its_tight, mut rounds) = (0, 0, 0);
        for k in 0..5 {
            // An increment's first solve, then its first repetition twice:
            // with tight and with loose rounds.
            let start = solver.checkpoint();
            let mut first = scene.clone();
            solve(&mut first, &mut solver, false, 1e8, dx);
            let (mut tight, mut loose, before) = (first.clone(), first, solver.checkpoint());
            let (fx_tight, n_tight, r_tight) = solve(&mut tight, &mut solver, false, 1e6, 0.0);
            solver.restore(before.clone());
            let (fx_loose, n_loose, _) = solve(&mut loose, &mut solver, true, 1e6, 0.0);
            rounds += r_tight;
            solver.restore(start);
            its_loose += n_loose;
            its_tight += n_tight;
            let worst = boundary_distance(&loose, &tight);
            let rel = (fx_loose - fx_tight).abs() / fx_tight.abs();
            assert!(
                worst <= 2.0 * tol,
                "solve {k}: boundaries {:.2e} tolerances apart",
                worst / tol
            );
            assert!(rel <= 1e-6, "solve {k}: F_x {fx_loose} against {fx_tight} ({rel:.1e})");
            // On along the shear by a whole increment.
            crate::experiment::advance(
                &mut solver,
                &mut scene,
                &p,
                PlatenDrive::Prescribed { dx },
                0.0,
                "increment",
            )
            .unwrap();
        }
        assert!(
            rounds >= 5,
            "the repetitions corrected their contact states {rounds} times"
        );
        assert!(
            its_loose < its_tight,
            "loose rounds {its_loose} Newton iterations, tight {its_tight}"
        );
    }

    /// The largest distance (m, along x or y) between the outer-boundary
    /// nodes of two scenes of the same grains.
    fn boundary_distance(a: &Scene, b: &Scene) -> f64 {
        let n = a.design.n_outer();
        let mut worst = 0.0f64;
        for (ga, gb) in a.grains.iter().zip(&b.grains) {
            for i in 0..n {
                let (x, y) = (ga.position(&a.design, i, [0.0; 2]), gb.position(&b.design, i, [0.0; 2]));
                worst = worst.max((x[0] - y[0]).abs()).max((x[1] - y[1]).abs());
            }
        }
        worst
    }

    /// The rigid reference's shift is exact: through the one
    /// factorisation of `A0 = K + c0 M` and the rank-3 update to `c`,
    /// `A^-1 (c M Phi t) = Phi t` for a translation `t` (`K Phi = 0`), so
    /// moving the contact-free increment by `Phi t` is the solve whose
    /// rigid regularisation is measured from `Phi t`. At the first
    /// solve's `c`, the factorised one and the floor, to 1e-9 of the
    /// translation times `c / c0` where above 1 (the rank-3 update cancels
    /// `c / c0 - 1` of it): 1.7e-11 times that here.
    #[test]
    fn the_rigid_reference_moves_the_free_increment_by_its_translation() {
        let p = crate::experiment::tests::five_peanuts_quasi_static();
        let design = crate::experiment::DesignData::build(&p).unwrap();
        let (model, rigid) = (&design.model, &design.rigid);
        let Scheme::QuasiStatic {
            regularisation_per_s2: c0,
        } = design.factor.scheme
        else {
            unreachable!("a quasi-static design")
        };
        let n = model.n_dofs();
        let mut ws = crate::fem::sparse::SolveWorkspace::new(&design.factor.cholesky, 1);
        for c in [1e8, c0, 10.0] {
            for t in [[3e-6, -2e-6], [0.0, 1e-5]] {
                let mut phi_t = vec![0.0; n];
                rigid.add_full([t[0], t[1], 0.0], &mut phi_t);
                let mut du = vec![0.0; n];
                crate::fem::sparse::matvec(model.mass(), &phi_t, &mut du);
                du.iter_mut().for_each(|v| *v *= c);
                // A^-1 x = A0^-1 x + (1/c - 1/c0) Phi m^-1 Phi^T x.
                let q = rigid.times_m_inv(rigid.phi_t(&du));
                design.factor.cholesky.solve_in_place(&mut du, &mut ws);
                rigid.add_full(q.map(|v| rigid_alpha((c0, c)) * v), &mut du);
                let scale = t[0].abs().max(t[1].abs());
                let err = du.iter().zip(&phi_t).fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
                let bound = 1e-9 * scale * (c / c0).max(1.0);
                assert!(
                    err <= bound,
                    "c {c:e}, t {t:?}: A^-1 c M Phi t is {err:.3e} m off Phi t"
                );
            }
        }
    }

    /// Quasi-static increments whose first solve measures the rigid
    /// regularisation from the last increment's translations end in
    /// equilibrium as those measured from no motion do, in fewer Newton
    /// iterations: five peanuts compressed, then ten shear increments each
    /// way; after each, one more exact solve from the state reached leaves
    /// a regularisation force within 0.1 of the proximal tolerance (0.018
    /// at most here; the increment's own criterion is 1) and moves no node
    /// by more than 1000 Newton tolerances (331 at most), and the platen's
    /// force ends within 1e-2 of the other way's (1.6e-3: the two paths
    /// differ, each in equilibrium). The two ways took 672 and 788 Newton
    /// iterations. With the shift left out of the grains' recovered
    /// increments (`correct`), the states still end in equilibrium (the
    /// repetitions mend the first solve) but in 983 iterations against
    /// 712, and the test fails.
    #[test]
    fn increments_measured_from_the_last_translations_end_in_equilibrium() {
        let p = crate::experiment::tests::five_peanuts_quasi_static();
        let mut its = [0; 2];
        let mut fx = [0.0; 2];
        for (way, predict) in [true, false].into_iter().enumerate() {
            let (mut scene, mut solver, _) = crate::experiment::compressed(&p).unwrap();
            let dx = 0.0005 * scene.layout.height_m();
            solver.predict_rigid = predict;
            let made = solver.newton_iterations_made();
            for k in 0..10 {
                let drive = PlatenDrive::Prescribed { dx };
                let rep = crate::experiment::advance(&mut solver, &mut scene, &p, drive, 0.0, "increment").unwrap();
                fx[way] = rep.fx;
                let (force, moved) = one_more_exact_solve(&mut solver, &scene, &p);
                assert!(
                    force <= 0.1,
                    "predict {predict}, increment {k}: one more exact solve leaves a force of {force:.2e} tolerances"
                );
                assert!(
                    moved <= 1000.0,
                    "predict {predict}, increment {k}: one more exact solve moved a node {moved:.1} tolerances"
                );
            }
            its[way] = solver.newton_iterations_made() - made;
        }
        let rel = (fx[0] - fx[1]).abs() / fx[1].abs();
        assert!(
            rel <= 1e-2,
            "the platen's force {:.6e} against {:.6e} N/m",
            fx[0],
            fx[1]
        );
        assert!(
            its[0] < its[1],
            "{} Newton iterations from the last translations, {} from no motion",
            its[0],
            its[1]
        );
    }

    /// One more solve on the exact geometry from where a quasi-static
    /// increment of `scene` ended, at its last `c`, the platen held (undone
    /// after): its regularisation force in proximal tolerances, and how far
    /// it moves the outer-boundary nodes, in Newton tolerances.
    fn one_more_exact_solve(solver: &mut StepSolver, scene: &Scene, p: &SimulationParams) -> (f64, f64) {
        let crate::experiment::Mode::QuasiStatic {
            proximal_tolerance_rel, ..
        } = p.mode
        else {
            unreachable!("a quasi-static increment's check")
        };
        let tol = proximal_tolerance_rel * p.protocol.pressure_pa * p.mesh.size_m;
        let newton_tol = p.newton.tolerance_rel * p.mesh.size_m;
        let (mut check, before) = (scene.clone(), solver.checkpoint());
        let predictors = (solver.qs_increment.take(), solver.qs_rigid_increment.take());
        let linear = solver.linear_geometry;
        solver.linear_geometry = false;
        let rep = solver
            .step(&mut check, p, PlatenDrive::Prescribed { dx: 0.0 }, "check")
            .unwrap();
        solver.linear_geometry = linear;
        solver.restore(before);
        (solver.qs_increment, solver.qs_rigid_increment) = predictors;
        (
            rep.regularisation_force / tol,
            boundary_distance(&check, scene) / newton_tol,
        )
    }

    /// Quasi-static increments whose solves hold the contacts' geometry
    /// linearised end in the exact equilibrium, in fewer Newton
    /// iterations: along a quasi-static shear of five grains, after each
    /// of five increments, one more solve on the exact geometry from the
    /// state reached (at the increment's last `c`, the platen held) moves
    /// no boundary node by more than 100 Newton tolerances (25 at most
    /// here: the proximal iteration's own remainder) and leaves a
    /// regularisation force within 0.01 of the proximal tolerance (4.3e-4
    /// at most), and the five increments took 349 Newton iterations
    /// against 456 on the exact geometry throughout. Tried by hand: the
    /// tight solves ended on the linearised geometry too fail it (moved by
    /// 3355 to 17 220 tolerances, forces 0.03 to 0.12).
    #[test]
    fn linearised_solves_end_in_the_exact_equilibrium() {
        let p = crate::experiment::tests::five_peanuts_quasi_static();
        let mut its = [0; 2];
        for (way, linear) in [true, false].into_iter().enumerate() {
            let (mut scene, mut solver, _) = crate::experiment::compressed(&p).unwrap();
            solver.linear_geometry = linear;
            // The shear's increments measured from no rigid motion, as when
            // this test was written (the predictor has its own test).
            solver.predict_rigid = false;
            let dx = 0.0005 * scene.layout.height_m();
            for k in 0..5 {
                let made = solver.newton_iterations_made();
                let drive = PlatenDrive::Prescribed { dx };
                crate::experiment::advance(&mut solver, &mut scene, &p, drive, 0.0, "increment").unwrap();
                its[way] += solver.newton_iterations_made() - made;
                if !linear {
                    continue;
                }
                let (force, moved) = one_more_exact_solve(&mut solver, &scene, &p);
                assert!(
                    moved <= 100.0,
                    "increment {k}: one more exact solve moved a node {moved:.1} tolerances"
                );
                assert!(
                    force <= 0.01,
                    "increment {k}: one more exact solve leaves a force of {force:.2e} tolerances"
                );
            }
        }
        assert!(
            its[0] < its[1],
            "linearised {} Newton iterations, exact {}",
            its[0],
            its[1]
        );
    }

    /// Frictionless, quasi-static solves keep the exact geometry (version
    /// 26): with and without the linearised phase allowed, three shear
    /// increments of five frictionless grains are the same bit for bit;
    /// at `mu_p = 0.001` they are not (the test's own check that the
    /// switch acts there).
    #[test]
    fn frictionless_quasi_static_solves_keep_the_exact_geometry() {
        let run = |friction: f64, linear: bool| -> (Vec<u64>, usize) {
            let mut p = crate::experiment::tests::five_peanuts_quasi_static();
            p.contact.friction = friction;
            let (mut scene, mut solver, _) = crate::experiment::compressed(&p).unwrap();
            solver.linear_geometry = linear;
            let dx = 0.0005 * scene.layout.height_m();
            let made = solver.newton_iterations_made();
            let fx = (0..3)
                .map(|_| {
                    let drive = PlatenDrive::Prescribed { dx };
                    let r = crate::experiment::advance(&mut solver, &mut scene, &p, drive, 0.0, "increment").unwrap();
                    r.fx.to_bits()
                })
                .collect();
            (fx, solver.newton_iterations_made() - made)
        };
        assert_eq!(run(0.0, true), run(0.0, false));
        assert_ne!(run(1e-3, true), run(1e-3, false));
    }

    /// The kept symbolic analysis of C (for the pattern it was made for)
    /// changes nothing: over a quasi-static shear of five grains every
    /// factorisation solves as one on a fresh analysis would, bit for
    /// bit, and most of them reuse it (the iterations of a friction round
    /// keep their active set: 1555 of 2801 here at version 24, 3333 of
    /// 4772 at 23, 3224 of 4808 at 22). A cache matched on the pattern's size alone fails it
    /// (tried by hand).
    #[test]
    fn the_kept_analysis_of_c_factorises_as_a_fresh_one() {
        let mut p = crate::experiment::tests::five_peanuts_quasi_static();
        p.protocol.gamma_max = 0.01;
        ANALYSIS_CHECK.set(Some((0, 0)));
        let outcome = crate::experiment::simulate(&p, &mut |_| {});
        let (n, hits) = ANALYSIS_CHECK.get().expect("on");
        ANALYSIS_CHECK.set(None);
        outcome.unwrap();
        assert!(
            n > 100 && 3 * hits > n,
            "{hits} of {n} factorisations through the kept analysis"
        );
    }

    /// A batch of 7 columns (solved in the staging copy by faer) and of 8
    /// and 13 (by rows, padded to 8 and 16), as a step uses it: the free
    /// columns' boundary values, and the difference staged out of the
    /// free columns and their boundary loads, each as solves of their own
    /// with the grain's factor, to round-off; padding stays zero. By rows
    /// the loads' batch is solved forward over the boundary's reach alone
    /// and the difference is taken there: a loads batch whose rows are NaN
    /// outside the reach gives the same bits as a fresh one.
    #[test]
    fn a_batch_solves_its_columns_by_rows_or_in_place() {
        let p = SimulationParams::new(crate::geometry::Design::new(2, 0.16).unwrap(), 2, 3);
        let design = crate::experiment::DesignData::build(&p).unwrap();
        let chol = &design.factor.cholesky;
        let n = chol.n();
        let dofs = &design.compliance.dofs;
        let nb = dofs.len();
        let column = |c: usize| -> Vec<f64> {
            (0..n)
                .map(|i| (((i * 31 + c * 17) % 23) as f64 - 11.0) * 1e-3)
                .collect()
        };
        let alone = |v: &[f64]| -> Vec<f64> {
            let mut x = v.to_vec();
            chol.solve_in_place(&mut x, &mut SolveWorkspace::default());
            x
        };
        let close = |a: &[f64], b: &[f64], what: &str| {
            assert!(a.iter().all(|v| v.is_finite()), "{what}: not finite");
            let scale = b.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            let worst = a.iter().zip(b).fold(0.0f64, |m, (p, q)| m.max((p - q).abs()));
            assert!(worst <= 1e-12 * scale, "{what}: {worst:.2e} of {scale:.2e}");
        };
        for k in [7, 8, 13] {
            let free = || {
                let mut batch = Batch::default();
                batch.columns(chol, k);
                for c in 0..k {
                    chol.to_factor_order(&column(c), batch.staged_mut(chol, c));
                }
                batch.solve_staged(chol);
                batch
            };
            let mut batch = free();
            assert_eq!(batch.by_rows(), k >= GROUP, "k {k}");
            if batch.by_rows() {
                assert!(
                    batch
                        .x
                        .chunks_exact(batch.k)
                        .all(|row| row[k..].iter().all(|v| *v == 0.0)),
                    "padding"
                );
            }
            // The free columns' boundary values, through a scratch batch
            // dirtied by another use.
            let mut scratch = Batch::default();
            scratch.columns(chol, k);
            scratch.values_mut().fill(f64::NAN);
            let mut got = vec![0.0; nb * k];
            batch.free_boundary(chol, &design.compliance, &mut scratch, &mut got);
            for c in 0..k {
                let x = alone(&column(c));
                let want: Vec<f64> = dofs.iter().map(|&d| x[d]).collect();
                close(
                    &got[nb * c..nb * (c + 1)],
                    &want,
                    &format!("k {k}: column {c}'s boundary"),
                );
            }
            // Boundary loads on every grain, one of them left unloaded.
            let f: Vec<f64> = (0..nb * k)
                .map(|j| {
                    if j / nb == 2 {
                        0.0
                    } else {
                        ((j % 5) as f64 - 2.0) * 1e-2
                    }
                })
                .collect();
            let mut fresh = Batch::default();
            assert!(fresh.solve_boundary_loads(chol, &design.compliance, &f, k));
            let mut loads = scratch;
            if loads.by_rows() {
                loads.values_mut().fill(f64::NAN);
            }
            assert!(loads.solve_boundary_loads(chol, &design.compliance, &f, k));
            batch.stage_out(chol, Some(&loads), &design.compliance.reach);
            let mut again = free();
            again.stage_out(chol, Some(&fresh), &design.compliance.reach);
            assert!(
                (batch.staged.iter().zip(&again.staged)).all(|(p, q)| p.to_bits() == q.to_bits()),
                "k {k}: a reused loads batch against a fresh one"
            );
            for c in 0..k {
                let mut got = vec![0.0; n];
                chol.from_factor_order(batch.staged(chol, c), &mut got);
                let mut full = vec![0.0; n];
                for (j, &d) in dofs.iter().enumerate() {
                    full[d] = f[nb * c + j];
                }
                let (x, l) = (alone(&column(c)), alone(&full));
                let want: Vec<f64> = (0..n).map(|r| x[r] - l[r]).collect();
                close(&got, &want, &format!("k {k}: column {c} less its loads"));
            }
        }
    }

    /// Quasi-static mode: an increment whose terms are bit for bit those of
    /// the last factorisation of C solves through it (`Reuse::Identical`:
    /// an iteration after a cut step on the linearised geometry). Five
    /// coarse peanuts compressed and sheared by five increments with it
    /// and with every C factorised afresh (`keep_c` false): the same
    /// grains' displacements, platen and Newton iterations, bit for bit,
    /// in fewer factorisations (measured: 1569 against 2057, for 2057
    /// iterations each).
    #[test]
    fn a_quasi_static_increment_solves_through_the_factorisation_of_the_same_terms() {
        let p = crate::experiment::tests::five_peanuts_quasi_static();
        let run = |keep_c: bool| {
            let design = std::sync::Arc::new(crate::experiment::DesignData::build(&p).unwrap());
            let mut scene = Scene::new(&p, design).unwrap();
            let mut solver = StepSolver::new();
            solver.keep_c = keep_c;
            let (mut records, mut flags) = (Vec::new(), Vec::new());
            crate::experiment::compress(&p, &mut scene, &mut solver, &mut records, &mut flags, &mut |_| {}).unwrap();
            let dx = 0.0005 * scene.layout.height_m();
            for _ in 0..5 {
                let drive = PlatenDrive::Prescribed { dx };
                crate::experiment::advance(&mut solver, &mut scene, &p, drive, 0.0, "increment").unwrap();
            }
            let bits: Vec<u64> = (scene.grains.iter())
                .flat_map(|g| g.state.u.iter().map(|v| v.to_bits()))
                .chain([scene.platen.x.to_bits(), scene.platen.y.to_bits()])
                .collect();
            (bits, solver.newton_iterations_made(), solver.factorisations())
        };
        let (kept, fresh) = (run(true), run(false));
        println!(
            "kept: {} iterations, {} factorisations; fresh: {} iterations, {} factorisations",
            kept.1, kept.2, fresh.1, fresh.2
        );
        assert!(kept.0 == fresh.0, "the states differ");
        assert_eq!(kept.1, fresh.1, "Newton iterations");
        assert!(
            kept.2 < fresh.2,
            "{} factorisations through the kept C against {} fresh",
            kept.2,
            fresh.2
        );
    }

    /// Newton iterations, factorisations, platen height and force, and
    /// the bordered solves' check.
    type FiveGrains = (usize, usize, f64, f64, Option<(usize, usize, f64)>);

    /// Five coarse grains compressed and sheared by 0.3 % (`mu_p`), with
    /// the kept C (`keep_c`) and the bordered solves checked or not:
    /// Newton iterations, factorisations, the platen's final height and
    /// horizontal force.
    fn five_grains(lobes: u32, amplitude: f64, mu: f64, keep_c: bool, check: bool) -> FiveGrains {
        let mut p = SimulationParams::new(crate::geometry::Design::new(lobes, amplitude).unwrap(), 2, 3);
        p.mesh.size_m = 1e-3;
        p.contact.friction = mu;
        p.validate().unwrap();
        let mut scene = Scene::new(
            &p,
            std::sync::Arc::new(crate::experiment::DesignData::build(&p).unwrap()),
        )
        .unwrap();
        let mut solver = StepSolver::new();
        solver.keep_c = keep_c;
        BORDER_CHECK.set(check.then_some((0, 0, 0.0)));
        let (mut records, mut flags) = (Vec::new(), Vec::new());
        crate::experiment::compress(&p, &mut scene, &mut solver, &mut records, &mut flags, &mut |_| {}).unwrap();
        let mut its: usize = records.iter().map(|r| r.newton_iterations).sum();
        let mut fx = 0.0;
        let dx = 0.003 * scene.layout.height_m() / 40.0;
        for k in 0..40 {
            let rep = solver
                .step(
                    &mut scene,
                    &p,
                    PlatenDrive::Prescribed { dx },
                    &format!("shear step {k}"),
                )
                .unwrap();
            its += rep.newton_iterations;
            fx = rep.fx;
        }
        let checked = BORDER_CHECK.get();
        BORDER_CHECK.set(None);
        (its, solver.factorisations(), scene.platen.y, fx, checked)
    }

    /// The kept C's increments (MODEL_VERSION 17) solve the bordered
    /// system exactly: each one's `C w = y` against a fresh factorisation
    /// of the same terms, at the default friction (Cholesky, one step of
    /// refinement for the sliding contacts' coupling) and at `mu_p = 0.5`
    /// (LU). And the steps they make converge where fresh factorisations
    /// would: the same platen height and force within the Newton
    /// tolerance's reach, in about as many iterations, with fewer
    /// factorisations (five grains mostly converge in one iteration a
    /// step: 0.79 of them at the default friction).
    #[test]
    fn a_kept_contact_factorisation_solves_the_later_iterations_exactly() {
        // Measured: the bordered solves 1.7e-12 and 8.0e-12 at worst from
        // fresh ones; the platen 1.6e-10 and 3.8e-7 apart, F_x 5.9e-6 and
        // 5.7e-5 (at mu_p = 0.5 a step can end in more than one state
        // within the stick/slip hysteresis: the paths part within the
        // Newton tolerance, as version 16's predictor moved G 4.8e-5 there).
        for (lobes, amplitude, mu, tol_fx) in [(2, 0.16, 0.001, 3e-5), (4, 0.10, 0.5, 3e-4)] {
            let (its, facts, y, fx, checked) = five_grains(lobes, amplitude, mu, true, true);
            let (n, changed, worst) = checked.expect("checked");
            println!("mu {mu}: {n} increments through the kept C ({changed} bordered), worst {worst:.2e}");
            assert!(n > 20 && changed > 10, "{n} kept increments, {changed} bordered");
            assert!(worst < 1e-9, "bordered solve {worst:.2e} from a fresh factorisation");
            let (its0, facts0, y0, fx0, _) = five_grains(lobes, amplitude, mu, false, false);
            println!("mu {mu}: {its} iterations, {facts} factorisations against {its0}, {facts0}; platen y {y} / {y0}, F_x {fx} / {fx0}");
            assert!((y - y0).abs() < 2e-6 * y0.abs(), "platen height {y} against {y0}");
            assert!((fx - fx0).abs() < tol_fx * fx0.abs(), "F_x {fx} against {fx0}");
            assert!(
                its as f64 <= 1.1 * its0 as f64,
                "{its} Newton iterations against {its0}"
            );
            assert!(
                facts as f64 <= 0.85 * facts0 as f64,
                "{facts} factorisations against {facts0}"
            );
        }
    }

    /// A non-symmetric, structurally symmetric test matrix of size `n`
    /// (a tridiagonal band plus a coupling of the ends), its values varied by
    /// `s`.
    fn matrix(n: usize, s: f64) -> SparseColMat<usize, f64> {
        let mut t = Vec::new();
        for j in 0..n {
            t.push(faer::sparse::Triplet::new(j, j, 4.0 + s * j as f64));
            if j + 1 < n {
                t.push(faer::sparse::Triplet::new(j + 1, j, -1.0 - 0.3 * s));
                t.push(faer::sparse::Triplet::new(j, j + 1, 0.5 + s));
            }
        }
        t.push(faer::sparse::Triplet::new(n - 1, 0, 0.7));
        t.push(faer::sparse::Triplet::new(0, n - 1, -0.2));
        SparseColMat::try_new_from_triplets(n, n, &t).unwrap()
    }

    /// The direct path's LU, its analysis and storage kept, solves as
    /// faer's fresh `sp_lu` does, to the last bit: through repeated
    /// patterns, changed ones and sizes, and several right-hand sides after
    /// one (the scratch grown to fit).
    #[test]
    fn the_direct_lu_solves_as_a_fresh_sp_lu() {
        let mut kept = DirectLu::default();
        for (n, s, k) in [
            (3, 0.1, 1),
            (3, 0.2, 1),
            (40, 0.1, 1),
            (40, 0.4, 3),
            (40, 0.5, 1),
            (300, 0.2, 2),
            (300, 0.7, 2),
            (1, 0.3, 1),
            (40, 0.9, 4),
        ] {
            let a = matrix(n, s);
            let b: Vec<f64> = (0..n * k).map(|i| (i as f64 * 0.37).sin() + 1.0).collect();
            let mut fresh = b.clone();
            a.sp_lu()
                .unwrap()
                .solve_in_place(MatMut::from_column_major_slice_mut(&mut fresh, n, k));
            let mut x = b.clone();
            kept.solve(&a, &mut x, k, "test matrix").unwrap();
            assert_eq!(x, fresh, "n = {n}, s = {s}, k = {k}");
        }
    }

    /// The LU cache gives the solution of a fresh factorisation to the last
    /// bit through repeated patterns (reused analysis and storage), changed
    /// ones and changed sizes, and that solution is faer's own LU's (COLAMD
    /// order) to round-off; a pattern that is not structurally symmetric is
    /// refused, naming an entry without its mirror.
    #[test]
    fn the_lu_cache_solves_as_a_fresh_factorisation() {
        let mut cache = LuCache::default();
        for (n, s) in [
            (3, 0.1),
            (3, 0.2),
            (2, 0.3),
            (1, 0.3),
            (40, 0.1),
            (40, 0.4),
            (300, 0.2),
            (300, 0.7),
            (3, 0.5),
            (40, 0.9),
        ] {
            let a = matrix(n, s);
            let b: Vec<f64> = (0..n).map(|i| (i as f64 * 0.37).sin() + 1.0).collect();
            let mut fresh = b.clone();
            LuCache::default().solve(&a, &mut fresh).unwrap();
            let mut cached = b.clone();
            cache.solve(&a, &mut cached).unwrap();
            assert_eq!(cached, fresh, "n = {n}, s = {s}");
            let mut faer_lu = b.clone();
            a.sp_lu()
                .unwrap()
                .solve_in_place(MatMut::from_column_major_slice_mut(&mut faer_lu, n, 1));
            let diff = cached
                .iter()
                .zip(&faer_lu)
                .map(|(x, y)| (x - y).abs())
                .fold(0.0, f64::max);
            assert!(
                diff < 1e-13 * inf_norm(&faer_lu),
                "n = {n}, s = {s}: {diff:e} from faer's LU"
            );
            // And it solves: the residual is round-off.
            let mut r = b.clone();
            crate::fem::sparse::matvec_add(&a, -1.0, &cached, &mut r);
            assert!(inf_norm(&r) < 1e-12, "n = {n}, s = {s}: residual {:e}", inf_norm(&r));
        }
        let t = [
            faer::sparse::Triplet::new(0, 0, 2.0),
            faer::sparse::Triplet::new(1, 1, 2.0),
            faer::sparse::Triplet::new(1, 0, 1.0),
        ];
        let a = SparseColMat::try_new_from_triplets(2, 2, &t).unwrap();
        let err = cache.solve(&a, &mut [1.0, 1.0]).unwrap_err().to_string();
        assert!(
            err.contains("not structurally symmetric") && err.contains("(1, 0)"),
            "{err}"
        );
    }
}
