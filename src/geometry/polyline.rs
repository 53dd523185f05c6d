//! Adaptive discretisation of the void curve into a closed polygon that
//! bounds the segment length, the chordal error and the turning angle.
//!
//! The sharp lobe tips of `A = 0.30, N_lobe = 42` (tip radii of curvature
//! from 7 um at the void's tips down to 0.6 um at the solid's) get short
//! segments; the donut's circle gets uniform ones. Vertices lie exactly on the curve; every lobe tip and valley
//! (`N_lobe (phi - theta) = k pi`) is a vertex.

use std::f64::consts::PI;

use super::{GrainShape, Point};
use crate::error::{Error, Result};

/// How finely a curve is discretised. Lengths in metres.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct CurveTolerance {
    /// Largest chord length of a segment (m).
    pub max_segment_m: f64,
    /// Largest distance between the curve and its chord (m).
    pub chord_tol_m: f64,
    /// Largest change of the tangent direction across one segment (radians).
    /// Bounding it keeps the polygon's interior angles near 180 degrees, so
    /// the mesher never meets a sharp input angle.
    pub max_turn_rad: f64,
}

impl CurveTolerance {
    /// Checks that every field is finite and positive.
    pub fn validate(&self) -> Result<()> {
        for (name, v) in [
            ("void max segment", self.max_segment_m),
            ("chordal tolerance", self.chord_tol_m),
            ("max turning angle", self.max_turn_rad),
        ] {
            if !v.is_finite() || v <= 0.0 {
                return Err(Error::invalid(name, v, "a finite value > 0"));
            }
        }
        if self.max_turn_rad > PI / 4.0 {
            return Err(Error::invalid(
                "max turning angle",
                self.max_turn_rad.to_degrees(),
                "at most 45 degrees",
            ));
        }
        Ok(())
    }
}

/// Smallest parameter interval that is still bisected (radians): a guard
/// against a tolerance that no floating-point subdivision can meet.
const MIN_DPHI: f64 = 1e-10;

/// Samples per initial interval for integrating the point density.
const DENSITY_SAMPLES: usize = 2048;

impl GrainShape {
    /// The void boundary as a closed polygon, counter-clockwise, vertices on
    /// the curve at orientation `theta`: returns the polar angles `phi` of the
    /// vertices (increasing from `theta`, the closing vertex not repeated) and
    /// the points.
    ///
    /// Vertices are equidistributed along the curve against the local spacing
    /// `L = min(max_segment, sqrt(8 chord_tol / kappa), max_turn / kappa)`
    /// (`kappa` the curvature), interval by interval between consecutive tips
    /// and valleys, so that the polygon varies smoothly with the tolerances
    /// (clean convergence under refinement). A final pass bisects any segment
    /// that still breaks a bound.
    pub fn void_polygon(&self, theta: f64, tol: &CurveTolerance) -> Result<(Vec<f64>, Vec<Point>)> {
        tol.validate()?;
        let n = self.design.lobes();
        // Tips and valleys of the lobes bound the initial intervals (at least 8).
        let initial = if n == 0 { 8 } else { (2 * n as usize).max(8) };
        let step = 2.0 * PI / initial as f64;
        let mut phis = Vec::new();
        let mut cumulative = vec![0.0; DENSITY_SAMPLES + 1];
        let mut stack: Vec<(f64, f64)> = Vec::new();
        for k in 0..initial {
            let a = theta + k as f64 * step;
            // Cumulative number of segments along the interval (trapezoid rule).
            let h = step / DENSITY_SAMPLES as f64;
            let mut prev = self.point_density(a, theta, tol);
            for i in 1..=DENSITY_SAMPLES {
                let d = self.point_density(a + i as f64 * h, theta, tol);
                cumulative[i] = cumulative[i - 1] + 0.5 * (prev + d) * h;
                prev = d;
            }
            let total = cumulative[DENSITY_SAMPLES];
            let segments = (total - 1e-9).ceil().max(1.0) as usize;
            let mut knots = Vec::with_capacity(segments + 1);
            knots.push(a);
            let mut i = 0;
            for j in 1..segments {
                let target = total * j as f64 / segments as f64;
                while cumulative[i + 1] < target {
                    i += 1;
                }
                let t = (target - cumulative[i]) / (cumulative[i + 1] - cumulative[i]);
                knots.push(a + (i as f64 + t) * h);
            }
            knots.push(a + step);
            for w in knots.windows(2) {
                stack.push((w[0], w[1]));
                while let Some((a, b)) = stack.pop() {
                    if b - a > MIN_DPHI && self.needs_split(a, b, theta, tol) {
                        let m = 0.5 * (a + b);
                        stack.push((m, b));
                        stack.push((a, m));
                    } else {
                        phis.push(a);
                    }
                }
            }
        }
        let points = phis.iter().map(|&p| self.void_point(p, theta)).collect();
        Ok((phis, points))
    }

