//! Verification of the grain FE model against closed-form results: patch
//! test, rigid-body modes, exact rotation, mass, the Lame cylinder with
//! convergence orders, and the Newmark integrator.

use metagrain::fem::model::Boundary;
use metagrain::fem::sparse::{self, SolveWorkspace};
use metagrain::fem::*;
use metagrain::geometry::*;
use metagrain::mesh::*;

fn mesh(n: u32, a: f64, size_m: f64) -> GrainMesh {
    GrainMesh::reference(
        &GrainShape::with_default_radius(Design::new(n, a).unwrap()),
        &MeshParams::with_size(size_m),
    )
    .unwrap()
}

fn material(plane: Plane) -> Material {
    Material {
        plane,
        ..Default::default()
    }
}

const ORDERS: [ElementOrder; 2] = [ElementOrder::Linear, ElementOrder::Quadratic];

#[test]
fn patch_test_reproduces_a_linear_field_to_round_off() {
    let m = mesh(3, 0.16, 1.0e-3);
    let field = |p: Point| [1e-4 + 2e-3 * p[0] - 1e-3 * p[1], -3e-5 + 5e-4 * p[0] + 1.5e-3 * p[1]];
    for order in ORDERS {
        for plane in [Plane::Strain, Plane::Stress] {
            let mat = material(plane);
            let model = GrainModel::new(&m, order, &mat).unwrap();
            let s = &model.space;
            let boundary: Vec<usize> = s.outer_loop.iter().chain(&s.void_loop).copied().collect();
            let dofs: Vec<usize> = boundary.iter().flat_map(|&i| [2 * i, 2 * i + 1]).collect();
            let values: Vec<f64> = boundary.iter().flat_map(|&i| field(s.nodes[i])).collect();
            let solver = StaticSolver::new(&model, &dofs).unwrap();
            let u = solver.solve(&vec![0.0; model.n_dofs()], &values, &mut solver.workspace());
            let mut worst: f64 = 0.0;
            for (i, p) in s.nodes.iter().enumerate() {
                let e = field(*p);
                worst = worst.max((u[2 * i] - e[0]).abs()).max((u[2 * i + 1] - e[1]).abs());
            }
            assert!(worst < 1e-12 * 1e-5, "{order:?} {plane:?}: nodal error {worst:e} m");
            // The strain is the field's constant strain everywhere.
            for e in (0..s.n_elements()).step_by(37) {
                let eps = model.strain(e, &u, [0.2, 0.3, 0.5]).unwrap();
                for (got, want) in eps.iter().zip([2e-3, 1.5e-3, -1e-3 + 5e-4]) {
                    assert!((got - want).abs() < 1e-10 * 2e-3, "{order:?} {plane:?}: strain {eps:?}");
                }
            }
        }
    }
}

#[test]
fn the_deformation_extremes_of_a_uniform_deformation_are_exact() {
    // u = H x with a constant displacement gradient H: at every quadrature
    // point the Jacobian ratio is det(I + H) and the largest principal
    // strain magnitude that of sym(H); a flip of one axis inverts every element.
    let m = mesh(3, 0.16, 1.0e-3);
    for order in ORDERS {
        let model = GrainModel::new(&m, order, &Material::default()).unwrap();
        let field = |h: [[f64; 2]; 2]| -> Vec<f64> {
            model
                .space
                .nodes
                .iter()
                .flat_map(|p| [h[0][0] * p[0] + h[0][1] * p[1], h[1][0] * p[0] + h[1][1] * p[1]])
                .collect()
        };
        let h = [[2e-2, -3e-2], [1e-2, -5e-3]];
        let (ratio, strain) = model.deformation_extremes(&field(h));
        let det = (1.0 + h[0][0]) * (1.0 + h[1][1]) - h[0][1] * h[1][0];
        let (exx, eyy, gxy) = (h[0][0], h[1][1], h[0][1] + h[1][0]);
        let r = (0.25 * (exx - eyy).powi(2) + 0.25 * gxy * gxy).sqrt();
        let principal = (0.5 * (exx + eyy)).abs() + r;
        assert!((ratio - det).abs() < 1e-12, "{order:?}: ratio {ratio} against {det}");
        assert!(
            (strain - principal).abs() < 1e-12,
            "{order:?}: strain {strain} against {principal}"
        );
        let (ratio, _) = model.deformation_extremes(&field([[-2.0, 0.0], [0.0, 0.0]]));
        assert!((ratio + 1.0).abs() < 1e-12, "{order:?}: inverted ratio {ratio}");
        let (ratio, strain) = model.deformation_extremes(&vec![0.0; model.n_dofs()]);
        assert_eq!((ratio, strain), (1.0, 0.0));
    }
}

