//! The co-rotational frames against a geometrically exact reference.
//!
//! A free grain without damping, spinning and vibrating, integrated three
//! ways from the same state with the same mesh, mass matrix and Newmark
//! rule: by a total-Lagrangian Saint-Venant-Kirchhoff model written here
//! (exact kinematics: the strain is Green's, the stress the second
//! Piola-Kirchhoff, both frame-invariant), by the linear model in a fixed
//! frame (the protocol's), and by the linear model with its frame turned
//! as it spins (`StepSolver::turn_frames`). At small strain the
//! co-rotational model must follow the exact one, and the fixed frame must
//! not: its rotation is the linear field, whose outline stretches by
//! `theta^2 R / 2`.

use faer::sparse::Triplet;
use metagrain::experiment::{DesignData, Grain, Mode, Scene, SimulationParams, StepSolver};
use metagrain::fem::sparse::{self, Cholesky, SolveWorkspace};
use metagrain::fem::{Damping, GrainModel, GrainStepper, NewmarkState};
use metagrain::geometry::Design;

/// An external force at a displacement and its stiffness (triplets to sum).
type External<'a> = &'a dyn Fn(&[f64]) -> (Vec<f64>, Vec<Triplet<usize, usize, f64>>);

/// No external force.
fn free(u: &[f64]) -> (Vec<f64>, Vec<Triplet<usize, usize, f64>>) {
    (vec![0.0; u.len()], Vec::new())
}

/// Total-Lagrangian Saint-Venant-Kirchhoff elasticity on the model's
/// linear triangles, with the model's material (`S = D E` in Voigt form).
struct Exact {
    /// Per element: its nodes, the shape functions' reference gradients, its area.
    elements: Vec<([usize; 3], [[f64; 2]; 3], f64)>,
    d: [[f64; 3]; 3],
    /// Kelvin-Voigt damping (s): the linear model's stiffness-proportional `beta`.
    beta: f64,
}

impl Exact {
    fn new(model: &GrainModel) -> Self {
        let x = &model.space.nodes;
        let elements = (model.space.elements.chunks_exact(3))
            .map(|e| {
                let [a, b, c] = [e[0], e[1], e[2]];
                let two_area = (x[b][0] - x[a][0]) * (x[c][1] - x[a][1]) - (x[c][0] - x[a][0]) * (x[b][1] - x[a][1]);
                let g = |j: usize, k: usize| [(x[j][1] - x[k][1]) / two_area, (x[k][0] - x[j][0]) / two_area];
                ([a, b, c], [g(b, c), g(c, a), g(a, b)], 0.5 * two_area)
            })
            .collect();
        Exact {
            elements,
            d: model.material.d_matrix(),
            beta: 0.0,
        }
    }

