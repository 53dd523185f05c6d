//! Analysis of a run's measurements: the least-squares fit that gives `G`,
//! and the contact-force anisotropy. Knows nothing of storage.

use crate::geometry::Point;

/// A least-squares line `y = intercept + slope x` and its quality.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct LineFit {
    /// Slope.
    pub slope: f64,
    /// Intercept.
    pub intercept: f64,
    /// Coefficient of determination `R^2` (1 for a perfect line).
    pub r2: f64,
    /// Number of points used.
    pub points: usize,
}

/// Fits `y` against `x` over the points with `x >= x_min`, a point on the
/// threshold up to round-off (relative 1e-9) included: quasi-static
/// increments put one exactly there (`gamma = 10/60 gamma_max = 0.005`),
/// and round-off must not decide whether it counts. `None` with fewer than
/// two such points or no spread in `x`.
pub fn fit_line(x: &[f64], y: &[f64], x_min: f64) -> Option<LineFit> {
    let threshold = x_min - 1e-9 * x_min.abs();
    let pts: Vec<(f64, f64)> = x
        .iter()
        .zip(y)
        .filter(|(a, _)| **a >= threshold)
        .map(|(a, b)| (*a, *b))
        .collect();
    let n = pts.len();
    if n < 2 {
        return None;
    }
    let mx = pts.iter().map(|p| p.0).sum::<f64>() / n as f64;
    let my = pts.iter().map(|p| p.1).sum::<f64>() / n as f64;
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let syy: f64 = pts.iter().map(|p| (p.1 - my).powi(2)).sum();
    if sxx <= 0.0 {
        return None;
    }
    let slope = sxy / sxx;
    let ss_res: f64 = pts.iter().map(|p| (p.1 - my - slope * (p.0 - mx)).powi(2)).sum();
    let r2 = if syy > 0.0 { 1.0 - ss_res / syy } else { 1.0 };
    Some(LineFit {
        slope,
        intercept: my - slope * mx,
        r2,
        points: n,
    })
}

/// The fabric tensor of contact forces, `chi = sum_i (f_i / sum_j f_j) n_i n_i`
/// with `f_i` the magnitude and `n_i` the direction of the total force of
/// contact `i`; returns `lambda_max - lambda_min` of `chi` (0 with no force).
pub fn anisotropy(forces: &[Point]) -> f64 {
    let total: f64 = forces.iter().map(|f| f[0].hypot(f[1])).sum();
    if total <= 0.0 {
        return 0.0;
    }
    let (mut a, mut b, mut c) = (0.0, 0.0, 0.0);
    for f in forces {
        let m = f[0].hypot(f[1]);
        if m > 0.0 {
            let (nx, ny) = (f[0] / m, f[1] / m);
            let w = m / total;
            a += w * nx * nx;
            b += w * nx * ny;
            c += w * ny * ny;
        }
    }
    // Eigenvalue gap of [[a, b], [b, c]].
    ((a - c).powi(2) + 4.0 * b * b).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn line_fit_recovers_a_line_and_scores_noise() {
        let x: Vec<f64> = (0..31).map(|i| i as f64 * 1e-3).collect();
        let y: Vec<f64> = x.iter().map(|v| 2.0 + 5e4 * v).collect();
        let f = fit_line(&x, &y, 0.005).unwrap();
        assert!((f.slope - 5e4).abs() < 1e-7 && (f.intercept - 2.0).abs() < 1e-9 && (f.r2 - 1.0).abs() < 1e-12);
        assert_eq!(f.points, 26);
        let noisy: Vec<f64> = y
            .iter()
            .enumerate()
            .map(|(i, v)| v + if i % 2 == 0 { 500.0 } else { -500.0 })
            .collect();
        assert!(fit_line(&x, &noisy, 0.005).unwrap().r2 < 0.95);
        assert!(fit_line(&x, &y, 1.0).is_none());
    }

    #[test]
    fn a_point_on_the_fit_threshold_counts_whatever_its_round_off() {
        let below = 0.005 * (1.0 - 1e-15);
        let x = [0.004, below, 0.01, 0.02];
        let y = [0.0, 1.0, 2.0, 4.0];
        assert_eq!(fit_line(&x, &y, 0.005).unwrap().points, 3);
        assert_eq!(fit_line(&x, &y, 0.0051).unwrap().points, 2);
    }

    #[test]
    fn anisotropy_of_known_fabrics() {
        // All forces along one direction: chi = n n, eigenvalues 1 and 0.
        assert!((anisotropy(&[[1.0, 0.0], [-3.0, 0.0]]) - 1.0).abs() < 1e-15);
        // Equal forces along x and y: isotropic.
        assert!(anisotropy(&[[2.0, 0.0], [0.0, 2.0]]).abs() < 1e-15);
        // Three equal forces at 120 degrees: isotropic.
        let f: Vec<Point> = (0..3)
            .map(|k| {
                let a = 2.0 * std::f64::consts::PI * k as f64 / 3.0;
                [a.cos(), a.sin()]
            })
            .collect();
        assert!(anisotropy(&f) < 1e-15);
        // Weights: 3 along x, 1 along y: eigenvalues 0.75, 0.25.
        assert!((anisotropy(&[[3.0, 0.0], [0.0, 1.0]]) - 0.5).abs() < 1e-15);
        assert_eq!(anisotropy(&[]), 0.0);
    }
}
