//! Grain meshing: quality on every design of interest, area preservation and
//! its convergence, exact rotation, determinism, and the VTU output.

use metagrain::geometry::*;
use metagrain::mesh::*;

const LOBES: [u32; 15] = [2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 18, 26, 28, 42];
const AMPLITUDES: [f64; 5] = [0.02, 0.08, 0.16, 0.22, 0.30];

fn mesh(n: u32, a: f64, size_m: f64) -> GrainMesh {
    let shape = GrainShape::with_default_radius(Design::new(n, a).unwrap());
    GrainMesh::reference(&shape, &MeshParams::with_size(size_m)).unwrap()
}

#[test]
fn every_design_of_interest_meshes_with_min_angle_20_and_void_area_within_0_1_percent() {
    let mut designs = vec![(0, 0.0)];
    for n in LOBES {
        for a in AMPLITUDES {
            designs.push((n, a));
        }
    }
    for (n, a) in designs {
        let m = mesh(n, a, DEFAULT_SIZE_M);
        let q = m.quality();
        assert!(q.min_angle_deg >= 20.0, "N={n} A={a}: min angle {}", q.min_angle_deg);
        assert!(
            q.void_area_rel_error.abs() < 1e-3,
            "N={n} A={a}: void area error {}",
            q.void_area_rel_error
        );
        // Every triangle counter-clockwise; the triangles tile the annulus
        // between the two polygons exactly.
        assert!(
            (0..m.triangles.len()).all(|t| m.triangle_area(t) > 0.0),
            "N={n} A={a}: a triangle is not CCW"
        );
        let outer = polygon_area(&m.outer_polygon());
        let void = polygon_area(&m.void_polygon());
        assert!(
            ((outer - void) - m.area()).abs() < 1e-9 * m.area(),
            "N={n} A={a}: triangles do not tile the annulus"
        );
        // Outer boundary nodes lie on the circle of radius R or on its chords.
        let r = DEFAULT_RADIUS_M;
        for &i in &m.outer_loop {
            let d = m.nodes[i][0].hypot(m.nodes[i][1]);
            assert!(
                d <= r * (1.0 + 1e-12) && d > r * (1.0 - 2e-3),
                "N={n} A={a}: outer node at radius {d}"
            );
        }
    }
}

#[test]
fn quality_at_the_extremes_and_the_donut() {
    for (n, a, max_nodes) in [(42, 0.30, 25_000), (2, 0.02, 2_000), (0, 0.0, 1_500)] {
        let q = mesh(n, a, DEFAULT_SIZE_M).quality();
        assert!(q.min_angle_deg >= 20.0 && q.min_angle_deg <= 35.0, "N={n} A={a}: {q:?}");
        assert!(q.max_radius_ratio < 3.0, "N={n} A={a}: {q:?}");
        assert!(q.void_area_rel_error.abs() < 1e-3, "N={n} A={a}: {q:?}");
        assert!(q.nodes < max_nodes, "N={n} A={a}: {} nodes", q.nodes);
        assert!(q.max_edge_m < 1.5 * DEFAULT_SIZE_M, "N={n} A={a}: {q:?}");
    }
    // The extreme design resolves its 0.2 mm spokes: the void is meshed at
    // least 3 segments per lobe width.
    let m = mesh(42, 0.30, DEFAULT_SIZE_M);
    let g = m.shape;
    let lobe_width = std::f64::consts::PI * g.r0_m() / 42.0;
    let poly = m.void_polygon();
    let longest = (0..poly.len())
        .map(|i| {
            let (a, b) = (poly[i], poly[(i + 1) % poly.len()]);
            (b[0] - a[0]).hypot(b[1] - a[1])
        })
        .fold(0.0, f64::max);
    assert!(
        longest <= lobe_width / 3.0 * (1.0 + 1e-9),
        "longest void segment {longest}"
    );
}

#[test]
fn meshed_areas_converge_under_refinement() {
    for (n, a) in [(0, 0.0), (2, 0.16), (42, 0.30)] {
        let errs: Vec<(f64, f64)> = [1.0, 0.5, 0.25]
            .iter()
            .map(|s| {
                let m = mesh(n, a, 0.5e-3 * s);
                let q = m.quality();
                let r = DEFAULT_RADIUS_M;
                let outer = polygon_area(&m.outer_polygon()) / (std::f64::consts::PI * r * r) - 1.0;
                (q.void_area_rel_error.abs(), outer.abs())
            })
            .collect();
        // Void: the chordal tolerance shrinks with size^2: second order.
        for w in errs.windows(2) {
            assert!(w[0].0 / w[1].0 > 2.8, "N={n} A={a}: void errors {errs:?}");
        }
        // Outer polygon: its vertex count also depends on where the
        // refinement split it: decreasing, and at least first order over the
        // two halvings.
        assert!(
            errs[1].1 < errs[0].1 && errs[2].1 < errs[1].1,
            "N={n} A={a}: outer polygon errors {errs:?}"
        );
        assert!(
            errs[0].1 / errs[2].1 > 4.0,
            "N={n} A={a}: outer polygon errors {errs:?}"
        );
    }
}