    /// The internal force and its tangent (both triangles, as triplets to
    /// sum) at displacement `u`; with `rate = (v, dv/du, beta)` also the
    /// Kelvin-Voigt damping of the Green strain rate, `S_v = beta D dE/dt`
    /// (frame-invariant; about the undeformed state the linear model's
    /// `beta K v`), and its tangent but for the variation of `B` with `u`.
    fn force_and_tangent(
        &self,
        u: &[f64],
        rate: Option<(&[f64], f64, f64)>,
    ) -> (Vec<f64>, Vec<Triplet<usize, usize, f64>>) {
        let n = u.len();
        let (mut f, mut k) = (vec![0.0; n], Vec::with_capacity(36 * self.elements.len()));
        let d = &self.d;
        for (nodes, g, area) in &self.elements {
            // F = I + sum_i u_i (x) g_i.
            let mut ff = [[1.0, 0.0], [0.0, 1.0]];
            for (i, &node) in nodes.iter().enumerate() {
                for a in 0..2 {
                    for j in 0..2 {
                        ff[a][j] += u[2 * node + a] * g[i][j];
                    }
                }
            }
            let c = |i: usize, j: usize| ff[0][i] * ff[0][j] + ff[1][i] * ff[1][j];
            let e = [0.5 * (c(0, 0) - 1.0), 0.5 * (c(1, 1) - 1.0), c(0, 1)];
            // B: the Voigt variation of E under a unit variation of u_(i, a).
            let b = |i: usize, a: usize| {
                [
                    ff[a][0] * g[i][0],
                    ff[a][1] * g[i][1],
                    ff[a][0] * g[i][1] + ff[a][1] * g[i][0],
                ]
            };
            // The elastic stress, and the viscous one of the damping (its
            // tangent's factor `beta dv/du`).
            let mut e_rate = [0.0; 3];
            let mut viscous = 0.0;
            if let Some((v, dvdu, beta)) = rate {
                for (i, &node) in nodes.iter().enumerate() {
                    for a in 0..2 {
                        let bi = b(i, a);
                        for r in 0..3 {
                            e_rate[r] += beta * bi[r] * v[2 * node + a];
                        }
                    }
                }
                viscous = beta * dvdu;
            }
            let sv: Vec<f64> = (0..3)
                .map(|r| (0..3).map(|q| d[r][q] * (e[q] + e_rate[q])).sum())
                .collect();
            let s = [[sv[0], sv[2]], [sv[2], sv[1]]];
            for (i, &ni) in nodes.iter().enumerate() {
                for a in 0..2 {
                    let bi = b(i, a);
                    f[2 * ni + a] += area * (0..3).map(|r| bi[r] * sv[r]).sum::<f64>();
                    for (j, &nj) in nodes.iter().enumerate() {
                        let geometric: f64 = (0..2)
                            .map(|p| (0..2).map(|q| g[i][p] * s[p][q] * g[j][q]).sum::<f64>())
                            .sum();
                        for bb in 0..2 {
                            let bj = b(j, bb);
                            let material: f64 = (0..3)
                                .map(|r| bi[r] * (0..3).map(|q| d[r][q] * bj[q]).sum::<f64>())
                                .sum();
                            let geo = if a == bb { geometric } else { 0.0 };
                            k.push(Triplet::new(
                                2 * ni + a,
                                2 * nj + bb,
                                area * ((1.0 + viscous) * material + geo),
                            ));
                        }
                    }
                }
            }
        }
        (f, k)
    }

    /// One Newmark step (average acceleration, undamped) of `M a + f(u) =
    /// f_ext(u)` with the mass matrix `m`, solved by Newton's method to
    /// round-off; `external` gives the external force at `u` and its
    /// stiffness `-d f_ext / d u` (triplets to sum).
    fn step(&self, m: &sparse::Csc, s: &mut NewmarkState, dt: f64, external: External) {
        let (beta, gamma) = (0.25, 0.5);
        let n = s.u.len();
        let c = 1.0 / (beta * dt * dt);
        let predicted: Vec<f64> = (0..n)
            .map(|i| s.u[i] + dt * s.v[i] + dt * dt * (0.5 - beta) * s.a[i])
            .collect();
        let mut u = s.u.clone();
        let accel = |u: &[f64]| -> Vec<f64> { (0..n).map(|i| c * (u[i] - predicted[i])).collect() };
        let velocity = |a: &[f64]| -> Vec<f64> {
            (0..n)
                .map(|i| s.v[i] + dt * ((1.0 - gamma) * s.a[i] + gamma * a[i]))
                .collect()
        };
        // The mass matrix's lower triangle, scaled, for the tangent.
        let ms = m.symbolic();
        let mass: Vec<Triplet<usize, usize, f64>> = (0..n)
            .flat_map(|j| (ms.col_ptr()[j]..ms.col_ptr()[j + 1]).map(move |q| (j, q)))
            .filter(|&(j, q)| ms.row_idx()[q] >= j)
            .map(|(j, q)| Triplet::new(ms.row_idx()[q], j, c * m.val()[q]))
            .collect();
        for it in 0.. {
            let a = accel(&u);
            let v = velocity(&a);
            let rate = (self.beta > 0.0).then_some((v.as_slice(), gamma / (beta * dt), self.beta));
            let (f, mut k) = self.force_and_tangent(&u, rate);
            let (fe, ke) = external(&u);
            k.extend(ke);
            let mut r = vec![0.0; n];
            sparse::matvec(m, &a, &mut r);
            r.iter_mut()
                .zip(f.iter().zip(&fe))
                .for_each(|(r, (f, fe))| *r += f - fe);
            let mut lower: Vec<_> = k.into_iter().filter(|t| t.row >= t.col).collect();
            lower.extend_from_slice(&mass);
            let j = sparse::from_triplets(n, &lower).unwrap();
            let chol =
                Cholesky::factorize(sparse::analyse(&j).unwrap(), &j).expect("a positive definite Newmark tangent");
            chol.solve_in_place(&mut r, &mut SolveWorkspace::new(&chol, 1));
            u.iter_mut().zip(&r).for_each(|(u, d)| *u -= d);
            let step = r.iter().fold(0.0f64, |m, d| m.max(d.abs()));
            if step < 1e-16 {
                break;
            }
            assert!(it < 40, "Newton: {step:e} m after 40 iterations");
        }
        let a = accel(&u);
        for ((v, a0), a1) in s.v.iter_mut().zip(&s.a).zip(&a) {
            *v += dt * ((1.0 - gamma) * a0 + gamma * a1);
        }
        s.a = a;
        s.u = u;
    }
}

