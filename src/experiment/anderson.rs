//! Anderson mixing (Anderson 1965; Walker and Ni 2011) of the quasi-static
//! Newton iteration.
//!
//! The quasi-static tangent leaves out terms of the order of the grains'
//! rigid-mode stiffness (a contact's normal turning with its segment, its
//! slave node sliding along it: see "Quasi-static mode" in the README), so
//! with the active set and the stick/slip states unchanged its Newton map
//! `z -> z + delta(z)` contracts only linearly: full steps overshoot by a
//! factor 1.5 to 2 along a few slow directions and the line search halves
//! them, about 0.5 an iteration. Anderson mixing combines the last `m`
//! iterates and increments so that the step's error along the directions
//! they span cancels: on a linear map it is GMRES preconditioned by the
//! tangent, which ends in as many iterations as there are slow directions.
//! The history holds only iterates of one active set (it is cleared when
//! the set or a state changes: the map is then another one).

/// The history of Anderson mixing: the last iterates `z_j` and their Newton
/// increments `delta_j` (the map `g(z) = z + delta(z)`), at most
/// `depth + 1` of them, the vectors kept from one iteration to the next.
#[derive(Default)]
pub(super) struct Anderson {
    depth: usize,
    /// `(z_j, delta_j)`, oldest first; `len` of them in use.
    pairs: Vec<(Vec<f64>, Vec<f64>)>,
    len: usize,
    /// `delta_{j+1} - delta_j`, `z_{j+1} - z_j` and the orthonormal basis
    /// of the least-squares problem (scratch).
    df: Vec<Vec<f64>>,
    dz: Vec<Vec<f64>>,
    q: Vec<Vec<f64>>,
}

/// Columns of the least-squares problem whose part orthogonal to the ones
/// before is below this fraction of their norm are left out (the history's
/// increments nearly dependent: their coefficients would be huge).
const DROP_REL: f64 = 1e-10;

/// The deepest history [`Anderson::new`] accepts.
const MAX_DEPTH: usize = 8;

impl Anderson {
    /// A history of depth `depth` (0: no mixing).
    pub(super) fn new(depth: usize) -> Self {
        assert!(depth <= MAX_DEPTH, "Anderson depth {depth} above {MAX_DEPTH}");
        Anderson {
            depth,
            ..Default::default()
        }
    }

    /// Forgets the history (a new map).
    pub(super) fn clear(&mut self) {
        self.len = 0;
    }

    /// Records the iterate `z` and its Newton increment `delta`, then
    /// replaces `delta` by the mixed step from `z` (unchanged while the
    /// history holds `z` alone): `delta - sum_j gamma_j (dz_j + df_j)`, with
    /// `gamma` minimising `|delta - sum_j gamma_j df_j|` (Euclidean).
    /// Returns whether it mixed (a history of two iterates or more, and a
    /// column kept).
    pub(super) fn mix(&mut self, z: &[f64], delta: &mut [f64]) -> bool {
        if self.depth == 0 {
            return false;
        }
        if self.len == self.depth + 1 {
            self.pairs[..self.len].rotate_left(1);
            self.len -= 1;
        }
        if self.pairs.len() == self.len {
            self.pairs.push((Vec::new(), Vec::new()));
        }
        let (pz, pd) = &mut self.pairs[self.len];
        pz.clear();
        pz.extend_from_slice(z);
        pd.clear();
        pd.extend_from_slice(delta);
        self.len += 1;
        let m = self.len - 1;
        if m == 0 {
            return false;
        }
        self.df.resize_with(m, Vec::new);
        self.dz.resize_with(m, Vec::new);
        for j in 0..m {
            let (z0, d0) = &self.pairs[j];
            let (z1, d1) = &self.pairs[j + 1];
            self.df[j].clear();
            self.df[j].extend(d1.iter().zip(d0).map(|(a, b)| a - b));
            self.dz[j].clear();
            self.dz[j].extend(z1.iter().zip(z0).map(|(a, b)| a - b));
        }
        // Least squares by modified Gram-Schmidt on the columns df_j (m is
        // a few): Q R = [df_0 .. df_m-1], gamma = R^-1 Q^T delta.
        // (`m` is at most `MAX_DEPTH`: fixed-size R, coefficients, kept columns.)
        let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
        self.q.resize_with(m, Vec::new);
        let mut r = [[0.0; MAX_DEPTH]; MAX_DEPTH];
        let mut kept = [0usize; MAX_DEPTH];
        let mut k = 0;
        for j in 0..m {
            let (done, rest) = self.q.split_at_mut(k);
            let v = &mut rest[0];
            v.clear();
            v.extend_from_slice(&self.df[j]);
            let norm0 = dot(v, v).sqrt();
            for (i, qi) in done.iter().enumerate() {
                let c = dot(qi, v);
                r[i][k] = c;
                v.iter_mut().zip(qi).for_each(|(x, y)| *x -= c * y);
            }
            let norm = dot(v, v).sqrt();
            if norm == 0.0 || norm <= DROP_REL * norm0 {
                continue;
            }
            r[k][k] = norm;
            v.iter_mut().for_each(|x| *x /= norm);
            kept[k] = j;
            k += 1;
        }
        if k == 0 {
            return false;
        }
        let mut gamma = [0.0; MAX_DEPTH];
        for (g, qi) in gamma.iter_mut().zip(&self.q[..k]) {
            *g = dot(qi, delta);
        }
        for i in (0..k).rev() {
            let mut s = gamma[i];
            for l in i + 1..k {
                s -= r[i][l] * gamma[l];
            }
            gamma[i] = s / r[i][i];
        }
        for (g, &j) in gamma[..k].iter().zip(&kept[..k]) {
            for ((d, a), b) in delta.iter_mut().zip(&self.dz[j]).zip(&self.df[j]) {
                *d -= g * (a + b);
            }
        }
        true
    }

