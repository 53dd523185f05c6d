//! Node against a segment of another grain's outer boundary.

use super::{BodyNode, Contact, ContactId};
use crate::geometry::Point;

/// Gap of the point `xs` against the segment `x1 -> x2` of a boundary that
/// runs counter-clockwise around its solid (outward normal to the right of
/// the segment). Returns `(gap, normal, xi)` when the projection falls on
/// the segment (`0 <= xi <= 1`).
pub fn node_segment(xs: Point, x1: Point, x2: Point) -> Option<(f64, Point, f64)> {
    let a = [x2[0] - x1[0], x2[1] - x1[1]];
    let l2 = a[0] * a[0] + a[1] * a[1];
    if l2 <= 0.0 {
        return None;
    }
    let d = [xs[0] - x1[0], xs[1] - x1[1]];
    let xi = (d[0] * a[0] + d[1] * a[1]) / l2;
    if !(0.0..=1.0).contains(&xi) {
        return None;
    }
    let l = l2.sqrt();
    let n = [a[1] / l, -a[0] / l];
    Some((d[0] * n[0] + d[1] * n[1], n, xi))
}

/// The closest segment of the master boundary `points` (counter-clockwise,
/// closed) to `xs`, starting the search at segment `guess` and walking to the
/// nearest one. Returns the contact if the gap is below `max_gap`.
#[allow(clippy::too_many_arguments)]
pub fn node_boundary(
    id: ContactId,
    slave: BodyNode,
    xs: Point,
    master_grain: u32,
    points: &[Point],
    guess: usize,
    max_gap: f64,
    tributary_m: f64,
) -> Option<Contact> {
    let m = points.len();
    let eval = |k: usize| node_segment(xs, points[k % m], points[(k + 1) % m]).map(|(g, n, xi)| (k % m, g, n, xi));
    // Search a window around the guess, then keep walking while it improves.
    let mut best: Option<(usize, f64, Point, f64)> = None;
    let consider = |best: &mut Option<(usize, f64, Point, f64)>, k: usize| {
        if let Some(c) = eval(k) {
            if best.is_none_or(|b| c.1.abs() < b.1.abs()) {
                *best = Some(c);
            }
        }
    };
    for off in 0..5 {
        consider(&mut best, (guess + m + off).wrapping_sub(2) % m);
    }
    let (k, g, n, xi) = best?;
    if g >= max_gap {
        return None;
    }
    Some(Contact {
        id,
        gap: g,
        normal: n,
        tangent: [-n[1], n[0]],
        nodes: [
            slave,
            BodyNode::Grain {
                grain: master_grain,
                pos: k as u32,
            },
            BodyNode::Grain {
                grain: master_grain,
                pos: ((k + 1) % m) as u32,
            },
        ],
        weights: [1.0, -(1.0 - xi), -xi],
        n_nodes: 3,
        tributary_m,
    })
}