#[test]
fn the_exact_tangent_is_the_force_derivative() {
    let (_, design) = grain();
    let exact = Exact::new(&design.model);
    let n = design.model.n_dofs();
    let u: Vec<f64> = (0..n).map(|i| 1e-4 * ((i as f64 * 0.37).sin() + 0.3)).collect();
    let (_, k) = exact.force_and_tangent(&u, None);
    let k = sparse::from_triplets(n, &k).unwrap();
    let h = 1e-8;
    let (mut worst, mut e, mut col) = (0.0f64, vec![0.0; n], vec![0.0; n]);
    for j in (0..n).step_by(17) {
        let f_at = |d: f64| {
            let mut v = u.clone();
            v[j] += d;
            exact.force_and_tangent(&v, None).0
        };
        let (fp, fm) = (f_at(h), f_at(-h));
        e[j] = 1.0;
        sparse::matvec(&k, &e, &mut col);
        e[j] = 0.0;
        let scale = col.iter().fold(0.0f64, |m, c| m.max(c.abs()));
        let diff = (0..n)
            .map(|i| ((fp[i] - fm[i]) / (2.0 * h) - col[i]).abs())
            .fold(0.0, f64::max);
        worst = worst.max(diff / scale);
    }
    assert!(worst < 1e-6, "tangent against central differences: {worst:e}");
}

/// A coarse undamped peanut: its parameters and data at `dt = 4e-5 s`.
fn grain() -> (SimulationParams, std::sync::Arc<DesignData>) {
    let mut p = SimulationParams::new(Design::new(2, 0.16).unwrap(), 1, 1);
    p.mesh.size_m = 1.5e-3;
    p.damping = Damping::NONE;
    p.mode = Mode::Dynamic { dt_s: 4e-5 };
    let design = std::sync::Arc::new(DesignData::build(&p).unwrap());
    (p, design)
}

