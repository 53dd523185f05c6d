//! The annulus mesher: a constrained Delaunay triangulation of the outer
//! circle and the void polygon (spade), refined by Ruppert/Chew refinement
//! with an angle limit and an area bound. The fine void segments drive the
//! refinement near the void; the area bound sets the bulk size, so the mesh
//! grades from the void to the outer size by itself.

use std::collections::{HashMap, HashSet};

use spade::{AngleLimit, ConstrainedDelaunayTriangulation, Point2, RefinementParameters, Triangulation};

use super::{GrainMesh, MeshParams};
use crate::error::{Error, Result};
use crate::geometry::{polygon_area, GrainShape, Point};

/// Upper bound on the points the refinement may add.
const MAX_STEINER_POINTS: usize = 5_000_000;

pub(super) fn mesh_annulus(shape: &GrainShape, params: &MeshParams) -> Result<GrainMesh> {
    let r = shape.radius_m;
    let n_outer = params.outer_segments(r);
    let (_, void_pts) = shape.void_polygon(0.0, &params.void_tolerance(shape))?;

    let mut vertices: Vec<Point2<f64>> = Vec::with_capacity(n_outer + void_pts.len());
    let mut edges: Vec<[usize; 2]> = Vec::with_capacity(n_outer + void_pts.len());
    for k in 0..n_outer {
        let a = 2.0 * std::f64::consts::PI * k as f64 / n_outer as f64;
        vertices.push(Point2::new(r * a.cos(), r * a.sin()));
        edges.push([k, (k + 1) % n_outer]);
    }
    let nv = void_pts.len();
    for (k, p) in void_pts.iter().enumerate() {
        vertices.push(Point2::new(p[0], p[1]));
        edges.push([n_outer + k, n_outer + (k + 1) % nv]);
    }

    let mut cdt: ConstrainedDelaunayTriangulation<Point2<f64>> =
        ConstrainedDelaunayTriangulation::bulk_load_cdt(vertices, edges)
            .map_err(|e| Error::Mesh(format!("{}: triangulation failed: {e:?}", shape.design.label())))?;

    let h = params.size_m;
    let refinement = RefinementParameters::<f64>::new()
        .exclude_outer_faces(true)
        .with_angle_limit(AngleLimit::from_deg(params.refine_angle_deg))
        .with_max_allowed_area(0.25 * 3f64.sqrt() * h * h)
        .with_max_additional_vertices(MAX_STEINER_POINTS);
    let result = cdt.refine(refinement);
    if !result.refinement_complete {
        return Err(Error::Mesh(format!(
            "{}: refinement did not complete within {MAX_STEINER_POINTS} added points",
            shape.design.label()
        )));
    }
    let excluded: HashSet<_> = result.excluded_faces.iter().copied().collect();

    // Compact the vertices used by the included faces, keeping spade's order
    // (input vertices first, in input order, then the added ones).
    let mut used = vec![false; cdt.num_vertices()];
    let mut raw_tris = Vec::new();
    for face in cdt.inner_faces() {
        if excluded.contains(&face.fix()) {
            continue;
        }
        let vs = face.vertices().map(|v| v.fix().index());
        for &v in &vs {
            used[v] = true;
        }
        raw_tris.push(vs);
    }
    let mut map = vec![usize::MAX; used.len()];
    let mut nodes = Vec::new();
    for v in cdt.vertices() {
        let i = v.fix().index();
        if used[i] {
            map[i] = nodes.len();
            let p = v.position();
            nodes.push([p.x, p.y]);
        }
    }
    if map[0] != 0 || map[n_outer] != n_outer {
        return Err(Error::Mesh("input boundary vertices are missing from the mesh".into()));
    }
    let triangles: Vec<[usize; 3]> = raw_tris.iter().map(|t| t.map(|v| map[v])).collect();
    let (outer_loop, void_loop) = boundary_loops(&nodes, &triangles, n_outer)?;

    Ok(GrainMesh {
        nodes,
        triangles,
        outer_loop,
        void_loop,
        theta: 0.0,
        shape: *shape,
        params: *params,
    })
}

/// Finds the two boundary loops of an annular triangulation. Returns the
/// outer loop counter-clockwise starting at node 0, and the void loop
/// counter-clockwise about the centre starting at node `void_start`.
fn boundary_loops(nodes: &[Point], triangles: &[[usize; 3]], void_start: usize) -> Result<(Vec<usize>, Vec<usize>)> {
    // A directed edge of a counter-clockwise triangle is on the boundary when
    // its reverse belongs to no triangle; it then has the solid on its left.
    let mut directed: HashSet<(usize, usize)> = HashSet::with_capacity(3 * triangles.len());
    for t in triangles {
        for k in 0..3 {
            directed.insert((t[k], t[(k + 1) % 3]));
        }
    }
    let mut next: HashMap<usize, usize> = HashMap::new();
    for &(a, b) in &directed {
        if !directed.contains(&(b, a)) && next.insert(a, b).is_some() {
            return Err(Error::Mesh(format!(
                "node {a} starts two boundary edges: the domain is not a manifold"
            )));
        }
    }
    let follow = |start: usize| -> Result<Vec<usize>> {
        let mut lp = vec![start];
        let mut v = start;
        loop {
            v = *next
                .get(&v)
                .ok_or_else(|| Error::Mesh(format!("node {v} is not on a closed boundary loop")))?;
            if v == start {
                return Ok(lp);
            }
            lp.push(v);
            if lp.len() > next.len() {
                return Err(Error::Mesh("a boundary loop does not close".into()));
            }
        }
    };
    let outer = follow(0)?;
    let mut void = follow(void_start)?;
    if outer.len() + void.len() != next.len() {
        return Err(Error::Mesh(format!(
            "the mesh has more than two boundary loops ({} boundary edges, {} in the outer and void loops)",
            next.len(),
            outer.len() + void.len()
        )));
    }
    let area = |lp: &[usize]| polygon_area(&lp.iter().map(|&i| nodes[i]).collect::<Vec<_>>());
    if area(&outer) <= 0.0 || area(&void) >= 0.0 {
        return Err(Error::Mesh("boundary loops have the wrong orientation".into()));
    }
    // The void loop runs clockwise (solid on its left); store it
    // counter-clockwise about the centre, still starting at `void_start`.
    void[1..].reverse();
    Ok((outer, void))
}
