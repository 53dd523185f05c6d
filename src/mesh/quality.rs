//! Mesh quality: the numbers `metagrain mesh` prints and the tests check.

use super::GrainMesh;
use crate::geometry::polygon_area;

/// Quality summary of a grain mesh.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct MeshQuality {
    /// Number of nodes.
    pub nodes: usize,
    /// Number of triangles.
    pub triangles: usize,
    /// Smallest interior angle of any triangle (degrees).
    pub min_angle_deg: f64,
    /// Largest radius ratio `R_circ / (2 r_in)` of any triangle (1 for an
    /// equilateral triangle).
    pub max_radius_ratio: f64,
    /// Shortest and longest edge (m).
    pub min_edge_m: f64,
    /// Longest edge (m).
    pub max_edge_m: f64,
    /// Area enclosed by the meshed void polygon (m^2).
    pub void_area_m2: f64,
    /// `(meshed void area - 0.36 pi R^2) / (0.36 pi R^2)`.
    pub void_area_rel_error: f64,
    /// Area of the triangles (m^2).
    pub solid_area_m2: f64,
    /// `(meshed solid area - exact solid area) / exact solid area`.
    pub solid_area_rel_error: f64,
    /// Nodes on the outer boundary.
    pub outer_boundary_nodes: usize,
    /// Nodes on the void boundary.
    pub void_boundary_nodes: usize,
}

impl GrainMesh {
    /// Computes the quality summary.
    pub fn quality(&self) -> MeshQuality {
        let mut min_angle = f64::INFINITY;
        let mut max_ratio: f64 = 0.0;
        let mut min_edge = f64::INFINITY;
        let mut max_edge: f64 = 0.0;
        for t in &self.triangles {
            let p = t.map(|i| self.nodes[i]);
            let len = |a: usize, b: usize| (p[b][0] - p[a][0]).hypot(p[b][1] - p[a][1]);
            let (a, b, c) = (len(1, 2), len(2, 0), len(0, 1));
            min_edge = min_edge.min(a.min(b).min(c));
            max_edge = max_edge.max(a.max(b).max(c));
            // Angles by the law of cosines, clamped against round-off.
            let ang = |opp: f64, s1: f64, s2: f64| {
                ((s1 * s1 + s2 * s2 - opp * opp) / (2.0 * s1 * s2))
                    .clamp(-1.0, 1.0)
                    .acos()
            };
            let smallest = ang(a, b, c).min(ang(b, c, a)).min(ang(c, a, b));
            min_angle = min_angle.min(smallest.to_degrees());
            let s = 0.5 * (a + b + c);
            let area = (s * (s - a) * (s - b) * (s - c)).max(0.0).sqrt();
            let ratio = if area > 0.0 {
                (a * b * c / (4.0 * area)) / (2.0 * area / s)
            } else {
                f64::INFINITY
            };
            max_ratio = max_ratio.max(ratio);
        }
        let void_area = polygon_area(&self.void_polygon());
        let target = self.shape.void_area_target();
        let solid = self.area();
        let solid_exact = self.shape.solid_area_exact();
        MeshQuality {
            nodes: self.nodes.len(),
            triangles: self.triangles.len(),
            min_angle_deg: min_angle,
            max_radius_ratio: max_ratio,
            min_edge_m: min_edge,
            max_edge_m: max_edge,
            void_area_m2: void_area,
            void_area_rel_error: (void_area - target) / target,
            solid_area_m2: solid,
            solid_area_rel_error: (solid - solid_exact) / solid_exact,
            outer_boundary_nodes: self.outer_loop.len(),
            void_boundary_nodes: self.void_loop.len(),
        }
    }
}