    /// The Newton increment last recorded by [`Anderson::mix`], unmixed.
    ///
    /// Panics if none is.
    pub(super) fn last_increment(&self) -> &[f64] {
        assert!(self.len > 0, "no increment recorded");
        &self.pairs[self.len - 1].1
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The fixed-point map of a Newton iteration whose tangent `P` is wrong
    /// along some directions: `delta(z) = -P^-1 (A z - b)` with `A` the
    /// true (symmetric positive definite) matrix. Mixed, it ends in at most
    /// `n + 1` iterations (GMRES on `P^-1 A`, n = 3), where the plain map
    /// diverges (an eigenvalue of `I - P^-1 A` is -2, the overshoot the
    /// quasi-static tangent shows) or crawls.
    #[test]
    fn mixing_solves_a_linear_map_with_a_wrong_tangent() {
        let a = [[4.0, 1.0, 0.0], [1.0, 3.0, 0.5], [0.0, 0.5, 2.0]];
        let b = [1.0, -2.0, 0.5];
        // P = diag(A) / 3 on the first unknown (a tangent three times too
        // soft there), diag(A) elsewhere.
        let p = [4.0 / 3.0, 3.0, 2.0];
        let delta = |z: &[f64; 3]| -> [f64; 3] {
            let mut d = [0.0; 3];
            for i in 0..3 {
                let az: f64 = (0..3).map(|j| a[i][j] * z[j]).sum();
                d[i] = -(az - b[i]) / p[i];
            }
            d
        };
        // The exact solution of A z = b (Cramer's rule).
        let det3 = |m: [[f64; 3]; 3]| {
            m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
                + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
        };
        let d = det3(a);
        let exact: Vec<f64> = (0..3)
            .map(|c| {
                let mut m = a;
                for i in 0..3 {
                    m[i][c] = b[i];
                }
                det3(m) / d
            })
            .collect();
        let err = |z: &[f64; 3]| (0..3).map(|i| (z[i] - exact[i]).abs()).fold(0.0, f64::max);
        // Plain: the error grows.
        let mut z = [0.0; 3];
        for _ in 0..8 {
            let d = delta(&z);
            (0..3).for_each(|i| z[i] += d[i]);
        }
        assert!(err(&z) > 1.0, "the plain map should diverge: error {}", err(&z));
        // Mixed with depth 3: exact (to round-off) after n + 1 = 4 steps.
        let mut aa = Anderson::new(3);
        let mut z = [0.0; 3];
        for _ in 0..4 {
            let mut d = delta(&z);
            let _ = aa.mix(&z, &mut d);
            (0..3).for_each(|i| z[i] += d[i]);
        }
        assert!(err(&z) < 1e-12, "mixed error {} after 4 steps", err(&z));
        // Depth 0 leaves the increment alone; clearing restarts the history.
        let mut none = Anderson::new(0);
        let z0 = [0.1, 0.2, 0.3];
        let mut d = delta(&z0);
        let d0 = d;
        assert!(!none.mix(&z0, &mut d));
        assert_eq!(d, d0);
        aa.clear();
        assert!(!aa.mix(&z0, &mut d));
        assert_eq!(d, d0, "a history of one iterate mixes nothing");
        assert_eq!(aa.last_increment(), &d0[..]);
    }

    /// Nearly dependent history columns are dropped, not inverted: a
    /// repeated iterate leaves the step finite and equal to the plain one.
    #[test]
    fn a_repeated_iterate_is_left_out() {
        let mut aa = Anderson::new(3);
        let z = [1.0, 2.0];
        let mut d = [0.5, -0.25];
        aa.mix(&z, &mut d);
        let mut d2 = [0.5, -0.25];
        assert!(!aa.mix(&z, &mut d2));
        assert_eq!(d2, [0.5, -0.25]);
    }
}
