//! The Newmark average-acceleration integrator against the closed forms of
//! the discrete scheme, its stability, the grain's natural frequencies under
//! refinement, and quasi-static against heavily damped dynamic loading.

use metagrain::fem::modes::lowest_modes;
use metagrain::fem::sparse;
use metagrain::fem::*;
use metagrain::geometry::*;
use metagrain::mesh::*;

fn donut_model(size_m: f64, order: ElementOrder) -> GrainModel {
    let m = GrainMesh::reference(
        &GrainShape::with_default_radius(Design::DONUT),
        &MeshParams::with_size(size_m),
    )
    .unwrap();
    GrainModel::new(&m, order, &Material::default()).unwrap()
}

/// A smooth, non-rigid initial displacement (m).
fn initial_field(model: &GrainModel) -> Vec<f64> {
    model
        .space
        .nodes
        .iter()
        .flat_map(|p| [2.0 * p[0] * p[0] + p[1] * 1e-3, -3.0 * p[0] * p[1]])
        .collect()
}

#[test]
fn undamped_free_vibration_conserves_energy_to_round_off() {
    for order in [ElementOrder::Linear, ElementOrder::Quadratic] {
        let model = donut_model(1.0e-3, order);
        let factor = model.newmark_factor(4e-5, Damping::NONE).unwrap();
        let n = model.n_dofs();
        let zero = vec![0.0; n];
        let mut state =
            NewmarkState::balanced(&model, Damping::NONE, initial_field(&model), zero.clone(), &zero).unwrap();
        let mut stepper = GrainStepper::new(&model, &factor);
        let e0 = stepper.energy(&state);
        let mut max_kinetic: f64 = 0.0;
        for _ in 0..2000 {
            stepper.step(&mut state, &zero);
            max_kinetic = max_kinetic.max(model.kinetic_energy(&state.v));
        }
        let drift = (stepper.energy(&state) - e0).abs() / e0;
        assert!(drift < 1e-10, "{order:?}: energy drift {drift:e}");
        // It did vibrate: energy went back and forth between the two forms.
        assert!(max_kinetic > 0.5 * e0, "{order:?}: kinetic {max_kinetic:e} of {e0:e}");
    }
}

#[test]
fn rayleigh_damped_mode_decays_as_the_closed_form_of_the_scheme() {
    let model = donut_model(1.5e-3, ElementOrder::Linear);
    let modes = lowest_modes(&model, 5, 1e6).unwrap();
    assert!(
        modes[..3].iter().all(|m| m.omega2.abs() < 1e-6 * modes[3].omega2),
        "{:?}",
        modes.iter().map(|m| m.omega2).collect::<Vec<_>>()
    );
    let mode = &modes[3];
    let omega = mode.omega2.sqrt();
    let damping = Damping {
        alpha_per_s: 20.0,
        beta_s: 3e-5,
    };
    let zeta = damping.ratio(omega);
    let dt = 4e-5;
    let factor = model.newmark_factor(dt, damping).unwrap();
    let n = model.n_dofs();
    let zero = vec![0.0; n];
    let mut state = NewmarkState::balanced(&model, damping, mode.shape.clone(), zero.clone(), &zero).unwrap();
    let mut stepper = GrainStepper::new(&model, &factor);
    // Closed form: Newmark average acceleration is the trapezoidal rule on
    // (q, q'), so q_n = a l1^n + b l2^n with l = (1 + s dt/2) / (1 - s dt/2),
    // s the roots of s^2 + 2 zeta omega s + omega^2.
    let (re, im) = (-zeta * omega, omega * (1.0 - zeta * zeta).sqrt());
    let c = |x: f64, y: f64| (x, y);
    let mul = |a: (f64, f64), b: (f64, f64)| c(a.0 * b.0 - a.1 * b.1, a.0 * b.1 + a.1 * b.0);
    let div = |a: (f64, f64), b: (f64, f64)| {
        let d = b.0 * b.0 + b.1 * b.1;
        c((a.0 * b.0 + a.1 * b.1) / d, (a.1 * b.0 - a.0 * b.1) / d)
    };
    let s1 = c(re, im);
    let lambda = div(
        c(1.0 + 0.5 * dt * s1.0, 0.5 * dt * s1.1),
        c(1.0 - 0.5 * dt * s1.0, -0.5 * dt * s1.1),
    );
    // y0 = (1, 0) = a (1, s1) + conj(a) (1, s2): a = s2 / (s2 - s1).
    let s2 = c(re, -im);
    let a = div(s2, c(s2.0 - s1.0, s2.1 - s1.1));
    let mut power = c(1.0, 0.0);
    let mut worst: f64 = 0.0;
    let steps = 600;
    for _ in 1..=steps {
        stepper.step(&mut state, &zero);
        power = mul(power, lambda);
        let q_exact = 2.0 * mul(a, power).0;
        let mut mu = vec![0.0; n];
        sparse::matvec(model.mass(), &state.u, &mut mu);
        let q: f64 = mode.shape.iter().zip(&mu).map(|(x, y)| x * y).sum();
        worst = worst.max((q - q_exact).abs());
    }
    assert!(
        worst < 1e-8,
        "modal amplitude differs from the scheme's closed form by {worst:e}"
    );
    // The scheme's decay per step is close to the continuous one, exp(-zeta omega dt).
    let per_step = (lambda.0 * lambda.0 + lambda.1 * lambda.1).sqrt();
    let continuous = (-zeta * omega * dt).exp();
    assert!(
        ((per_step.ln() / continuous.ln()) - 1.0).abs() < 0.25 * (omega * dt).powi(2),
        "{per_step} vs {continuous}"
    );
    assert!(zeta > 0.01, "test must exercise real damping: zeta = {zeta}");
}