fn rigid_modes(nodes: &[Point]) -> [Vec<f64>; 3] {
    let tx = nodes.iter().flat_map(|_| [1.0, 0.0]).collect();
    let ty = nodes.iter().flat_map(|_| [0.0, 1.0]).collect();
    let rz = nodes.iter().flat_map(|p| [-p[1], p[0]]).collect();
    [tx, ty, rz]
}

#[test]
fn a_free_grain_has_exactly_three_zero_energy_modes() {
    let m = mesh(2, 0.16, 2.5e-3);
    for order in ORDERS {
        let model = GrainModel::new(&m, order, &Material::default()).unwrap();
        let n = model.n_dofs();
        let k = model.stiffness();
        let dense = nalgebra::DMatrix::from_fn(n, n, |i, j| {
            let mut e = vec![0.0; n];
            e[j] = 1.0;
            let mut col = vec![0.0; n];
            sparse::matvec(k, &e, &mut col);
            col[i]
        });
        let mut ev: Vec<f64> = nalgebra::SymmetricEigen::new(dense)
            .eigenvalues
            .iter()
            .copied()
            .collect();
        ev.sort_by(f64::total_cmp);
        let max = ev[n - 1];
        assert!(
            ev[..3].iter().all(|l| l.abs() < 1e-10 * max),
            "{order:?}: {:?}",
            &ev[..5]
        );
        // The fourth (the softest deformation mode) is far above round-off.
        assert!(
            ev[3] > 1e-6 * max,
            "{order:?}: fourth eigenvalue {} vs max {max}",
            ev[3]
        );
        for r in rigid_modes(&model.space.nodes) {
            let mut kr = vec![0.0; n];
            sparse::matvec(k, &r, &mut kr);
            let norm = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
            assert!(norm(&kr) < 1e-12 * max * norm(&r), "{order:?}: |K r| = {:e}", norm(&kr));
        }
    }
}

#[test]
fn rotation_is_exact_and_energy_under_a_rotated_load_is_unchanged() {
    let reference = mesh(4, 0.22, 1.0e-3);
    let theta = 0.7;
    for order in ORDERS {
        let mat = Material::default();
        let m0 = GrainModel::new(&reference, order, &mat).unwrap();
        let m1 = GrainModel::new(&reference.rotated(theta), order, &mat).unwrap();
        let n = m0.n_dofs();
        // Q K Q^T against the matrix assembled on the rotated mesh, column by column.
        let kmax = m0.stiffness().val().iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let mut worst: f64 = 0.0;
        for j in (0..n).step_by(7) {
            let mut e = vec![0.0; n];
            e[j] = 1.0;
            let mut local = vec![0.0; n];
            to_local(theta, &e, &mut local);
            let mut k_local = vec![0.0; n];
            sparse::matvec(m0.stiffness(), &local, &mut k_local);
            let mut qkq = vec![0.0; n];
            to_global(theta, &k_local, &mut qkq);
            let mut direct = vec![0.0; n];
            sparse::matvec(m1.stiffness(), &e, &mut direct);
            for (a, b) in qkq.iter().zip(&direct) {
                worst = worst.max((a - b).abs());
            }
        }
        assert!(
            worst < 1e-10 * kmax,
            "{order:?}: |QKQ^T - K_theta| = {worst:e} (max |K| {kmax:e})"
        );
        // Energy of the Newmark solve under a load and under the rotated load.
        let f0: Vec<f64> = (0..n).map(|i| ((i * 7919) % 13) as f64 - 6.0).collect();
        let mut f1 = vec![0.0; n];
        to_global(theta, &f0, &mut f1);
        let energy = |model: &GrainModel, f: &[f64]| {
            let fac = model.newmark_factor(4e-5, Damping::default()).unwrap();
            let mut x = f.to_vec();
            fac.cholesky
                .solve_in_place(&mut x, &mut SolveWorkspace::new(&fac.cholesky, 1));
            f.iter().zip(&x).map(|(a, b)| a * b).sum::<f64>()
        };
        let (e0, e1) = (energy(&m0, &f0), energy(&m1, &f1));
        assert!((e0 - e1).abs() < 1e-11 * e0.abs(), "{order:?}: {e0:e} vs {e1:e}");
    }
}