#[test]
fn a_rotated_mesh_is_the_reference_mesh_rotated_node_by_node() {
    let reference = mesh(5, 0.22, DEFAULT_SIZE_M);
    let theta = 37f64.to_radians();
    let rotated = reference.rotated(theta);
    assert_eq!(rotated.triangles, reference.triangles);
    assert_eq!(rotated.outer_loop, reference.outer_loop);
    assert_eq!(rotated.void_loop, reference.void_loop);
    let (s, c) = theta.sin_cos();
    for (p, q) in reference.nodes.iter().zip(&rotated.nodes) {
        let expect = [c * p[0] - s * p[1], s * p[0] + c * p[1]];
        assert!((q[0] - expect[0]).abs() < 1e-18 && (q[1] - expect[1]).abs() < 1e-18);
    }
    // The rotated void vertices lie on the void curve of orientation theta:
    // the reference void polygon's vertices come right after the outer circle.
    let shape = reference.shape;
    let (phis, _) = shape
        .void_polygon(0.0, &reference.params.void_tolerance(&shape))
        .unwrap();
    let n_outer = reference.params.outer_segments(shape.radius_m);
    for (k, phi) in phis.iter().enumerate() {
        let p = rotated.nodes[n_outer + k];
        let expect = shape.void_point(phi + theta, theta);
        assert!((p[0] - expect[0]).hypot(p[1] - expect[1]) < 1e-15, "void vertex {k}");
    }
    // Quality is invariant under rotation.
    let (qa, qb) = (reference.quality(), rotated.quality());
    assert!((qa.min_angle_deg - qb.min_angle_deg).abs() < 1e-9);
    assert!((qa.void_area_m2 - qb.void_area_m2).abs() < 1e-18);
}

#[test]
fn meshing_is_deterministic() {
    for (n, a) in [(2, 0.16), (42, 0.30)] {
        assert_eq!(mesh(n, a, DEFAULT_SIZE_M), mesh(n, a, DEFAULT_SIZE_M), "N={n} A={a}");
    }
    // A fingerprint of the peanut's default mesh, kept so that a change of
    // the mesher (or of spade) that changes meshes is noticed: every result
    // in a campaign store depends on it.
    let m = mesh(2, 0.16, DEFAULT_SIZE_M);
    let moment: f64 = m.nodes.iter().map(|p| p[0] * p[0] + 2.0 * p[1] * p[1]).sum();
    assert_eq!(
        (m.nodes.len(), m.triangles.len(), m.outer_loop.len(), m.void_loop.len()),
        PEANUT_COUNTS
    );
    assert!(
        (moment - PEANUT_MOMENT).abs() < 1e-12 * PEANUT_MOMENT,
        "moment {moment:e}"
    );
}

const PEANUT_COUNTS: (usize, usize, usize, usize) = (1281, 2106, 252, 204);
const PEANUT_MOMENT: f64 = 3.2092698898996255e-2;

#[test]
fn invalid_mesh_parameters_are_rejected() {
    let shape = GrainShape::with_default_radius(Design::DONUT);
    let e = GrainMesh::reference(&shape, &MeshParams::with_size(0.0))
        .unwrap_err()
        .to_string();
    assert!(
        e.starts_with("invalid mesh size = 0 mm: a length > 0 and at most R/2 = 2.5 mm"),
        "{e}"
    );
    let e = GrainMesh::reference(&shape, &MeshParams::with_size(3e-3))
        .unwrap_err()
        .to_string();
    assert!(e.contains("invalid mesh size = 3 mm"), "{e}");
    let e = GrainMesh::reference(&shape, &MeshParams::with_size(f64::NAN))
        .unwrap_err()
        .to_string();
    assert!(e.contains("invalid mesh size"), "{e}");
}

#[test]
fn vtu_parses_back_with_the_right_counts() {
    use quick_xml::events::Event;
    let m = mesh(3, 0.16, DEFAULT_SIZE_M);
    let xml = m.to_vtu();
    let mut reader = quick_xml::Reader::from_str(&xml);
    let (mut n_points, mut n_cells) = (None, None);
    let mut current: Option<String> = None;
    let mut arrays: std::collections::HashMap<String, Vec<f64>> = Default::default();
    loop {
        match reader.read_event().unwrap() {
            Event::Start(e) => {
                let attr = |k: &str| {
                    e.attributes()
                        .flatten()
                        .find(|a| a.key.as_ref() == k.as_bytes())
                        .map(|a| String::from_utf8(a.value.to_vec()).unwrap())
                };
                match e.name().as_ref() {
                    b"Piece" => {
                        n_points = attr("NumberOfPoints").map(|v| v.parse::<usize>().unwrap());
                        n_cells = attr("NumberOfCells").map(|v| v.parse::<usize>().unwrap());
                    }
                    b"DataArray" => current = Some(attr("Name").unwrap_or_else(|| "Points".into())),
                    _ => {}
                }
            }
            Event::Text(t) => {
                if let Some(name) = &current {
                    let text = String::from_utf8(t.to_vec()).unwrap();
                    arrays
                        .entry(name.clone())
                        .or_default()
                        .extend(text.split_whitespace().map(|v| v.parse::<f64>().unwrap()));
                }
            }
            Event::End(e) if e.name().as_ref() == b"DataArray" => current = None,
            Event::Eof => break,
            _ => {}
        }
    }
    assert_eq!(n_points, Some(m.nodes.len()));
    assert_eq!(n_cells, Some(m.triangles.len()));
    assert_eq!(arrays["Points"].len(), 3 * m.nodes.len());
    assert_eq!(arrays["connectivity"].len(), 3 * m.triangles.len());
    assert_eq!(arrays["offsets"].last().copied(), Some(3.0 * m.triangles.len() as f64));
    assert!(arrays["types"].iter().all(|&t| t == 5.0));
    assert_eq!(
        arrays["boundary"].iter().filter(|&&b| b == 1.0).count(),
        m.outer_loop.len()
    );
    let area: f64 = arrays["area_m2"].iter().sum();
    assert!((area - m.area()).abs() < 1e-9 * m.area());
    // Coordinates round-trip to the printed precision.
    assert!((arrays["Points"][3] - m.nodes[1][0]).abs() < 1e-15);
}