/// One mode `q'' + 2 zeta omega q' + omega^2 q = 0` stepped by Newmark's
/// update as textbooks write it (`u_(n+1) = u_n + dt v_n + dt^2 ((1/2 -
/// beta) a_n + beta a_(n+1))`, `v_(n+1) = v_n + dt ((1 - gamma) a_n +
/// gamma a_(n+1))`, the equation of motion at `n + 1` solved for `a_(n+1)`):
/// the closed form of the scheme on that mode, written independently of
/// the code's incremental coefficients.
fn newmark_mode_step(q: [f64; 3], omega: f64, zeta: f64, dt: f64, gamma: f64) -> [f64; 3] {
    let beta = 0.25 * (gamma + 0.5) * (gamma + 0.5);
    let [u, v, a] = q;
    let (k, c) = (omega * omega, 2.0 * zeta * omega);
    let u_pred = u + dt * v + dt * dt * (0.5 - beta) * a;
    let v_pred = v + dt * (1.0 - gamma) * a;
    let a_next = -(c * v_pred + k * u_pred) / (1.0 + c * gamma * dt + k * beta * dt * dt);
    [u_pred + beta * dt * dt * a_next, v_pred + gamma * dt * a_next, a_next]
}

/// The dissipative rule of the dynamic compression (`gamma_N = 0.6`,
/// `beta_N = (gamma_N + 1/2)^2 / 4`, model version 19) on a grain's mode
/// follows the scheme's closed form, at the protocol's step with Rayleigh
/// damping and at 100 times it undamped; there, far above the mode's
/// frequency, it damps the mode by `(3/2 - gamma_N) / (gamma_N + 1/2)` a
/// step (0.818), where average acceleration keeps its amplitude.
#[test]
fn the_dissipative_rule_follows_its_closed_form_on_a_mode() {
    let model = donut_model(1.5e-3, ElementOrder::Linear);
    let modes = lowest_modes(&model, 5, 1e6).unwrap();
    let mode = &modes[3];
    let omega = mode.omega2.sqrt();
    let n = model.n_dofs();
    let zero = vec![0.0; n];
    let modal = |u: &[f64]| {
        let mut mu = vec![0.0; n];
        sparse::matvec(model.mass(), u, &mut mu);
        mode.shape.iter().zip(&mu).map(|(x, y)| x * y).sum::<f64>()
    };
    let damped = Damping {
        alpha_per_s: 20.0,
        beta_s: 3e-5,
    };
    for (dt, damping, gamma) in [
        (4e-5, damped, 0.6),
        (4e-3, Damping::NONE, 0.6),
        (4e-3, Damping::NONE, 0.5),
    ] {
        let zeta = damping.ratio(omega);
        let scheme = Scheme::Newmark {
            dt_s: dt,
            damping,
            gamma_n: gamma,
        };
        let factor = model.step_factor(scheme).unwrap();
        let mut state = NewmarkState::balanced(&model, damping, mode.shape.clone(), zero.clone(), &zero).unwrap();
        let mut q = [1.0, 0.0, -omega * omega];
        let mut stepper = GrainStepper::new(&model, &factor);
        let mut worst: f64 = 0.0;
        let steps = 60;
        for _ in 0..steps {
            stepper.step(&mut state, &zero);
            q = newmark_mode_step(q, omega, zeta, dt, gamma);
            worst = worst.max((modal(&state.u) - q[0]).abs());
        }
        assert!(
            worst < 1e-8,
            "dt {dt}, gamma {gamma}: modal amplitude differs from the closed form by {worst:e}"
        );
        if damping == Damping::NONE {
            // The energy a step, from the last steps of the closed form.
            let e = |q: [f64; 3]| q[1] * q[1] + omega * omega * q[0] * q[0];
            let (a, mut b) = (q, q);
            for _ in 0..20 {
                b = newmark_mode_step(b, omega, 0.0, dt, gamma);
            }
            let per_step = (e(b) / e(a)).powf(1.0 / 40.0);
            let expected = (1.5 - gamma) / (gamma + 0.5);
            assert!(
                omega * dt > 20.0,
                "the step must be far above the mode: omega dt {}",
                omega * dt
            );
            assert!(
                (per_step / expected - 1.0).abs() < 0.02,
                "gamma {gamma}: amplitude {per_step} a step, (3/2 - gamma) / (gamma + 1/2) = {expected}"
            );
        }
    }
}