#[test]
fn total_mass_is_density_times_area() {
    for (n, a) in [(0, 0.0), (42, 0.30)] {
        let m = mesh(n, a, 0.5e-3);
        for order in ORDERS {
            let mat = Material::default();
            let model = GrainModel::new(&m, order, &mat).unwrap();
            let ones_x: Vec<f64> = (0..model.n_dofs())
                .map(|i| if i % 2 == 0 { 1.0 } else { 0.0 })
                .collect();
            let total = sparse::bilinear(model.mass(), &ones_x, &ones_x);
            let expect = mat.density_kg_m3 * model.area_m2();
            assert!(
                (total - expect).abs() < 1e-13 * expect,
                "N={n} {order:?}: {total:e} vs {expect:e}"
            );
            if order == ElementOrder::Linear {
                assert!((model.area_m2() - m.area()).abs() < 1e-13 * m.area());
            } else {
                // Curved boundary edges: closer to the exact solid area than the polygon.
                let exact = m.shape.solid_area_exact();
                assert!(
                    (model.area_m2() - exact).abs() < 0.1 * (m.area() - exact).abs(),
                    "N={n}"
                );
            }
        }
    }
}

/// Lame's thick-walled cylinder, inner radius `a`, outer `b`, internal
/// pressure `pi`, external `po`: radial displacement and hoop stress.
struct Lame {
    a: f64,
    b: f64,
    pi: f64,
    po: f64,
    mat: Material,
}

impl Lame {
    fn constants(&self) -> (f64, f64) {
        let (a2, b2) = (self.a * self.a, self.b * self.b);
        (
            (self.pi * a2 - self.po * b2) / (b2 - a2),
            (self.pi - self.po) * a2 * b2 / (b2 - a2),
        )
    }
    fn ur(&self, r: f64) -> f64 {
        let (c1, c2) = self.constants();
        let (e, nu) = (self.mat.youngs_pa, self.mat.poisson);
        match self.mat.plane {
            Plane::Strain => (1.0 + nu) / e * ((1.0 - 2.0 * nu) * c1 * r + c2 / r),
            Plane::Stress => ((1.0 - nu) * c1 * r + (1.0 + nu) * c2 / r) / e,
        }
    }
    fn hoop(&self, r: f64) -> f64 {
        let (c1, c2) = self.constants();
        c1 + c2 / (r * r)
    }
}

/// Subtracts from the nodal field `u` its least-squares rigid motion
/// (translation and rotation about the origin).
fn remove_rigid_motion(nodes: &[Point], u: &mut [f64]) {
    let n = nodes.len() as f64;
    let (tx, ty) = (
        u.iter().step_by(2).sum::<f64>() / n,
        u.iter().skip(1).step_by(2).sum::<f64>() / n,
    );
    let (cx, cy) = (
        nodes.iter().map(|p| p[0]).sum::<f64>() / n,
        nodes.iter().map(|p| p[1]).sum::<f64>() / n,
    );
    let (mut num, mut den) = (0.0, 0.0);
    for (p, d) in nodes.iter().zip(u.chunks(2)) {
        let (x, y) = (p[0] - cx, p[1] - cy);
        num += x * (d[1] - ty) - y * (d[0] - tx);
        den += x * x + y * y;
    }
    let w = num / den;
    for (p, d) in nodes.iter().zip(u.chunks_mut(2)) {
        let (x, y) = (p[0] - cx, p[1] - cy);
        d[0] -= tx - w * y;
        d[1] -= ty + w * x;
    }
}

