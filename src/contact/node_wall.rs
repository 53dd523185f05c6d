//! Node against a vertical wall.

use super::{BodyNode, Contact, ContactId, Master};
use crate::geometry::Point;

/// The contact of grain node `xs` with the wall at `x = wall_x` (the left
/// wall holds grains at `x > wall_x`, the right one at `x < wall_x`), if its
/// gap is below `max_gap`.
pub fn node_wall(
    id: ContactId,
    slave: BodyNode,
    xs: Point,
    wall_x: f64,
    max_gap: f64,
    tributary_m: f64,
) -> Option<Contact> {
    let (gap, n) = match id.master {
        Master::LeftWall => (xs[0] - wall_x, [1.0, 0.0]),
        Master::RightWall => (wall_x - xs[0], [-1.0, 0.0]),
        _ => return None,
    };
    if gap >= max_gap {
        return None;
    }
    Some(Contact {
        id,
        gap,
        normal: n,
        tangent: [-n[1], n[0]],
        nodes: [slave, BodyNode::Fixed, BodyNode::Fixed],
        weights: [1.0, 0.0, 0.0],
        n_nodes: 1,
        tributary_m,
    })
}