#[test]
fn a_spinning_vibrating_grain_follows_the_exact_kinematics_when_its_frame_turns() {
    let (p, design) = grain();
    let model = &design.model;
    let n = model.n_dofs();
    let nodes = &model.space.nodes;
    // Spun at 20 rad/s, deformed by 1e-3 (an ellipse) and let go: 0.2 rad
    // in 250 steps.
    let omega = 20.0;
    let mut start = NewmarkState {
        u: vec![0.0; n],
        v: vec![0.0; n],
        a: vec![0.0; n],
    };
    for (i, x) in nodes.iter().enumerate() {
        start.u[2 * i] = 1e-3 * x[0];
        start.u[2 * i + 1] = -1e-3 * x[1];
        start.v[2 * i] = -omega * x[1];
        start.v[2 * i + 1] = omega * x[0];
    }
    let (dt, steps) = (4e-5, 250);
    // Exact.
    let exact = Exact::new(model);
    let mut s = start.clone();
    for _ in 0..steps {
        exact.step(model.mass(), &mut s, dt, &free);
    }
    let x_exact: Vec<[f64; 2]> = (nodes.iter().enumerate())
        .map(|(i, x)| [x[0] + s.u[2 * i], x[1] + s.u[2 * i + 1]])
        .collect();
    // Linear, in a fixed frame or with turning frames.
    let linear = |threshold: Option<f64>| -> f64 {
        let mut scene = Scene::new(&p, design.clone()).unwrap();
        scene.grains[0].state = start.clone();
        let mut stepper = GrainStepper::new(model, &design.factor);
        let mut solver = StepSolver::new();
        let zero = vec![0.0; n];
        for _ in 0..steps {
            stepper.step(&mut scene.grains[0].state, &zero);
            if let Some(t) = threshold {
                solver.turn_frames(&mut scene, t);
            }
        }
        let g = &scene.grains[0];
        let (sn, cs) = g.theta.sin_cos();
        (nodes.iter().enumerate())
            .map(|(i, x)| {
                let q = [x[0] + g.state.u[2 * i], x[1] + g.state.u[2 * i + 1]];
                let y = [cs * q[0] - sn * q[1], sn * q[0] + cs * q[1]];
                (y[0] - x_exact[i][0]).hypot(y[1] - x_exact[i][1])
            })
            .fold(0.0, f64::max)
    };
    // The fixed frame is off by its outline's stretch, `R (sqrt(1 +
    // theta^2) - 1)` at `theta = omega t` (measured 1.004e-4 m against
    // 0.990e-4).
    let fixed = linear(None);
    let theta = omega * dt * steps as f64;
    let stretch = 5e-3 * ((1.0 + theta * theta).sqrt() - 1.0);
    assert!(
        (fixed - stretch).abs() < 0.05 * stretch,
        "fixed frame off by {fixed:e} m, its stretch {stretch:e}"
    );
    // Turning frames follow the exact model, to 7.3e-8 m (1e-3 rad a turn)
    // and 6.7e-8 m (1e-4), 1.5e-5 R, a floor the strain does not set (the
    // same without the deformation): 1400 times closer than the fixed
    // frame. Coarser turns converge to it (3.7e-7 m at 1e-2 rad); the
    // deformation's own error grows as its square (3.3e-7 m at 4e-3).
    let [coarse, fine, finer] = [1e-2, 1e-3, 1e-4].map(|t| linear(Some(t)));
    for (t, e) in [(1e-3, fine), (1e-4, finer)] {
        assert!(
            e < 1.5e-7 && e < 2e-3 * fixed,
            "turns every {t} rad: {e:e} m from the exact model"
        );
    }
    assert!(
        coarse > 2.0 * fine,
        "turns every 1e-2 rad: {coarse:e} m, every 1e-3: {fine:e} m"
    );
}