/// Relative L2 errors of the displacement (modulo the best-fitting rigid
/// motion) and of the stress of the FE solution of a Lame problem on the
/// donut at `size`, by quadrature over the elements.
fn lame_errors(size: f64, order: ElementOrder, plane: Plane) -> (f64, f64, usize) {
    use metagrain::fem::element;
    let m = mesh(0, 0.0, size);
    let mat = material(plane);
    let lame = Lame {
        a: 0.6 * DEFAULT_RADIUS_M,
        b: DEFAULT_RADIUS_M,
        pi: 20e3,
        po: 5e3,
        mat,
    };
    let model = GrainModel::new(&m, order, &mat).unwrap();
    let s = &model.space;
    let mut f = model.pressure_load(Boundary::Void, lame.pi);
    for (x, y) in f.iter_mut().zip(model.pressure_load(Boundary::Outer, lame.po)) {
        *x += y;
    }
    // Three constraints remove the rigid modes: the outer node at (R, 0)
    // (both components) and the void node at (0.6 R, 0) (u_y).
    let (o, v) = (s.outer_loop[0], s.void_loop[0]);
    assert!(s.nodes[o][1].abs() < 1e-18 && s.nodes[v][1].abs() < 1e-18);
    let solver = StaticSolver::new(&model, &[2 * o, 2 * o + 1, 2 * v + 1]).unwrap();
    let mut u = solver.solve(&f, &[lame.ur(s.nodes[o][0]), 0.0, 0.0], &mut solver.workspace());
    // The exact solution is defined up to a rigid motion: remove the one
    // that best fits the nodal error.
    let mut diff: Vec<f64> = Vec::with_capacity(u.len());
    for (i, p) in s.nodes.iter().enumerate() {
        let r = p[0].hypot(p[1]);
        diff.extend([u[2 * i] - lame.ur(r) * p[0] / r, u[2 * i + 1] - lame.ur(r) * p[1] / r]);
    }
    let before = diff.clone();
    remove_rigid_motion(&s.nodes, &mut diff);
    for (ui, (b, a)) in u.iter_mut().zip(before.iter().zip(&diff)) {
        *ui -= b - a;
    }
    let k = order.nodes_per_element();
    let (mut eu, mut nu, mut es, mut ns) = (0.0, 0.0, 0.0, 0.0);
    let rule = element::rule(order);
    for e in 0..s.n_elements() {
        let nodes = s.element(e);
        let x: Vec<Point> = nodes.iter().map(|&i| s.nodes[i]).collect();
        let ue: Vec<f64> = nodes.iter().flat_map(|&i| [u[2 * i], u[2 * i + 1]]).collect();
        for (l, w) in rule.points.iter().zip(rule.weights) {
            let (n, _, det) = element::gradients(order, &x, *l).unwrap();
            let jw = 0.5 * w * det;
            let p = element::map_point(order, &x, *l);
            let r = p[0].hypot(p[1]);
            let (c, sn) = (p[0] / r, p[1] / r);
            let uh = [0, 1].map(|d| (0..k).map(|a| n[a] * ue[2 * a + d]).sum::<f64>());
            let ur = lame.ur(r);
            eu += jw * ((uh[0] - ur * c).powi(2) + (uh[1] - ur * sn).powi(2));
            nu += jw * ur * ur;
            let sig = element::stress_from_strain(&mat, element::strain_at(order, &x, &ue, *l).unwrap());
            let (c1, c2) = lame.constants();
            let (srr, stt) = (c1 - c2 / (r * r), lame.hoop(r));
            let exact = [
                srr * c * c + stt * sn * sn,
                srr * sn * sn + stt * c * c,
                (srr - stt) * c * sn,
            ];
            es += jw * ((sig[0] - exact[0]).powi(2) + (sig[1] - exact[1]).powi(2) + 2.0 * (sig[2] - exact[2]).powi(2));
            ns += jw * (exact[0].powi(2) + exact[1].powi(2) + 2.0 * exact[2].powi(2));
        }
    }
    ((eu / nu).sqrt(), (es / ns).sqrt(), s.n_elements())
}

#[test]
fn lame_cylinder_converges_at_the_expected_rates() {
    // (order, plane, expected displacement order, expected stress order)
    for (order, plane, p_u, p_s) in [
        (ElementOrder::Linear, Plane::Strain, 2.0, 1.0),
        (ElementOrder::Linear, Plane::Stress, 2.0, 1.0),
        (ElementOrder::Quadratic, Plane::Strain, 3.0, 2.0),
    ] {
        let errs: Vec<(f64, f64, usize)> = [0.5e-3, 0.25e-3, 0.125e-3]
            .iter()
            .map(|&h| lame_errors(h, order, plane))
            .collect();
        // Orders against the actual element size h ~ n_elements^(-1/2): the
        // mesh grades from the fine void to the outer size, so halving the
        // size knob does not quite halve the typical element.
        let dh = (errs[2].2 as f64 / errs[0].2 as f64).ln() / 2.0;
        let ou = (errs[0].0 / errs[2].0).ln() / dh;
        let os = (errs[0].1 / errs[2].1).ln() / dh;
        println!("{order:?} {plane:?}: errors {errs:?}, orders u {ou:.2} stress {os:.2}");
        assert!(
            ou > p_u - 0.25,
            "{order:?} {plane:?}: displacement order {ou:.2} (errors {errs:?})"
        );
        assert!(
            os > p_s - 0.25,
            "{order:?} {plane:?}: stress order {os:.2} (errors {errs:?})"
        );
        // And the finest mesh is accurate in absolute terms.
        let (eu, es) = if order == ElementOrder::Linear {
            (6e-4, 0.04)
        } else {
            (2e-6, 5e-4)
        };
        assert!(
            errs[2].0 < eu && errs[2].1 < es,
            "{order:?} {plane:?}: finest errors {:?}",
            errs[2]
        );
    }
}

