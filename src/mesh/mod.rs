//! Grain meshing: an unstructured triangular mesh of the annular grain
//! domain, graded from the void (fine enough to resolve the lobes) to a
//! coarser outer size, with a guaranteed minimum angle; its boundary loops,
//! quality measures and exact rotation. Knows nothing of physics.
//!
//! One reference mesh is made per design, at orientation `theta = 0`; a grain
//! of orientation `theta` is that mesh with every node rotated by `theta`
//! ([`GrainMesh::rotated`]), so one mesh (and later one factorisation) serves
//! every orientation. Coordinates are in metres about the grain centre.

mod output;
mod quality;
mod triangulate;

pub use quality::MeshQuality;

use crate::error::{Error, Result};
use crate::geometry::{rotate, CurveTolerance, GrainShape, Point};

/// Default element size along the outer boundary and in the bulk: 0.5 mm (R / 10).
pub const DEFAULT_SIZE_M: f64 = 0.5e-3;
/// Minimum angle that every mesh is guaranteed to reach (degrees); meshing
/// fails with an error rather than return a worse mesh.
pub const GUARANTEED_MIN_ANGLE_DEG: f64 = 20.0;

/// What a mesh is asked to be. Every length is derived from one knob,
/// `size_m`, so a refinement study turns one knob.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MeshParams {
    /// Target edge length on the outer boundary and in the bulk (m).
    pub size_m: f64,
    /// Segments per lobe width along the void at the default size (the lobe
    /// width being the half-period arc `pi r0 / N_lobe`). Default 3.
    pub lobe_resolution: f64,
    /// Angle limit handed to the Delaunay refinement (degrees). Default 28.
    pub refine_angle_deg: f64,
    /// Outer-boundary segments per `size_m`: the outer circle is cut into
    /// segments of about `size_m / outer_resolution`. Default 4 (segments of
    /// 0.125 mm, sagitta 0.4 um): contact is resolved node by node on this
    /// boundary, and one donut's G varies with its orientation by 7.5 % at
    /// 2, 1.8 % at 4 and 0.4 % at 8 (see README).
    pub outer_resolution: f64,
}

impl Default for MeshParams {
    fn default() -> Self {
        MeshParams {
            size_m: DEFAULT_SIZE_M,
            lobe_resolution: 3.0,
            refine_angle_deg: 28.0,
            outer_resolution: 4.0,
        }
    }
}

impl MeshParams {
    /// Parameters with element size `size_m` and the other defaults.
    pub fn with_size(size_m: f64) -> Self {
        MeshParams {
            size_m,
            ..Default::default()
        }
    }

    /// Checks ranges: `size_m` finite and in `(0, R/2]`, `lobe_resolution >= 1`,
    /// `refine_angle_deg` in `[20, 32]`.
    pub fn validate(&self, radius_m: f64) -> Result<()> {
        if !self.size_m.is_finite() || self.size_m <= 0.0 || self.size_m > 0.5 * radius_m {
            return Err(Error::invalid(
                "mesh size",
                format!("{} mm", self.size_m * 1e3),
                format!("a length > 0 and at most R/2 = {} mm", 0.5 * radius_m * 1e3),
            ));
        }
        if self.size_m < 1e-3 * radius_m {
            return Err(Error::invalid(
                "mesh size",
                format!("{} mm", self.size_m * 1e3),
                format!("at least R/1000 = {} mm", 1e-3 * radius_m * 1e3),
            ));
        }
        if !self.lobe_resolution.is_finite() || self.lobe_resolution < 1.0 || self.lobe_resolution > 50.0 {
            return Err(Error::invalid(
                "lobe resolution",
                self.lobe_resolution,
                "a number from 1 to 50",
            ));
        }
        if !self.outer_resolution.is_finite() || self.outer_resolution < 0.5 || self.outer_resolution > 16.0 {
            return Err(Error::invalid(
                "outer resolution",
                self.outer_resolution,
                "a number from 0.5 to 16 (outer segments per mesh size)",
            ));
        }
        if !(GUARANTEED_MIN_ANGLE_DEG..=32.0).contains(&self.refine_angle_deg) {
            return Err(Error::invalid(
                "refinement angle",
                self.refine_angle_deg,
                format!("{GUARANTEED_MIN_ANGLE_DEG} to 32 degrees (above 30 the refinement may not terminate)"),
            ));
        }
        Ok(())
    }

    /// The void curve's discretisation tolerance for `shape`. With
    /// `s = size / 0.5 mm` (1 at the default size): segments at most
    /// `min(size / 2, s * pi r0 / (N_lobe lobe_resolution))` (the lobe width
    /// `pi r0 / N_lobe` gets `lobe_resolution` segments at the default size,
    /// proportionally more when finer), chordal error at most `0.4 um * s^2`
    /// (so the void area converges at second order), turning at most 20 degrees.
    pub fn void_tolerance(&self, shape: &GrainShape) -> CurveTolerance {
        let s = self.size_m / DEFAULT_SIZE_M;
        let mut seg = 0.5 * self.size_m;
        let n = shape.design.lobes();
        if n > 0 {
            let lobe_width = std::f64::consts::PI * shape.r0_m() / n as f64;
            seg = seg.min(s * lobe_width / self.lobe_resolution);
        }
        CurveTolerance {
            max_segment_m: seg,
            chord_tol_m: 0.4e-6 * s * s,
            max_turn_rad: 20f64.to_radians(),
        }
    }