#[test]
fn a_frictionless_donut_spins_freely_in_the_compressed_cell_when_its_frame_turns() {
    use metagrain::experiment::{compressed, PlatenDrive};
    // Exact: an axisymmetric grain between frictionless platens and walls
    // has no rotational stiffness; spun, it turns on (slowed only by the
    // damping of its material passing through the contacts, small at
    // `beta = 1e-5 s`) and changes no contact force, so the force-driven
    // platen stays put. In the fixed frame its outline stretches by
    // `theta^2 R / 2` into the contacts as it turns: a spurious rotational
    // spring that stops it within a few mrad. Measured over 250 steps
    // from 20 rad/s (0.2 rad undamped): 0.102 rad with turning frames, the
    // platen moved by 4.4e-8 m (4.5e-4 of its compression); -6.2e-3 rad
    // in the fixed frame.
    let mut p = SimulationParams::new(Design::DONUT, 1, 1);
    p.mesh.size_m = 1e-3;
    p.contact.friction = 0.0;
    p.damping.beta_s = 1e-5;
    let (omega, steps) = (20.0, 250);
    let run = |corotation: Option<f64>| -> (f64, f64, f64) {
        let mut p = p.clone();
        p.corotation_threshold_rad = corotation;
        let (mut scene, mut solver, flags) = compressed(&p).unwrap();
        assert!(flags.is_empty(), "{flags:?}");
        let y0 = scene.platen.y;
        spin(&mut scene, omega);
        let theta0 = scene.grains[0].theta;
        let force_y = -p.protocol.pressure_pa * scene.layout.width_m();
        for k in 0..steps {
            let drive = PlatenDrive::Force { force_y };
            solver.step(&mut scene, &p, drive, &format!("spin {k}")).unwrap();
        }
        // The turn: the frame's and what is left in `u`.
        let g = &scene.grains[0];
        let left = Grain::boundary_rotation(&scene.design, &g.state.u, None);
        (g.theta - theta0 + left, scene.platen.y - y0, y0)
    };
    let spun = omega * steps as f64 * 4e-5;
    let (fixed, _, _) = run(None);
    let (turned, lift, y0) = run(Some(1e-4));
    assert!(turned > 0.25 * spun, "turning frames: spun {turned} rad of {spun}");
    assert!(
        lift.abs() < 2e-3 * y0.abs(),
        "turning frames: the platen moved {lift:e} m"
    );
    assert!(fixed.abs() < 0.05 * spun, "fixed frame: spun {fixed} rad of {spun}");
}

/// Adds a spin `omega` (rad/s) about its centre to the one grain's velocity.
fn spin(scene: &mut Scene, omega: f64) {
    let nodes = &scene.design.model.space.nodes;
    let g = &mut scene.grains[0];
    for (i, x) in nodes.iter().enumerate() {
        g.state.v[2 * i] -= omega * x[1];
        g.state.v[2 * i + 1] += omega * x[0];
    }
    g.prepared = None;
}

/// The one-grain cell's rigid bodies for the exact model: the grain's
/// frictionless penalty contacts with the platen disks and the walls, the
/// solver's law (`lambda = eps_n l (-g)`, C1-smoothed over its kink, `l`
/// the node's tributary length), in the grain's frame at its orientation.
struct Cell {
    centre: [f64; 2],
    /// `theta.sin_cos()` of the grain.
    sc: (f64, f64),
    /// The reference nodes (the grain's frame).
    nodes: Vec<[f64; 2]>,
    /// The outer boundary's nodes and their tributary lengths.
    outer: Vec<(usize, f64)>,
    /// Disks: centre, radius, whether of the top platen.
    disks: Vec<([f64; 2], f64, bool)>,
    walls: [f64; 2],
    /// Penalty pressure per unit penetration (Pa/m), and the smoothing band's half-width (m).
    eps: f64,
    band: f64,
}

impl Cell {
    fn new(scene: &Scene, p: &SimulationParams) -> Self {
        let d = &scene.design;
        let g = &scene.grains[0];
        let mut disks: Vec<([f64; 2], f64, bool)> =
            scene.bottom.iter().map(|k| (k.centre, k.radius_m, false)).collect();
        disks
            .extend((0..scene.top_ref.len()).map(|k| (scene.top_disk_centre(k, 0.0), scene.top_ref[k].radius_m, true)));
        Cell {
            centre: g.centre,
            sc: g.sin_cos,
            nodes: d.model.space.nodes.clone(),
            outer: d
                .model
                .space
                .outer_loop
                .iter()
                .copied()
                .zip(d.tributary_m.iter().copied())
                .collect(),
            disks,
            walls: scene.layout.walls_x(),
            eps: p.contact.penalty_factor * p.material.youngs_pa / p.mesh.size_m,
            band: 1e-8 * p.mesh.size_m,
        }
    }

