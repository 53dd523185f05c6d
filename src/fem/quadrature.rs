//! Quadrature rules on the triangle (barycentric points, weights summing to
//! one) and on a segment.

/// A triangle rule: barycentric coordinates `(L1, L2, L3)` and weights that
/// sum to 1 (multiply by the triangle's area).
pub struct TriangleRule {
    /// Barycentric points.
    pub points: &'static [[f64; 3]],
    /// Weights, summing to 1.
    pub weights: &'static [f64],
}

/// Three points at the edge midpoints' inward neighbours: exact for degree 2.
pub const TRI_DEGREE_2: TriangleRule = TriangleRule {
    points: &[
        [2.0 / 3.0, 1.0 / 6.0, 1.0 / 6.0],
        [1.0 / 6.0, 2.0 / 3.0, 1.0 / 6.0],
        [1.0 / 6.0, 1.0 / 6.0, 2.0 / 3.0],
    ],
    weights: &[1.0 / 3.0, 1.0 / 3.0, 1.0 / 3.0],
};

const A4: f64 = 0.445_948_490_915_965;
const B4: f64 = 0.091_576_213_509_771;
const WA4: f64 = 0.223_381_589_678_011;
const WB4: f64 = 0.109_951_743_655_322;

/// Dunavant's six-point rule, exact for degree 4.
pub const TRI_DEGREE_4: TriangleRule = TriangleRule {
    points: &[
        [1.0 - 2.0 * A4, A4, A4],
        [A4, 1.0 - 2.0 * A4, A4],
        [A4, A4, 1.0 - 2.0 * A4],
        [1.0 - 2.0 * B4, B4, B4],
        [B4, 1.0 - 2.0 * B4, B4],
        [B4, B4, 1.0 - 2.0 * B4],
    ],
    weights: &[WA4, WA4, WA4, WB4, WB4, WB4],
};

/// Three-point Gauss-Legendre rule on `[0, 1]` (exact for degree 5):
/// `(point, weight)` pairs, weights summing to 1.
pub const SEGMENT_GAUSS_3: [(f64, f64); 3] = [
    (0.5 - 0.387_298_334_620_741_7, 5.0 / 18.0),
    (0.5, 8.0 / 18.0),
    (0.5 + 0.387_298_334_620_741_7, 5.0 / 18.0),
];

#[cfg(test)]
mod tests {
    use super::*;

    /// Integral over the reference triangle of `L1^a L2^b L3^c` times 2 (to
    /// normalise by the area): `2 a! b! c! / (a + b + c + 2)!`.
    fn exact(a: u32, b: u32, c: u32) -> f64 {
        let f = |n: u32| (1..=n).map(|k| k as f64).product::<f64>();
        2.0 * f(a) * f(b) * f(c) / f(a + b + c + 2)
    }

    #[test]
    fn rules_integrate_their_degree_exactly() {
        for (rule, max_degree) in [(TRI_DEGREE_2, 2), (TRI_DEGREE_4, 4)] {
            for degree in 0..=max_degree {
                for a in 0..=degree {
                    for b in 0..=degree - a {
                        let c = degree - a - b;
                        let q: f64 = rule
                            .points
                            .iter()
                            .zip(rule.weights)
                            .map(|(p, w)| w * p[0].powi(a as i32) * p[1].powi(b as i32) * p[2].powi(c as i32))
                            .sum();
                        assert!(
                            (q - exact(a, b, c)).abs() < 1e-13,
                            "degree {degree}: {a} {b} {c}: {q} vs {}",
                            exact(a, b, c)
                        );
                    }
                }
            }
        }
        for k in 0..=5 {
            let q: f64 = SEGMENT_GAUSS_3.iter().map(|(x, w)| w * x.powi(k)).sum();
            assert!((q - 1.0 / (k as f64 + 1.0)).abs() < 1e-14);
        }
    }
}