#[test]
fn the_rigid_mode_update_of_the_quasi_static_factor_is_exact() {
    // A = K + c0 M (I - P) + c M P has the inverse A0^-1 + (1/c - 1/c0) Phi
    // m^-1 Phi^T (A0 = K + c0 M): solve with the one factorisation and the
    // rank-3 update, then apply A by matrix products; the residual is
    // round-off, for c above and below c0 over the whole range the
    // proximal iteration uses (10 to 1e10 1/s^2), at the default c0 and
    // at 1e7, on an off-centre one-lobe grain (its rigid-mode mass matrix
    // has couplings) and the peanut.
    use metagrain::experiment::Mode;
    use metagrain::fem::condensed::{BoundaryCompliance, RigidModes};
    let Mode::QuasiStatic {
        regularisation_per_s2: default_c0,
        ..
    } = Mode::QUASI_STATIC
    else {
        unreachable!()
    };
    for ((n, a), c0) in [(1, 0.2), (2, 0.16)]
        .into_iter()
        .flat_map(|d| [(d, default_c0), (d, 1e7)])
    {
        let model = GrainModel::new(&mesh(n, a, 1.0e-3), ElementOrder::Quadratic, &Material::default()).unwrap();
        let factor = model
            .step_factor(Scheme::QuasiStatic {
                regularisation_per_s2: c0,
            })
            .unwrap();
        let dofs = model.outer_dofs();
        let rigid = RigidModes::new(&model, &dofs).unwrap();
        let nd = model.n_dofs();
        // K Phi = 0, against K of a uniform strain of the same size
        // (`(y, x)`, the rotation's symmetric partner).
        let shear: Vec<f64> = model.space.nodes.iter().flat_map(|p| [p[1], p[0]]).collect();
        let mut ks = vec![0.0; nd];
        sparse::matvec(model.stiffness(), &shear, &mut ks);
        let scale = ks.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        for k in 0..3 {
            let col: Vec<f64> = rigid.phi.iter().map(|p| p[k]).collect();
            let mut kp = vec![0.0; nd];
            sparse::matvec(model.stiffness(), &col, &mut kp);
            let worst = kp.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            assert!(worst < 1e-10 * scale, "K Phi_{k}: {worst} against {scale}");
        }
        // A load on a few boundary DOFs with a net force and moment.
        let mut f = vec![0.0; nd];
        for (j, &d) in dofs.iter().enumerate().step_by(17) {
            f[d] = 1.0 + 0.1 * j as f64;
        }
        let fb: Vec<f64> = dofs.iter().map(|&d| f[d]).collect();
        let s = BoundaryCompliance::new(&factor, dofs.clone());
        for c in [10.0, 1e3, 1e5, 1e8, 1e10] {
            let mut x = f.clone();
            let mut ws = SolveWorkspace::new(&factor.cholesky, 1);
            factor.cholesky.solve_in_place(&mut x, &mut ws);
            let alpha = 1.0 / c - 1.0 / c0;
            let q = rigid.boundary_coordinates(&fb);
            rigid.add_full(q.map(|v| alpha * v), &mut x);
            // A x = K x + c0 M x - (c0 - c) M Phi m^-1 Phi^T M x.
            let mut kx = vec![0.0; nd];
            sparse::matvec(model.stiffness(), &x, &mut kx);
            let mut mx = vec![0.0; nd];
            sparse::matvec(model.mass(), &x, &mut mx);
            let mut reg = mx.clone();
            rigid.regularisation_force(c0, c, &mut reg);
            let res: f64 = (0..nd).map(|i| (kx[i] + reg[i] - f[i]).abs()).fold(0.0, f64::max);
            // Against the terms' own size (at c = 10 the grain moves by
            // metres under its net force, and `K x` carries the round-off
            // of that); far above c0 the update cancels all but c0 / c of
            // the factor's rigid response, and its round-off grows by c / c0
            // (measured 2.4e-7 at c0 = 1e5, c = 1e10).
            let terms = (0..nd).map(|i| kx[i].abs() + c0 * mx[i].abs()).fold(0.0, f64::max);
            let tol = 1e-8 + 1e-11 * (c / c0);
            assert!(
                res < tol * terms,
                "c0 = {c0}, c = {c}: residual {res} N/m against terms of {terms} N/m"
            );
            // The condensed compliance with the same update gives the boundary of x.
            let mut y = vec![0.0; dofs.len()];
            s.apply_sparse_add(&fb, &mut y);
            rigid.add_boundary(alpha, &fb, &mut y);
            let err = dofs.iter().zip(&y).map(|(&d, v)| (x[d] - v).abs()).fold(0.0, f64::max);
            let size = y.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            assert!(err < tol * size, "c0 = {c0}, c = {c}: boundary {err} of {size}");
        }
    }
}