    /// Number of segments of the outer circle: the multiple of 12 next above
    /// `2 pi R outer_resolution / size`, at least 24. A multiple of 12 puts
    /// vertices at every 30 degrees, so a grain at `theta = 0` has a node
    /// exactly at each of its six hexagonal contact directions.
    pub fn outer_segments(&self, radius_m: f64) -> usize {
        let n = 2.0 * std::f64::consts::PI * radius_m * self.outer_resolution / self.size_m;
        (12 * (n / 12.0).ceil() as usize).max(24)
    }
}

/// A triangular mesh of one grain.
///
/// Nodes are numbered: the outer-circle vertices first (counter-clockwise
/// from polar angle 0), then the void polygon's vertices, then the points the
/// refinement added. Triangles are counter-clockwise. Every boundary node
/// lies on the exact boundary curve (to round-off).
#[derive(Debug, Clone, PartialEq)]
pub struct GrainMesh {
    /// Node coordinates (m), about the grain centre.
    pub nodes: Vec<Point>,
    /// Triangles, counter-clockwise node indices.
    pub triangles: Vec<[usize; 3]>,
    /// The outer boundary, counter-clockwise (the solid on the left), closing
    /// node not repeated; starts at the node at polar angle `theta`.
    pub outer_loop: Vec<usize>,
    /// The void boundary, counter-clockwise about the grain centre (the solid
    /// on the right), closing node not repeated.
    pub void_loop: Vec<usize>,
    /// Polar angle (radians, reference frame, increasing from 0) of each node
    /// of `outer_loop`: every outer node lies exactly on the circle of radius R.
    pub outer_phi: Vec<f64>,
    /// Curve parameter `phi` (radians, reference frame, increasing from 0) of
    /// each node of `void_loop`: node `k` is the void point `r(phi_k)`
    /// at `theta = 0`, rotated with the mesh.
    pub void_phi: Vec<f64>,
    /// The orientation (radians) this mesh was rotated to; 0 for a reference mesh.
    pub theta: f64,
    /// The grain shape meshed.
    pub shape: GrainShape,
    /// The parameters used.
    pub params: MeshParams,
}

impl GrainMesh {
    /// Meshes `shape` at the reference orientation `theta = 0`.
    ///
    /// Deterministic: the same shape and parameters give the same mesh, node
    /// for node (spade is pinned to an exact version for this reason: its
    /// refinement order may change between releases).
    pub fn reference(shape: &GrainShape, params: &MeshParams) -> Result<Self> {
        params.validate(shape.radius_m)?;
        let mesh = triangulate::mesh_annulus(shape, params)?;
        let q = mesh.quality();
        if q.min_angle_deg < GUARANTEED_MIN_ANGLE_DEG {
            return Err(Error::Mesh(format!(
                "{}: minimum angle {:.2} deg is below the guaranteed {GUARANTEED_MIN_ANGLE_DEG} deg; try a smaller mesh size",
                shape.design.label(),
                q.min_angle_deg
            )));
        }
        Ok(mesh)
    }

    /// This mesh with every node rotated by `theta` radians about the grain
    /// centre: the mesh of a grain of orientation `self.theta + theta`.
    /// Connectivity and loops are unchanged.
    pub fn rotated(&self, theta: f64) -> Self {
        GrainMesh {
            nodes: self.nodes.iter().map(|&p| rotate(p, theta)).collect(),
            theta: self.theta + theta,
            ..self.clone()
        }
    }

    /// Number of nodes.
    pub fn n_nodes(&self) -> usize {
        self.nodes.len()
    }

    /// The polygon of the outer boundary.
    pub fn outer_polygon(&self) -> Vec<Point> {
        self.outer_loop.iter().map(|&i| self.nodes[i]).collect()
    }

    /// The polygon of the void boundary (counter-clockwise).
    pub fn void_polygon(&self) -> Vec<Point> {
        self.void_loop.iter().map(|&i| self.nodes[i]).collect()
    }

    /// Signed area of triangle `t` (m^2), positive when counter-clockwise.
    pub fn triangle_area(&self, t: usize) -> f64 {
        let [a, b, c] = self.triangles[t].map(|i| self.nodes[i]);
        0.5 * ((b[0] - a[0]) * (c[1] - a[1]) - (c[0] - a[0]) * (b[1] - a[1]))
    }

    /// Total area of the triangles (m^2).
    pub fn area(&self) -> f64 {
        (0..self.triangles.len()).map(|t| self.triangle_area(t)).sum()
    }
}
