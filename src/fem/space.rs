//! The finite-element space of one grain: linear (3-node) or quadratic
//! (6-node, isoparametric) triangles on a grain mesh, with the DOF numbering
//! and the boundary node loops that loads and contact use.
//!
//! DOFs are interleaved, `2 i` = `u_x` and `2 i + 1` = `u_y` of node `i`.
//! Quadratic elements add one mid-side node per edge, numbered after the
//! mesh's nodes; on the outer circle and the void curve the mid-side node is
//! placed on the exact curve (at the mean curve parameter of the edge's
//! ends), elsewhere at the edge midpoint. Element node order is VTK's:
//! corners `0, 1, 2` (counter-clockwise), then mid-sides `01, 12, 20`.

use std::collections::HashMap;

use crate::error::{Error, Result};
use crate::geometry::Point;
use crate::mesh::GrainMesh;

/// Polynomial order of the elements.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum ElementOrder {
    /// 3-node linear triangles (constant strain): the fast baseline.
    Linear,
    /// 6-node quadratic isoparametric triangles: the accurate option.
    Quadratic,
}

impl ElementOrder {
    /// From the user's `1` or `2`.
    pub fn from_int(order: u32) -> Result<Self> {
        match order {
            1 => Ok(ElementOrder::Linear),
            2 => Ok(ElementOrder::Quadratic),
            o => Err(Error::invalid(
                "element order",
                o,
                "1 (linear triangles) or 2 (quadratic triangles)",
            )),
        }
    }

    /// `1` or `2`.
    pub fn as_int(self) -> u32 {
        match self {
            ElementOrder::Linear => 1,
            ElementOrder::Quadratic => 2,
        }
    }

    /// Nodes per element (3 or 6).
    pub fn nodes_per_element(self) -> usize {
        match self {
            ElementOrder::Linear => 3,
            ElementOrder::Quadratic => 6,
        }
    }
}

/// Nodes, elements and boundary loops of one grain's FE discretisation, in
/// the reference orientation of its mesh.
#[derive(Debug, Clone)]
pub struct FeSpace {
    /// Element order.
    pub order: ElementOrder,
    /// Node coordinates (m): the mesh's nodes, then (quadratic) mid-side nodes.
    pub nodes: Vec<Point>,
    /// Element connectivity, `nodes_per_element` entries per element.
    pub elements: Vec<usize>,
    /// The outer boundary, counter-clockwise (solid on the left); for
    /// quadratic elements corner and mid-side nodes alternate, starting with a
    /// corner. Closing node not repeated.
    pub outer_loop: Vec<usize>,
    /// The void boundary, counter-clockwise about the centre (solid on the
    /// right), alternating like `outer_loop`.
    pub void_loop: Vec<usize>,
    /// Number of corner (mesh) nodes; mid-side nodes follow.
    pub n_corner_nodes: usize,
}

impl FeSpace {
    /// The space of `order` on `mesh` (normally a reference mesh, `theta = 0`).
    pub fn new(mesh: &GrainMesh, order: ElementOrder) -> Self {
        let n = mesh.nodes.len();
        match order {
            ElementOrder::Linear => FeSpace {
                order,
                nodes: mesh.nodes.clone(),
                elements: mesh.triangles.iter().flatten().copied().collect(),
                outer_loop: mesh.outer_loop.clone(),
                void_loop: mesh.void_loop.clone(),
                n_corner_nodes: n,
            },
            ElementOrder::Quadratic => Self::quadratic(mesh),
        }
    }

    fn quadratic(mesh: &GrainMesh) -> Self {
        let mut nodes = mesh.nodes.clone();
        let (s, c) = mesh.theta.sin_cos();
        let rot = |p: Point| [c * p[0] - s * p[1], s * p[0] + c * p[1]];
        // Mid-side points of boundary edges, on the exact curves.
        let mut curved: HashMap<(usize, usize), Point> = HashMap::new();
        let r = mesh.shape.radius_m;
        let close = |phi: &[f64], k: usize| {
            if k + 1 < phi.len() {
                phi[k + 1]
            } else {
                phi[0] + 2.0 * std::f64::consts::PI
            }
        };
        for k in 0..mesh.outer_loop.len() {
            let (a, b) = (mesh.outer_loop[k], mesh.outer_loop[(k + 1) % mesh.outer_loop.len()]);
            let phi = 0.5 * (mesh.outer_phi[k] + close(&mesh.outer_phi, k));
            curved.insert(key(a, b), rot([r * phi.cos(), r * phi.sin()]));
        }
        for k in 0..mesh.void_loop.len() {
            let (a, b) = (mesh.void_loop[k], mesh.void_loop[(k + 1) % mesh.void_loop.len()]);
            let phi = 0.5 * (mesh.void_phi[k] + close(&mesh.void_phi, k));
            curved.insert(key(a, b), rot(mesh.shape.void_point(phi, 0.0)));
        }
        let mut mid: HashMap<(usize, usize), usize> = HashMap::new();
        let mut elements = Vec::with_capacity(6 * mesh.triangles.len());
        for t in &mesh.triangles {
            let mut ids = [0usize; 3];
            for (k, id) in ids.iter_mut().enumerate() {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                *id = *mid.entry(key(a, b)).or_insert_with(|| {
                    let p = curved.get(&key(a, b)).copied().unwrap_or_else(|| {
                        let (pa, pb) = (mesh.nodes[a], mesh.nodes[b]);
                        [0.5 * (pa[0] + pb[0]), 0.5 * (pa[1] + pb[1])]
                    });
                    nodes.push(p);
                    nodes.len() - 1
                });
            }
            elements.extend_from_slice(&[t[0], t[1], t[2], ids[0], ids[1], ids[2]]);
        }
        let interleave = |lp: &[usize]| -> Vec<usize> {
            (0..lp.len())
                .flat_map(|k| [lp[k], mid[&key(lp[k], lp[(k + 1) % lp.len()])]])
                .collect()
        };
        FeSpace {
            order: ElementOrder::Quadratic,
            outer_loop: interleave(&mesh.outer_loop),
            void_loop: interleave(&mesh.void_loop),
            nodes,
            elements,
            n_corner_nodes: mesh.nodes.len(),
        }
    }

    /// Number of nodes.
    pub fn n_nodes(&self) -> usize {
        self.nodes.len()
    }

    /// Number of DOFs, `2 n_nodes`.
    pub fn n_dofs(&self) -> usize {
        2 * self.nodes.len()
    }

    /// Number of elements.
    pub fn n_elements(&self) -> usize {
        self.elements.len() / self.order.nodes_per_element()
    }

    /// Node indices of element `e`.
    pub fn element(&self, e: usize) -> &[usize] {
        let k = self.order.nodes_per_element();
        &self.elements[k * e..k * (e + 1)]
    }

    /// The DOFs of the outer-boundary nodes, in loop order (`x, y` per node):
    /// the only DOFs that contact ever touches.
    pub fn outer_dofs(&self) -> Vec<usize> {
        self.outer_loop.iter().flat_map(|&i| [2 * i, 2 * i + 1]).collect()
    }
}

fn key(a: usize, b: usize) -> (usize, usize) {
    if a < b {
        (a, b)
    } else {
        (b, a)
    }
}
