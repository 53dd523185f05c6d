//! Geometry: designs, their validity, the void area, the lattice and the
//! orientation generator (PROTOCOL.md sections 1, 2 and 6).

use std::f64::consts::PI;

use metagrain::geometry::*;
use metagrain::Error;

/// The lobe numbers and amplitudes of interest (PROTOCOL.md section 1).
pub const LOBES: [u32; 15] = [2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 18, 26, 28, 42];
pub const AMPLITUDES: [f64; 5] = [0.02, 0.08, 0.16, 0.22, 0.30];

fn designs_of_interest() -> Vec<Design> {
    let mut v = vec![Design::DONUT];
    for n in LOBES {
        for a in AMPLITUDES {
            v.push(Design::new(n, a).unwrap());
        }
    }
    v
}

#[test]
fn exact_void_area_is_preserved_for_every_design_of_interest() {
    for d in designs_of_interest() {
        let g = GrainShape::with_default_radius(d);
        let rel = (g.void_area_exact() - g.void_area_target()) / g.void_area_target();
        assert!(rel.abs() < 1e-14, "{}: exact area rel. error {rel:e}", d.label());
        // The closed form is the integral: check it by quadrature too
        // (trapezoidal rule is spectrally accurate for periodic integrands).
        let n = 20_000;
        let quad: f64 = (0..n)
            .map(|k| {
                let r = g.void_radius(2.0 * PI * k as f64 / n as f64, 0.3);
                0.5 * r * r * 2.0 * PI / n as f64
            })
            .sum();
        assert!(
            ((quad - g.void_area_target()) / g.void_area_target()).abs() < 1e-12,
            "{}",
            d.label()
        );
    }
}

#[test]
fn void_polygon_area_converges_at_second_order() {
    for d in [
        Design::DONUT,
        Design::peanut(),
        Design::new(42, 0.30).unwrap(),
        Design::new(2, 0.02).unwrap(),
    ] {
        let g = GrainShape::with_default_radius(d);
        let mut errs = Vec::new();
        for k in 0..4 {
            let s = 2f64.powi(-k);
            let tol = CurveTolerance {
                max_segment_m: 0.5e-3 * s,
                chord_tol_m: 4e-6 * s * s,
                max_turn_rad: 0.35,
            };
            let (_, pts) = g.void_polygon(0.0, &tol).unwrap();
            errs.push(((polygon_area(&pts) - g.void_area_target()) / g.void_area_target()).abs());
        }
        for w in errs.windows(2) {
            let order = (w[0] / w[1]).log2();
            assert!(
                order > 1.5,
                "{}: area errors {errs:?}, observed order {order}",
                d.label()
            );
        }
        assert!(errs[3] < 2e-4, "{}: {errs:?}", d.label());
    }
}

#[test]
fn void_polygon_vertices_lie_on_the_curve_and_include_every_tip() {
    let g = GrainShape::with_default_radius(Design::new(42, 0.30).unwrap());
    let theta = 0.123;
    let tol = CurveTolerance {
        max_segment_m: 1e-4,
        chord_tol_m: 1e-6,
        max_turn_rad: 0.35,
    };
    let (phis, pts) = g.void_polygon(theta, &tol).unwrap();
    for (phi, p) in phis.iter().zip(&pts) {
        let r = p[0].hypot(p[1]);
        assert!((r - g.void_radius(*phi, theta)).abs() < 1e-15);
    }
    // Every tip and valley phi = theta + k pi / N is a vertex.
    for k in 0..84 {
        let phi = theta + k as f64 * PI / 42.0;
        assert!(phis.iter().any(|p| (p - phi).abs() < 1e-12), "tip {k} missing");
    }
    // Chords never exceed the bound; radii reach r0 +- A.
    for i in 0..pts.len() {
        let (a, b) = (pts[i], pts[(i + 1) % pts.len()]);
        assert!((b[0] - a[0]).hypot(b[1] - a[1]) <= 1e-4 * (1.0 + 1e-12));
    }
    let rmax = pts.iter().map(|p| p[0].hypot(p[1])).fold(0.0, f64::max);
    assert!((rmax - (g.r0_m() + g.amplitude_m())).abs() < 1e-15);
}

fn message(e: Error) -> String {
    e.to_string()
}