#[test]
fn a_step_100_times_the_default_stays_stable() {
    let model = donut_model(1.0e-3, ElementOrder::Linear);
    let damping = Damping::default();
    let factor = model.newmark_factor(100.0 * 4e-5, damping).unwrap();
    let n = model.n_dofs();
    let zero = vec![0.0; n];
    let mut state = NewmarkState::balanced(&model, damping, initial_field(&model), zero.clone(), &zero).unwrap();
    let mut stepper = GrainStepper::new(&model, &factor);
    let mut e = stepper.energy(&state);
    let e0 = e;
    for k in 0..500 {
        stepper.step(&mut state, &zero);
        let next = stepper.energy(&state);
        assert!(
            next.is_finite() && next <= e * (1.0 + 1e-12),
            "step {k}: energy grew from {e:e} to {next:e}"
        );
        e = next;
    }
    assert!(e < 1e-3 * e0, "damped energy {e:e} of {e0:e}");
}

#[test]
fn natural_frequencies_converge_under_refinement() {
    // Lowest three elastic modes (after the three rigid ones) of the free donut.
    let freqs = |size: f64, order: ElementOrder| -> (Vec<f64>, usize) {
        let model = donut_model(size, order);
        let modes = lowest_modes(&model, 6, 1e6).unwrap();
        (
            modes[3..6]
                .iter()
                .map(|m| m.omega2.sqrt() / (2.0 * std::f64::consts::PI))
                .collect(),
            model.space.n_elements(),
        )
    };
    let reference = freqs(0.25e-3, ElementOrder::Quadratic).0;
    let p1: Vec<(Vec<f64>, usize)> = [1.0e-3, 0.5e-3, 0.25e-3]
        .iter()
        .map(|&h| freqs(h, ElementOrder::Linear))
        .collect();
    for k in 0..3 {
        // Conforming elements with consistent mass: upper bounds, decreasing.
        assert!(
            p1[0].0[k] > p1[1].0[k] && p1[1].0[k] > p1[2].0[k] && p1[2].0[k] > reference[k],
            "mode {k}: {p1:?} ref {reference:?}"
        );
        let e: Vec<f64> = p1.iter().map(|(f, _)| f[k] / reference[k] - 1.0).collect();
        let dh = (p1[2].1 as f64 / p1[0].1 as f64).ln() / 2.0;
        let order = (e[0] / e[2]).ln() / dh;
        // Frequency error of linear elements is second order in h.
        assert!(
            (1.7..2.8).contains(&order),
            "mode {k}: P1 frequency errors {e:?}, order {order:.2}"
        );
    }
    // Quadratic elements at the coarse mesh already beat linear ones at the fine one.
    let p2 = freqs(1.0e-3, ElementOrder::Quadratic).0;
    for k in 0..3 {
        assert!(
            (p2[k] / reference[k] - 1.0).abs() < (p1[2].0[k] / reference[k] - 1.0).abs(),
            "mode {k}"
        );
    }
    println!("donut: first elastic frequencies {reference:?} Hz");
}

