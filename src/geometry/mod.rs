//! Geometry of the experiment: the metagrain design and its void curve
//! (PROTOCOL.md section 1), the adaptive discretisation of that curve, the
//! hexagonal shear-cell layout (section 2) and per-grain orientations
//! (section 6). Knows nothing of meshes, finite elements or storage.
//!
//! Lengths are in metres; angles in radians unless a name says `_deg`.
//! The design amplitude `A` is dimensionless, in units of the grain radius `R`.

mod design;
mod lattice;
mod orientation;
mod polyline;

pub use design::{Design, GrainShape, DEFAULT_RADIUS_M, MAX_LOBES, VOID_AREA_FRACTION};
pub use lattice::{CellLayout, Disk, NAMED_SIZES};
pub use orientation::{OrientationProtocol, Orientations};
pub use polyline::{polygon_area, polygon_self_intersects, CurveTolerance};

/// A point or vector of the plane, in metres.
pub type Point = [f64; 2];

/// Rotates `p` by `angle` radians counter-clockwise about the origin.
#[inline]
pub fn rotate(p: Point, angle: f64) -> Point {
    rotate_sc(p, angle.sin_cos())
}

/// Rotates `p` by the angle whose `(sin, cos)` is `sc` (precomputed once for a body).
#[inline]
pub fn rotate_sc(p: Point, (s, c): (f64, f64)) -> Point {
    [c * p[0] - s * p[1], s * p[0] + c * p[1]]
}