#[test]
fn invalid_designs_are_rejected_with_the_parameter_named() {
    let cases: [(u32, f64, &str); 7] = [
        (
            0,
            0.1,
            "invalid design (N_lobe, A) = (0, 0.1): N_lobe = 0 together with A = 0",
        ),
        (
            3,
            0.0,
            "invalid design (N_lobe, A) = (3, 0): N_lobe = 0 together with A = 0",
        ),
        (
            2,
            -0.1,
            "invalid amplitude A = -0.1: a finite number >= 0, in units of R",
        ),
        (2, f64::NAN, "invalid amplitude A = NaN"),
        (2, f64::INFINITY, "invalid amplitude A = inf"),
        (
            4,
            0.49,
            "invalid amplitude A = 0.49: A < 0.489898 (for larger A, r0 - A <= 0 and the void crosses itself)",
        ),
        (300, 0.1, "invalid lobes N_lobe = 300: an integer from 0 to 256"),
    ];
    for (n, a, expected) in cases {
        let msg = message(Design::new(n, a).unwrap_err());
        assert!(msg.starts_with(expected), "({n}, {a}): got {msg:?}");
    }
    // Just inside the limit is accepted; the limit itself is not.
    assert!(Design::new(4, Design::max_amplitude_r() - 1e-9).is_ok());
    assert!(Design::new(4, Design::max_amplitude_r()).is_err());
    assert!(message(GrainShape::new(Design::DONUT, 0.0).unwrap_err()).contains("radius R"));
}

#[test]
fn the_39_grain_cell_is_a_touching_non_overlapping_hexagonal_packing() {
    let r = DEFAULT_RADIUS_M;
    let cell = CellLayout::named(39, r).unwrap();
    assert_eq!((cell.columns, cell.rows), (6, 7));
    let c = cell.grain_centres();
    assert_eq!(c.len(), 39);
    assert_eq!(cell.n_grains(), 39);
    let d = |a: Point, b: Point| (a[0] - b[0]).hypot(a[1] - b[1]);
    let mut touching = 0;
    for i in 0..c.len() {
        for j in i + 1..c.len() {
            let dist = d(c[i], c[j]);
            assert!(dist >= 2.0 * r * (1.0 - 1e-12), "grains {i} and {j} overlap");
            if (dist - 2.0 * r).abs() < 1e-12 * r {
                touching += 1;
            }
        }
    }
    // Hexagonal packing of 6x7: in-row bonds, 4 even rows of 6 grains (5
    // bonds each) and 3 odd rows of 5 (4 each); each of the 15 odd-row grains
    // touches 2 grains below and 2 above.
    assert_eq!(touching, 4 * 5 + 3 * 4 + 15 * 4);
    // Every grain stays inside the walls and touches them in even rows.
    let [x0, x1] = cell.walls_x();
    assert_eq!(x1, 60e-3);
    for (p, row) in c.iter().zip(cell.grain_rows()) {
        assert!(p[0] - r >= x0 - 1e-15 && p[0] + r <= x1 + 1e-15);
        assert!((p[1] - row as f64 * 3f64.sqrt() * r).abs() < 1e-15);
    }
    // Platen disks touch the bottom and top rows.
    for (platen, row) in [(cell.bottom_platen(), 0usize), (cell.top_platen(), 6)] {
        assert_eq!(platen.len(), 7);
        for g in c
            .iter()
            .enumerate()
            .filter(|(i, _)| cell.grain_rows()[*i] == row)
            .map(|(_, p)| *p)
        {
            let nearest = platen.iter().map(|k| d(k.centre, g)).fold(f64::INFINITY, f64::min);
            assert!(
                (nearest - 2.0 * r).abs() < 1e-12 * r,
                "grain at {g:?}: nearest disk at {nearest}"
            );
        }
    }
    assert!((cell.height_m() - 8.0 * 3f64.sqrt() * r).abs() < 1e-15);
}

#[test]
fn named_sizes_and_counts() {
    for (n, c, r) in NAMED_SIZES {
        let cell = CellLayout::named(n, 1.0).unwrap();
        assert_eq!(
            (cell.columns, cell.rows, cell.n_grains(), cell.grain_centres().len()),
            (c, r, n, n)
        );
    }
    let any = CellLayout::new(3, 5, 1.0).unwrap();
    assert_eq!(any.n_grains(), 3 * 3 + 2 * 2);
    assert!(CellLayout::new(3, 4, 1.0)
        .unwrap_err()
        .to_string()
        .contains("invalid rows = 4: an odd integer"));
    assert!(CellLayout::new(0, 1, 1.0)
        .unwrap_err()
        .to_string()
        .contains("invalid columns = 0"));
    assert!(CellLayout::named(7, 1.0)
        .unwrap_err()
        .to_string()
        .contains("1, 5, 39, 137"));
}