    /// Node `i`'s position in the cell at displacement `u`.
    fn position(&self, u: &[f64], i: usize) -> [f64; 2] {
        let (s, c) = self.sc;
        let q = [self.nodes[i][0] + u[2 * i], self.nodes[i][1] + u[2 * i + 1]];
        [
            self.centre[0] + c * q[0] - s * q[1],
            self.centre[1] + s * q[0] + c * q[1],
        ]
    }

    /// The contact forces on the grain (its frame), their stiffness, and
    /// the grains' force on the top platen as the solver reports it
    /// (`sum lambda n_y`, the driver's balancing force).
    fn contacts(&self, u: &[f64]) -> (Vec<f64>, Vec<Triplet<usize, usize, f64>>, f64) {
        let (s, c) = self.sc;
        let (mut f, mut k, mut fy) = (vec![0.0; u.len()], Vec::new(), 0.0);
        for &(i, l) in &self.outer {
            let x = self.position(u, i);
            // Gap, normal (master to slave) and the normal's turn rate 1 / |d| of each body.
            let mut touch: Vec<(f64, [f64; 2], f64, bool)> = Vec::new();
            for &(centre, radius, top) in &self.disks {
                let d = [x[0] - centre[0], x[1] - centre[1]];
                let dist = d[0].hypot(d[1]);
                touch.push((dist - radius, [d[0] / dist, d[1] / dist], 1.0 / dist, top));
            }
            touch.push((x[0] - self.walls[0], [1.0, 0.0], 0.0, false));
            touch.push((self.walls[1] - x[0], [-1.0, 0.0], 0.0, false));
            for (gap, n, curvature, top) in touch {
                let (eps, band) = (self.eps * l, self.eps * l * self.band);
                let linear = -eps * gap;
                let (lambda, slope) = if linear >= band {
                    (linear, eps)
                } else if linear <= -band {
                    continue;
                } else {
                    (
                        (linear + band).powi(2) / (4.0 * band),
                        eps * (linear + band) / (2.0 * band),
                    )
                };
                if top {
                    fy += lambda * n[1];
                }
                // In the cell: force lambda n, stiffness slope n n^T - lambda / |d| (I - n n^T).
                let kc = |a: usize, b: usize| {
                    let id = if a == b { 1.0 } else { 0.0 };
                    slope * n[a] * n[b] - lambda * curvature * (id - n[a] * n[b])
                };
                // Into the grain's frame: R^T f and R^T K R.
                let r = [[c, -s], [s, c]];
                for a in 0..2 {
                    f[2 * i + a] += (0..2).map(|q| r[q][a] * lambda * n[q]).sum::<f64>();
                    for b in 0..2 {
                        let v: f64 = (0..2)
                            .map(|q| (0..2).map(|t| r[q][a] * kc(q, t) * r[t][b]).sum::<f64>())
                            .sum();
                        k.push(Triplet::new(2 * i + a, 2 * i + b, v));
                    }
                }
            }
        }
        (f, k, fy)
    }
}