#[test]
fn quasi_static_and_heavily_damped_slow_dynamic_loading_agree() {
    let model = donut_model(1.0e-3, ElementOrder::Linear);
    let s = &model.space;
    let n = model.n_dofs();
    // Squeeze the grain between two opposite outer nodes on the x axis.
    let right = s.outer_loop[0];
    let left = *s
        .outer_loop
        .iter()
        .find(|&&i| s.nodes[i][1].abs() < 1e-15 && s.nodes[i][0] < 0.0)
        .expect("a node at (-R, 0)");
    let force = 10.0; // N per metre of depth
    let mut f = vec![0.0; n];
    f[2 * right] = -force;
    f[2 * left] = force;
    // Quasi-static: three constraints remove the rigid modes (u_y of the two
    // loaded nodes, u_x of the top node) and, being exactly three, react to
    // nothing in a self-equilibrated load.
    let top = *s
        .outer_loop
        .iter()
        .find(|&&i| s.nodes[i][0].abs() < 1e-15 && s.nodes[i][1] > 0.0)
        .expect("a node at (0, R)");
    let solver = StaticSolver::new(&model, &[2 * right + 1, 2 * left + 1, 2 * top]).unwrap();
    let u_static = solver.solve(&f, &[0.0, 0.0, 0.0], &mut solver.workspace());
    let u_static_right = u_static[2 * right];
    // Dynamic: ramp over 0.02 s, hold 0.03 s, heavy damping.
    let damping = Damping {
        alpha_per_s: 2000.0,
        beta_s: 1e-3,
    };
    let dt = 4e-5;
    let factor = model.newmark_factor(dt, damping).unwrap();
    let mut state = NewmarkState::at_rest(n);
    let mut stepper = GrainStepper::new(&model, &factor);
    let mut fk = vec![0.0; n];
    for k in 1..=1250 {
        let t = k as f64 * dt;
        let ramp = (t / 0.02).min(1.0);
        let smooth = ramp * ramp * (3.0 - 2.0 * ramp);
        for (a, b) in fk.iter_mut().zip(&f) {
            *a = smooth * b;
        }
        stepper.step(&mut state, &fk);
    }
    // Compare the deformation: the squeeze (change of distance between the
    // loaded nodes) and the whole field modulo the static solution's frame.
    let squeeze_static = u_static[2 * right] - u_static[2 * left];
    let squeeze_dynamic = state.u[2 * right] - state.u[2 * left];
    let rel = (squeeze_dynamic / squeeze_static - 1.0).abs();
    assert!(
        rel < 1e-4,
        "squeeze: static {squeeze_static:e}, dynamic {squeeze_dynamic:e}, rel {rel:e}"
    );
    assert!(u_static_right < 0.0);
    let strain_static = model.strain_energy(&u_static);
    let strain_dynamic = model.strain_energy(&state.u);
    assert!(
        (strain_dynamic / strain_static - 1.0).abs() < 2e-4,
        "strain energy {strain_dynamic:e} vs {strain_static:e}"
    );
    assert!(model.kinetic_energy(&state.v) < 1e-8 * strain_static);
}

