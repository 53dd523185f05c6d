//! The annulus mesher: a constrained Delaunay triangulation of the outer
//! circle and the void polygon (spade), refined by Ruppert/Chew refinement
//! with an angle limit and an area bound. The fine void segments drive the
//! refinement near the void; the area bound sets the bulk size, so the mesh
//! grades from the void to the outer size by itself. Nodes that the
//! refinement adds on a boundary segment are then moved onto the exact curve
//! (by at most the segment's sagitta), so every boundary node lies on the
//! exact outer circle or void curve and carries its curve parameter.

use std::collections::{HashMap, HashSet};
use std::f64::consts::PI;

use spade::{AngleLimit, ConstrainedDelaunayTriangulation, Point2, RefinementParameters, Triangulation};

use super::{GrainMesh, MeshParams};
use crate::error::{Error, Result};
use crate::geometry::{polygon_area, GrainShape, Point};

/// Upper bound on the points the refinement may add.
const MAX_STEINER_POINTS: usize = 5_000_000;

pub(super) fn mesh_annulus(shape: &GrainShape, params: &MeshParams) -> Result<GrainMesh> {
    let r = shape.radius_m;
    let n_outer = params.outer_segments(r);
    let (void_phis, void_pts) = shape.void_polygon(0.0, &params.void_tolerance(shape))?;

    let mut vertices: Vec<Point2<f64>> = Vec::with_capacity(n_outer + void_pts.len());
    let mut edges: Vec<[usize; 2]> = Vec::with_capacity(n_outer + void_pts.len());
    for k in 0..n_outer {
        let a = 2.0 * PI * k as f64 / n_outer as f64;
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
    let mut nodes: Vec<Point> = Vec::new();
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

    // Move the points that the refinement added on boundary chords onto the
    // exact curves, and record every boundary node's curve parameter.
    let outer_angles: Vec<f64> = (0..n_outer).map(|k| 2.0 * PI * k as f64 / n_outer as f64).collect();
    let outer_phi = project_loop(&mut nodes, &outer_loop, 0, &outer_angles, |x, _, _| {
        let phi = x[1].atan2(x[0]);
        (phi, [r * phi.cos(), r * phi.sin()])
    })?;
    let void_phi = project_loop(&mut nodes, &void_loop, n_outer, &void_phis, |x, a, b| {
        let phi = orthogonal_projection(shape, x, a, b);
        (phi, shape.void_point(phi, 0.0))
    })?;
    let mesh = GrainMesh {
        nodes,
        triangles,
        outer_loop,
        void_loop,
        outer_phi,
        void_phi,
        theta: 0.0,
        shape: *shape,
        params: *params,
    };
    if let Some(t) = (0..mesh.triangles.len()).find(|&t| mesh.triangle_area(t) <= 0.0) {
        return Err(Error::Mesh(format!(
            "{}: triangle {t} inverted when its boundary nodes were moved onto the curve",
            shape.design.label()
        )));
    }
    Ok(mesh)
}

/// Walks a boundary loop whose original (input) vertices are the nodes
/// `first..first + params.len()`, in loop order, with curve parameters
/// `params`; every node between two original vertices lies on their chord.
/// `place(x, phi_a, phi_b)` returns the parameter in `[phi_a, phi_b]` of the
/// curve point nearest `x` and that point. Moves those nodes onto the curve
/// and returns the parameter of every node of the loop (increasing).
fn project_loop(
    nodes: &mut [Point],
    lp: &[usize],
    first: usize,
    params: &[f64],
    place: impl Fn(Point, f64, f64) -> (f64, Point),
) -> Result<Vec<f64>> {
    let n = params.len();
    let original = |i: usize| (first..first + n).contains(&i).then(|| i - first);
    if original(lp[0]) != Some(0) {
        return Err(Error::Mesh(
            "a boundary loop does not start at its first input vertex".into(),
        ));
    }
    let mut out = Vec::with_capacity(lp.len());
    let mut k = 0; // index of the last original vertex passed
    for &node in lp {
        if let Some(j) = original(node) {
            if j != k && j != k + 1 {
                return Err(Error::Mesh(
                    "boundary loop visits its input vertices out of order".into(),
                ));
            }
            k = j;
            out.push(params[j]);
        } else {
            let a = params[k];
            let b = if k + 1 < n { params[k + 1] } else { params[0] + 2.0 * PI };
            let (mut phi, p) = place(nodes[node], a, b);
            // atan2 wraps: bring the parameter into [a, b].
            while phi < a - PI {
                phi += 2.0 * PI;
            }
            out.push(phi.clamp(a, b));
            nodes[node] = p;
        }
    }
    Ok(out)
}

/// The parameter in `[a, b]` of the void-curve point nearest `x` (Newton on
/// `(c(phi) - x) . c'(phi) = 0` from the chord's linear interpolation).
fn orthogonal_projection(shape: &GrainShape, x: Point, a: f64, b: f64) -> f64 {
    let (pa, pb) = (shape.void_point(a, 0.0), shape.void_point(b, 0.0));
    let d = [pb[0] - pa[0], pb[1] - pa[1]];
    let t = ((x[0] - pa[0]) * d[0] + (x[1] - pa[1]) * d[1]) / (d[0] * d[0] + d[1] * d[1]);
    let mut phi = a + t.clamp(0.0, 1.0) * (b - a);
    let n = shape.design.lobes() as f64;
    for _ in 0..8 {
        let c = shape.void_point(phi, 0.0);
        let c1 = shape.void_tangent(phi, 0.0);
        let (r, dr) = (shape.void_radius(phi, 0.0), shape.void_radius_derivative(phi, 0.0));
        let ddr = -shape.amplitude_m() * n * n * (n * phi).cos();
        let (s, co) = phi.sin_cos();
        // c'' = (r'' - r) e_r + 2 r' e_phi
        let c2 = [(ddr - r) * co - 2.0 * dr * s, (ddr - r) * s + 2.0 * dr * co];
        let e = [c[0] - x[0], c[1] - x[1]];
        let g = e[0] * c1[0] + e[1] * c1[1];
        let dg = c1[0] * c1[0] + c1[1] * c1[1] + e[0] * c2[0] + e[1] * c2[1];
        if dg <= 0.0 {
            break;
        }
        let next = (phi - g / dg).clamp(a, b);
        if (next - phi).abs() < 1e-15 {
            phi = next;
            break;
        }
        phi = next;
    }
    phi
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
