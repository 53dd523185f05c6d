//! Node against a segment of another grain's outer boundary.

use super::{BodyNode, Contact, ContactId};
use crate::geometry::Point;

/// Gap of the point `xs` against the segment `x1 -> x2` of a boundary that
/// runs counter-clockwise around its solid (outward normal to the right of
/// the segment). Returns `(gap, normal, xi)` when the projection falls on
/// the segment extended by `slack` at each end (`-slack <= xi <= 1 + slack`).
pub fn node_segment(xs: Point, x1: Point, x2: Point, slack: f64) -> Option<(f64, Point, f64)> {
    let a = [x2[0] - x1[0], x2[1] - x1[1]];
    let l2 = a[0] * a[0] + a[1] * a[1];
    if l2 <= 0.0 {
        return None;
    }
    let d = [xs[0] - x1[0], xs[1] - x1[1]];
    let xi = (d[0] * a[0] + d[1] * a[1]) / l2;
    if !(-slack..=1.0 + slack).contains(&xi) {
        return None;
    }
    let l = l2.sqrt();
    let n = [a[1] / l, -a[0] / l];
    Some((d[0] * n[0] + d[1] * n[1], n, xi))
}

/// How far (in segment lengths) a slave node may slide past the end of the
/// master segment it was paired with earlier in the same step before the
/// pairing is searched again.
pub const SEGMENT_SLACK: f64 = 0.25;

/// The closest segment of the master boundary of `m` points `point(k)`
/// (counter-clockwise, closed) to `xs`, among the five around segment
/// `guess`; or, if `kept` is
/// given and `xs` still projects within `SEGMENT_SLACK` of it, that segment.
/// Keeping a pairing within a Newton solve keeps the gap smooth: where a
/// slave node sits on a master vertex, the closest segment would otherwise
/// flip between the vertex's two segments from one iterate to the next.
/// Returns the contact if the gap is below `max_gap`.
#[allow(clippy::too_many_arguments)]
pub fn node_boundary(
    id: ContactId,
    slave: BodyNode,
    xs: Point,
    master_grain: u32,
    point: impl Fn(usize) -> Point,
    m: usize,
    guess: usize,
    kept: Option<usize>,
    max_gap: f64,
    tributary_m: f64,
) -> Option<Contact> {
    let eval_with = |k: usize, slack: f64| {
        node_segment(xs, point(k % m), point((k + 1) % m), slack).map(|(g, n, xi)| (k % m, g, n, xi))
    };
    let mut best: Option<(usize, f64, Point, f64)> = kept.and_then(|k| eval_with(k, SEGMENT_SLACK));
    if best.is_none() {
        // The five segments around the guess: their six vertices computed
        // once each (a vertex is the end of one segment and the start of
        // the next).
        let first = (guess + m).wrapping_sub(2);
        let vertex: [Point; 6] = std::array::from_fn(|i| point((first + i) % m));
        for off in 0..5 {
            if let Some((g, n, xi)) = node_segment(xs, vertex[off], vertex[off + 1], 0.0) {
                if best.is_none_or(|b| g.abs() < b.1.abs()) {
                    best = Some(((first + off) % m, g, n, xi));
                }
            }
        }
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
