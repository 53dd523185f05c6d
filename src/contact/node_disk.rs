//! Node against a rigid disk of a platen: the exact signed distance.

use super::{BodyNode, Contact, ContactId};
use crate::geometry::Point;

#[allow(clippy::too_many_arguments)]
/// The contact of grain node `xs` with the disk of centre `c` and radius
/// `r`, if its gap is below `max_gap`. `disk` is the platen's node
/// ([`BodyNode::TopPlaten`] or [`BodyNode::Fixed`]).
pub fn node_disk(
    id: ContactId,
    slave: BodyNode,
    xs: Point,
    c: Point,
    r: f64,
    disk: BodyNode,
    max_gap: f64,
    tributary_m: f64,
) -> Option<Contact> {
    let d = [xs[0] - c[0], xs[1] - c[1]];
    // Most nodes of a grain near a disk are far from it: out on the squared
    // distance, before any root.
    let d2 = d[0] * d[0] + d[1] * d[1];
    let far = r + max_gap;
    if far > 0.0 && d2 >= far * far {
        return None;
    }
    let dist = d2.sqrt();
    let gap = dist - r;
    if gap >= max_gap || dist <= 0.0 {
        return None;
    }
    let n = [d[0] / dist, d[1] / dist];
    Some(Contact {
        id,
        gap,
        normal: n,
        tangent: [-n[1], n[0]],
        nodes: [slave, disk, BodyNode::Fixed],
        weights: [1.0, -1.0, 0.0],
        n_nodes: 2,
        tributary_m,
    })
}