/// The state images (`K u`, `K v`, `M v`, `M a`, advanced by one product
/// with `K` a step) give the effective right-hand side of the products from
/// the state over a long loaded run, within the round-off envelope of the
/// trajectory itself: that envelope is measured by a third run whose
/// products are only summed in another order (two separate matrix passes
/// instead of the fused one). At the protocol's step and at 25 times it,
/// where `c_K K` dominates more of `K_eff` and the mass image taken from
/// the increment equation loses the most. Measured: at 4e-5 s the images
/// drift 1.2e-10 from the reference in 2000 steps, the reordered run
/// 9.5e-11; at 1e-3 s, 1.2e-8 and 7.6e-8.
#[test]
fn state_images_follow_the_state_over_a_long_loaded_run() {
    let model = donut_model(0.5e-3, ElementOrder::Linear);
    let damping = Damping::default();
    let n = model.n_dofs();
    let zero = vec![0.0; n];
    let pressure = model.pressure_load(Boundary::Outer, 1e4);
    let max_abs = |v: &[f64]| v.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    let max_diff = |a: &[f64], b: &[f64]| a.iter().zip(b).fold(0.0f64, |m, (x, y)| m.max((x - y).abs()));
    for dt in [4e-5, 1e-3] {
        let factor = model.newmark_factor(dt, damping).unwrap();
        let mut stepper = GrainStepper::new(&model, &factor);
        let mut reference =
            NewmarkState::balanced(&model, damping, initial_field(&model), zero.clone(), &zero).unwrap();
        let mut tracked = reference.clone();
        let mut reordered = reference.clone();
        let mut images = StateImages::of(&model, &tracked, &NewmarkRule::new(dt, 0.5));
        let mut ws = sparse::SolveWorkspace::new(&factor.cholesky, 1);
        let (mut worst_rhs, mut worst_u, mut worst_ke, mut envelope) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
        let cv = 4.0 / dt + damping.alpha_per_s;
        // A pressure pulsing with a period of 100 steps and an uneven
        // tangential load on the first outer nodes.
        let load = |k: usize| {
            let s = (2.0 * std::f64::consts::PI * k as f64 / 100.0).sin();
            let mut f: Vec<f64> = pressure.iter().map(|p| s * p).collect();
            for &i in &model.space.outer_loop[..20] {
                f[2 * i] += 0.05 * s * s;
            }
            f
        };
        let (r0, mut kinetic) = stepper.effective_rhs_from_images(&images, &tracked.v, &load(0));
        let mut r = r0.to_vec();
        for k in 0..2000 {
            let f = load(k);
            let kinetic_ref = model.kinetic_energy(&reference.v);
            let mut du_ref = stepper.effective_rhs(&reference, &f).to_vec();
            worst_rhs = worst_rhs.max(max_diff(&r, &du_ref) / max_abs(&du_ref));
            worst_ke = worst_ke.max((kinetic - kinetic_ref).abs() / kinetic_ref);
            factor.cholesky.solve_in_place(&mut du_ref, &mut ws);
            stepper.advance(&mut reference, &du_ref);
            let mut du = r.clone();
            factor.cholesky.solve_in_place(&mut du, &mut ws);
            // The fused pass leaves the next step's right-hand side in `r`:
            // the one the images give.
            kinetic = stepper.advance_with_images(&mut tracked, &mut images, &du, &mut r, Some(&load(k + 1)));
            let (again, ke_again) = stepper.effective_rhs_from_images(&images, &tracked.v, &load(k + 1));
            assert!(
                again == r.as_slice() && ke_again == kinetic,
                "step {k}: the fused pass's right-hand side"
            );
            let mut du_other = f;
            let x: Vec<f64> = reordered
                .u
                .iter()
                .zip(&reordered.v)
                .map(|(u, v)| u - damping.beta_s * v)
                .collect();
            let y: Vec<f64> = reordered.v.iter().zip(&reordered.a).map(|(v, a)| cv * v + a).collect();
            sparse::matvec_add(model.stiffness(), -1.0, &x, &mut du_other);
            sparse::matvec_add(model.mass(), 1.0, &y, &mut du_other);
            factor.cholesky.solve_in_place(&mut du_other, &mut ws);
            stepper.advance(&mut reordered, &du_other);
            let scale = max_abs(&reference.u);
            worst_u = worst_u.max(max_diff(&reference.u, &tracked.u) / scale);
            envelope = envelope.max(max_diff(&reference.u, &reordered.u) / scale);
        }
        assert!(
            envelope < 1e-6 && worst_u < 3.0 * envelope && worst_rhs < 10.0 * envelope && worst_ke < 10.0 * envelope,
            "dt {dt:e}: the images drift from the state (relative): displacement {worst_u:e}, right-hand side {worst_rhs:e}, kinetic energy {worst_ke:e}; the reordered products' displacement {envelope:e}"
        );
    }
}