#[test]
fn a_compressed_peanut_spun_between_frictionless_platens_rolls_as_the_exact_model_does() {
    use metagrain::experiment::{compressed, PlatenDrive};
    // A peanut compressed in the one-grain cell at the protocol's 10 kPa
    // and damping (`beta = 1e-3 s`), without friction, the top platen then
    // held where it came to rest, is spun at 20 rad/s and let go. Its
    // outline turns through the contacts, which flatten it: the flattening
    // must travel round the grain as it turns, and the damping of that
    // travel brakes the spin. The exact model (`Exact`, with `beta` as a
    // Kelvin-Voigt damping of the Green strain rate, and `Cell`'s contacts:
    // the same mesh, mass, Newmark rule, penalty law and platen) is the
    // reference for the roll, the outline and the platen's force history.
    //
    // Measured over 250 steps: the exact peanut rolls 2.535e-2 rad, in
    // turning frames 2.579e-2 (1.7 % more), in the fixed frame -2.9e-3
    // (the outline's stretch into the contacts holds it); the outline ends
    // 1.8e-6 m from the exact one in turning frames, 1.4e-4 m in the fixed
    // frame. Both linear models' platen forces are off the exact history
    // by up to 6 to 7 % of the load, the small-strain model's own error
    // there: at the compressed state the exact internal forces differ from
    // `K u` by 7.5 %, and the exact platen force is 3.7 % lower at the
    // first step.
    let mut p = SimulationParams::new(Design::new(2, 0.16).unwrap(), 1, 1);
    p.mesh.size_m = 1e-3;
    p.contact.friction = 0.0;
    let (omega, dt, steps) = (20.0, 4e-5, 250);
    // The compressed state (the rotation the compression left in `u`, 1.2e-3
    // rad, made the frame's, so that every model starts from the same
    // outline), spun.
    let start = || -> (Scene, StepSolver) {
        let (mut scene, mut solver, flags) = compressed(&p).unwrap();
        assert!(flags.is_empty(), "{flags:?}");
        solver.turn_frames(&mut scene, 0.0);
        spin(&mut scene, omega);
        (scene, solver)
    };
    // Exact.
    let (scene, _) = start();
    let cell = Cell::new(&scene, &p);
    let model = scene.design.model.clone();
    let mut exact = Exact::new(&model);
    exact.beta = p.damping.beta_s;
    let mut s = scene.grains[0].state.clone();
    let external = |u: &[f64]| {
        let (f, k, _) = cell.contacts(u);
        (f, k)
    };
    let mut fy_exact = Vec::with_capacity(steps);
    for _ in 0..steps {
        exact.step(model.mass(), &mut s, dt, &external);
        fy_exact.push(cell.contacts(&s.u).2);
    }
    let roll_exact = Grain::boundary_rotation(&scene.design, &s.u, None);
    let outer = &model.space.outer_loop;
    let x_exact: Vec<[f64; 2]> = outer.iter().map(|&i| cell.position(&s.u, i)).collect();
    // Linear, in a fixed frame or in turning ones: the roll, how far the
    // outline ends from the exact one, and the platen's force history off
    // the exact one over the load.
    let load = fy_exact[0].abs();
    let linear = |corotation: Option<f64>| -> (f64, f64, f64) {
        let mut q = p.clone();
        q.corotation_threshold_rad = corotation;
        let (mut scene, mut solver) = start();
        let theta0 = scene.grains[0].theta;
        let mut worst = 0.0f64;
        for (k, fy) in fy_exact.iter().enumerate() {
            let drive = PlatenDrive::Prescribed { dx: 0.0 };
            let rep = solver.step(&mut scene, &q, drive, &format!("spin {k}")).unwrap();
            worst = worst.max((rep.fy - fy).abs() / load);
        }
        let g = &scene.grains[0];
        let roll = g.theta - theta0 + Grain::boundary_rotation(&scene.design, &g.state.u, None);
        let off = (0..outer.len())
            .map(|k| {
                let x = g.position(&scene.design, k, [0.0, 0.0]);
                (x[0] - x_exact[k][0]).hypot(x[1] - x_exact[k][1])
            })
            .fold(0.0, f64::max);
        (roll, off, worst)
    };
    let (roll_fixed, off_fixed, force_fixed) = linear(None);
    let (roll_turned, off_turned, force_turned) = linear(Some(1e-4));
    let report = format!(
        "roll: exact {roll_exact:.4e}, turning {roll_turned:.4e}, fixed {roll_fixed:.4e} rad; outline off: turning {off_turned:.3e}, fixed {off_fixed:.3e} m; force off: turning {force_turned:.3e}, fixed {force_fixed:.3e}"
    );
    assert!(roll_exact > 0.01, "{report}");
    assert!((roll_turned - roll_exact).abs() < 0.05 * roll_exact, "{report}");
    assert!(roll_fixed.abs() < 0.25 * roll_exact, "{report}");
    assert!(off_turned < 1e-5 && off_turned < 0.05 * off_fixed, "{report}");
    assert!(force_turned < 0.08, "{report}");
}