    /// Segments per radian of `phi` wanted at `phi`: `|dp/dphi| / L`.
    fn point_density(&self, phi: f64, theta: f64, tol: &CurveTolerance) -> f64 {
        let n = self.design.lobes() as f64;
        let (r, dr) = (self.void_radius(phi, theta), self.void_radius_derivative(phi, theta));
        let ddr = -self.amplitude_m() * n * n * (n * (phi - theta)).cos();
        let speed2 = r * r + dr * dr;
        let kappa = (r * r + 2.0 * dr * dr - r * ddr).abs() / speed2.powf(1.5);
        let spacing = tol
            .max_segment_m
            .min((8.0 * tol.chord_tol_m / kappa).sqrt())
            .min(tol.max_turn_rad / kappa);
        speed2.sqrt() / spacing
    }

    fn needs_split(&self, a: f64, b: f64, theta: f64, tol: &CurveTolerance) -> bool {
        let pa = self.void_point(a, theta);
        let pb = self.void_point(b, theta);
        let chord = [pb[0] - pa[0], pb[1] - pa[1]];
        let len = chord[0].hypot(chord[1]);
        if len > tol.max_segment_m {
            return true;
        }
        for t in [0.25, 0.5, 0.75] {
            let p = self.void_point(a + t * (b - a), theta);
            if point_segment_distance(p, pa, pb) > tol.chord_tol_m {
                return true;
            }
        }
        let ta = self.void_tangent(a, theta);
        let tb = self.void_tangent(b, theta);
        let cross = ta[0] * tb[1] - ta[1] * tb[0];
        let dot = ta[0] * tb[0] + ta[1] * tb[1];
        cross.atan2(dot).abs() > tol.max_turn_rad
    }
}

/// Distance from `p` to the segment `[a, b]`.
pub(crate) fn point_segment_distance(p: Point, a: Point, b: Point) -> f64 {
    let ab = [b[0] - a[0], b[1] - a[1]];
    let ap = [p[0] - a[0], p[1] - a[1]];
    let l2 = ab[0] * ab[0] + ab[1] * ab[1];
    let t = if l2 > 0.0 {
        ((ap[0] * ab[0] + ap[1] * ab[1]) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let d = [ap[0] - t * ab[0], ap[1] - t * ab[1]];
    d[0].hypot(d[1])
}

/// Signed area of a closed polygon (shoelace; positive when counter-clockwise).
pub fn polygon_area(points: &[Point]) -> f64 {
    let n = points.len();
    let mut twice = 0.0;
    for i in 0..n {
        let p = points[i];
        let q = points[(i + 1) % n];
        twice += p[0] * q[1] - q[0] * p[1];
    }
    0.5 * twice
}

/// Whether a closed polygon crosses itself (two non-adjacent edges meet).
/// Uses a uniform grid of edge boxes, so it costs about linear time.
pub fn polygon_self_intersects(points: &[Point]) -> bool {
    let n = points.len();
    if n < 4 {
        return false;
    }
    let edge = |i: usize| (points[i], points[(i + 1) % n]);
    let mut len = 0.0;
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for i in 0..n {
        let (a, b) = edge(i);
        len += (b[0] - a[0]).hypot(b[1] - a[1]);
        for c in 0..2 {
            lo[c] = lo[c].min(a[c]);
            hi[c] = hi[c].max(a[c]);
        }
    }
    let cell = (len / n as f64).max(1e-300) * 2.0;
    let key = |x: f64, c: usize| ((x - lo[c]) / cell).floor() as i64;
    let mut grid: std::collections::HashMap<(i64, i64), Vec<usize>> = Default::default();
    for i in 0..n {
        let (a, b) = edge(i);
        for gx in key(a[0].min(b[0]), 0)..=key(a[0].max(b[0]), 0) {
            for gy in key(a[1].min(b[1]), 1)..=key(a[1].max(b[1]), 1) {
                grid.entry((gx, gy)).or_default().push(i);
            }
        }
    }
    let orient = |a: Point, b: Point, c: Point| (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
    for list in grid.values() {
        for (ii, &i) in list.iter().enumerate() {
            for &j in &list[ii + 1..] {
                if (i + 1) % n == j || (j + 1) % n == i || i == j {
                    continue;
                }
                let (a, b) = edge(i);
                let (c, d) = edge(j);
                let (d1, d2) = (orient(a, b, c), orient(a, b, d));
                let (d3, d4) = (orient(c, d, a), orient(c, d, b));
                if d1 * d2 < 0.0 && d3 * d4 < 0.0 {
                    return true;
                }
            }
        }
    }
    false
}