#[test]
fn random_orientations_are_portable_and_in_range() {
    let d = Design::new(4, 0.16).unwrap();
    let o = Orientations::new(OrientationProtocol::Random { seed: 42 }, &d, 39);
    assert_eq!(o.0.len(), 39);
    assert!(o.0.iter().all(|&t| (0.0..PI / 2.0).contains(&t)));
    // Golden values: the documented generator (ChaCha8 keyed by the seed in
    // little-endian, 53-bit mantissa) must give exactly these on every machine.
    let golden_deg = [GOLDEN_SEED42_N4[0], GOLDEN_SEED42_N4[1], GOLDEN_SEED42_N4[2]];
    for (k, g) in golden_deg.iter().enumerate() {
        assert_eq!(o.degrees()[k], *g, "orientation {k}");
    }
    // The same seed again gives the same; another seed does not.
    assert_eq!(o, Orientations::new(OrientationProtocol::Random { seed: 42 }, &d, 39));
    assert_ne!(o, Orientations::new(OrientationProtocol::Random { seed: 43 }, &d, 39));
    // The donut draws in [0, 360).
    let od = Orientations::new(OrientationProtocol::Random { seed: 1 }, &Design::DONUT, 1000);
    assert!(od.0.iter().all(|&t| (0.0..2.0 * PI).contains(&t)));
    assert!(od.0.iter().any(|&t| t > 1.9 * PI) && od.0.iter().any(|&t| t < 0.1 * PI));
    let mean = od.0.iter().sum::<f64>() / 1000.0;
    assert!((mean - PI).abs() < 0.1 * PI, "mean {mean}");
    // Uniform: all the same.
    let u = Orientations::new(OrientationProtocol::Uniform { theta_deg: 12.0 }, &d, 5);
    assert!(u.0.iter().all(|&t| t == 12f64.to_radians()));
}

/// From tests/reference/chacha8_orientations.py, an independent Python
/// implementation of the documented generator.
const GOLDEN_SEED42_N4: [f64; 3] = [31.34290216932687, 25.712871413666583, 44.41252178174981];

#[test]
fn uniform_angles_are_reduced_to_one_symmetry_period_onto_the_same_grain() {
    let r_m = 5e-3;
    for d in designs_of_interest() {
        let shape = GrainShape::new(d, r_m).unwrap();
        let period = d.symmetry_period().to_degrees();
        for k in -3..33 {
            let theta = 12.0 * k as f64 + 0.25 * (k % 3) as f64;
            let r = d.reduced_angle_deg(theta);
            assert!((0.0..period).contains(&r), "{}: {theta} -> {r}", d.label());
            // The same shape: the void at theta and at the reduced angle.
            for i in 0..97 {
                let phi = 2.0 * PI * i as f64 / 97.0;
                let (a, b) = (
                    shape.void_radius(phi, theta.to_radians()),
                    shape.void_radius(phi, r.to_radians()),
                );
                assert!(
                    (a - b).abs() < 1e-12 * r_m,
                    "{}: theta {theta} -> {r}, phi {phi}: {a} {b}",
                    d.label()
                );
            }
            // Canonical: reducing again changes nothing; within a period nothing changes.
            assert_eq!(d.reduced_angle_deg(r).to_bits(), r.to_bits(), "{}: {theta}", d.label());
            if (0.0..period).contains(&theta) {
                assert_eq!(r.to_bits(), theta.to_bits());
            }
        }
    }
    // Whole degrees reduce exactly, also where 360 / N_lobe is not a double.
    let n26 = Design::new(26, 0.16).unwrap();
    assert_eq!(
        (n26.reduced_angle_deg(180.0), n26.reduced_angle_deg(192.0)),
        (0.0, 12.0)
    );
    let n4 = Design::new(4, 0.16).unwrap();
    assert_eq!((n4.reduced_angle_deg(96.0), n4.reduced_angle_deg(-30.0)), (6.0, 60.0));
    assert_eq!(Design::DONUT.reduced_angle_deg(372.0), 12.0);
    // A uniform protocol places its grains at the reduced angle.
    let u = Orientations::new(OrientationProtocol::Uniform { theta_deg: 276.0 }, &n4, 5);
    assert!(u.0.iter().all(|&t| t == 6f64.to_radians()));
    assert_eq!(
        OrientationProtocol::Uniform { theta_deg: 276.0 }.reduced(&n4),
        OrientationProtocol::Uniform { theta_deg: 6.0 }
    );
}
