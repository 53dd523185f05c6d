//! The virtual shear experiment end to end (dynamic mode, protocol
//! defaults), against the independent small-strain computation quoted in
//! PROTOCOL.md section 3 and against its own invariants.

use metagrain::experiment::{simulate, Flag, SimulationParams};
use metagrain::geometry::{Design, DEFAULT_RADIUS_M};

fn run(columns: usize, rows: usize, pressure_pa: f64) -> (SimulationParams, metagrain::experiment::Outcome) {
    let mut p = SimulationParams::new(Design::DONUT, columns, rows);
    p.protocol.pressure_pa = pressure_pa;
    let o = simulate(&p, &mut |_| {}).expect("the run completes");
    (p, o)
}

/// Platen drop at the end of compression, in units of R.
fn drop_r(p: &SimulationParams, o: &metagrain::experiment::Outcome) -> f64 {
    o.compression_strain * p.layout().unwrap().height_m() / DEFAULT_RADIUS_M
}

#[test]
fn one_donut_compresses_as_the_independent_computation_says() {
    // PROTOCOL.md: one donut, the top platen comes down 0.02 R at 10 kPa and
    // 0.16 R at 0.1 MPa (the latter beyond small strain).
    let (p, o) = run(1, 1, 10e3);
    let d = drop_r(&p, &o);
    assert!((0.018..0.023).contains(&d), "drop at 10 kPa: {d} R");
    let (p, o) = run(1, 1, 100e3);
    let d = drop_r(&p, &o);
    assert!((0.15..0.17).contains(&d), "drop at 0.1 MPa: {d} R");
    assert!(o.flags.contains(&Flag::BeyondSmallStrain), "{:?}", o.flags);
}

#[test]
fn one_donut_sheared_gives_a_sound_positive_modulus() {
    let (p, o) = run(1, 1, 10e3);
    let lx = p.layout().unwrap().width_m();
    // Before shear the packing is symmetric: F_x about zero against P Lx.
    assert!(
        o.fx_before_shear.abs() < 0.02 * p.protocol.pressure_pa * lx,
        "F_x before shear {}",
        o.fx_before_shear
    );
    assert!(o.g_pa > 0.2e6 && o.g_pa < 0.35e6, "G = {} Pa", o.g_pa);
    assert!(o.fit_r2 > 0.98, "R^2 {}", o.fit_r2);
    assert!(o.valid, "flags {:?}", o.flags);
    assert!(o.max_penetration_rel < 1e-3, "penetration {} h", o.max_penetration_rel);
    assert!(o.g_pa.is_finite() && o.anisotropy.is_finite() && o.max_strain.is_finite());
    // The record: every step present, gamma increasing to gamma_max in the shear.
    let shear: Vec<_> = o.curve.iter().filter(|r| r.stage == "shear").collect();
    assert!(shear.windows(2).all(|w| w[1].gamma > w[0].gamma));
    assert!((shear.last().unwrap().gamma - p.protocol.gamma_max).abs() < 1e-12);
}

#[test]
fn five_donuts_penetrate_within_tolerance_at_every_step() {
    let (_, o) = run(2, 3, 10e3);
    assert!(o.g_pa > 0.0 && o.g_pa.is_finite(), "G = {}", o.g_pa);
    assert!(
        o.curve.iter().all(|r| r.max_penetration_rel < 0.02),
        "worst {}",
        o.max_penetration_rel
    );
    assert!(!o.flags.contains(&Flag::PenetrationExceeded));
    assert!(o.anisotropy > 0.0 && o.anisotropy <= 1.0, "anisotropy {}", o.anisotropy);
}

/// About 40 s: `cargo test --release -- --ignored`.
#[test]
#[ignore]
fn five_donuts_compress_as_the_independent_computation_says() {
    // PROTOCOL.md: five donuts come down 0.90 R at 0.1 MPa.
    let (p, o) = run(2, 3, 100e3);
    let d = drop_r(&p, &o);
    assert!((0.87..0.93).contains(&d), "drop at 0.1 MPa: {d} R");
}

#[test]
fn g_does_not_depend_on_the_penalty_once_it_is_large_enough() {
    let g = |factor: f64| {
        let mut p = SimulationParams::new(Design::DONUT, 1, 1);
        p.contact.penalty_factor = factor;
        simulate(&p, &mut |_| {}).unwrap().g_pa
    };
    let (g1, g10) = (g(1000.0), g(10_000.0));
    assert!(
        (g10 / g1 - 1.0).abs() < 5e-3,
        "G {g1} at the default penalty, {g10} at ten times it"
    );
}

#[test]
fn the_donuts_g_does_not_depend_on_its_orientation() {
    // The donut is isotropic: G may vary with the mesh's rotation only by the
    // discretisation (1.8 % at the default mesh; 0.4 % at outer resolution 8).
    let gs: Vec<f64> = [0.0, 7.0, 15.0, 22.0, 30.0]
        .iter()
        .map(|&t| {
            let mut p = SimulationParams::new(Design::DONUT, 1, 1);
            p.orientation = metagrain::geometry::OrientationProtocol::Uniform { theta_deg: t };
            simulate(&p, &mut |_| {}).unwrap().g_pa
        })
        .collect();
    let (lo, hi) = gs
        .iter()
        .fold((f64::INFINITY, 0.0f64), |(a, b), &g| (a.min(g), b.max(g)));
    assert!(hi / lo - 1.0 < 0.025, "G over theta: {gs:?}");
}

#[test]
fn contact_half_width_on_a_platen_disk_follows_hertz() {
    use metagrain::contact::Master;
    // One donut compressed at 10 kPa, frictionless, on a fine mesh (size
    // 0.125 mm, outer segments of 31 um, so about ten nodes across the
    // contact and elements smaller than it beneath): the contact with a bottom disk is a
    // cylinder-cylinder line contact, a = sqrt(4 F R* / (pi E*)), with
    // R* = R/2 and E* = E / (1 - nu^2) (plane strain, rigid disk). The
    // half-width is measured from the nodal forces' second moment along the
    // disk, a^2 = 4 <s^2> for Hertz's elliptical pressure.
    let mut p = SimulationParams::new(Design::DONUT, 1, 1);
    p.mesh = metagrain::mesh::MeshParams {
        outer_resolution: 4.0,
        ..metagrain::mesh::MeshParams::with_size(0.125e-3)
    };
    p.contact.friction = 0.0;
    let (_, solver, flags) = metagrain::experiment::compressed(&p).unwrap();
    assert!(flags.is_empty(), "{flags:?}");
    let contact: Vec<_> = solver
        .contacts
        .iter()
        .filter(|c| c.contact.id.master == Master::BottomDisk(0))
        .collect();
    assert!(contact.len() >= 6, "only {} nodes in contact", contact.len());
    let force: f64 = contact.iter().map(|c| c.lambda).sum();
    let angle = |c: &&metagrain::experiment::ContactForce| c.contact.normal[1].atan2(c.contact.normal[0]);
    let mean = contact.iter().map(|c| c.lambda * angle(c)).sum::<f64>() / force;
    let var = contact
        .iter()
        .map(|c| c.lambda * (angle(c) - mean).powi(2))
        .sum::<f64>()
        / force;
    let a = 2.0 * DEFAULT_RADIUS_M * var.sqrt();
    let e_star = p.material.youngs_pa / (1.0 - p.material.poisson.powi(2));
    let a_hertz = (4.0 * force * 0.5 * DEFAULT_RADIUS_M / (std::f64::consts::PI * e_star)).sqrt();
    println!(
        "half-width {a:e} m, Hertz {a_hertz:e} m, F = {force} N/m, {} nodes",
        contact.len()
    );
    assert!(
        (a / a_hertz - 1.0).abs() < 0.05,
        "half-width {a:e} m, Hertz {a_hertz:e} m (F = {force} N/m, {} nodes)",
        contact.len()
    );
}

#[test]
fn the_extreme_design_ends_with_a_result_or_a_flagged_reason() {
    // A = 0.30, N_lobe = 42: on one grain a (flagged) G; on five grains the
    // packing collapses at 10 kPa (strains above 50 %) and the run is stopped
    // before shear with the reason, never a Newton failure or a silent NaN;
    // quasi-statically too (version 11 at first failed to settle its
    // tenth load increment, before the collapse check of every tenth step:
    // now every increment is checked, and a failed step on a collapsed
    // packing is the collapse).
    use metagrain::experiment::Mode;
    for (c, r, mode) in [
        (1, 1, Mode::DYNAMIC),
        (2, 3, Mode::DYNAMIC),
        (2, 3, Mode::quasi_static(30)),
    ] {
        let mut p = SimulationParams::new(Design::new(42, 0.30).unwrap(), c, r);
        p.mode = mode;
        let o = simulate(&p, &mut |_| {}).expect("the run ends with an outcome");
        assert!(o.compression_strain.is_finite() && o.max_strain.is_finite() && o.anisotropy.is_finite());
        if o.valid {
            assert!(o.g_pa > 0.0);
        } else {
            assert!(!o.flags.is_empty());
            assert!(o.g_pa.is_finite() || o.flags.contains(&Flag::NoFit), "{:?}", o.flags);
        }
        if (c, r) == (1, 1) {
            assert!(o.g_pa > 0.0 && o.g_pa < 0.1e6, "G = {}", o.g_pa);
        } else {
            assert!(o.flags.contains(&Flag::Collapsed), "{:?}", o.flags);
        }
    }
}

#[test]
fn the_donuts_quasi_static_g_matches_its_slow_dynamic_g() {
    use metagrain::experiment::Mode;
    // Quasi-static: proximal increments, no inertia, no damping.
    let mut qs = SimulationParams::new(Design::DONUT, 1, 1);
    qs.mode = Mode::QUASI_STATIC;
    let q = simulate(&qs, &mut |_| {}).expect("quasi-static run");
    // Dynamic, slow enough to be quasi-static: the viscous stress
    // beta G gamma_dot of the protocol's beta = 1e-3 s at Vx = 0.1 m/s is
    // about 1.7 kPa, 10 % of the elastic stress at gamma = 3 %, and it
    // follows the tangent stiffness; beta and Vx ten times smaller make it 100 times smaller.
    let mut dy = SimulationParams::new(Design::DONUT, 1, 1);
    dy.damping.beta_s = 1e-4;
    dy.protocol.shear_speed_m_s = 0.01;
    let d = simulate(&dy, &mut |_| {}).expect("dynamic run");
    let rel = (q.g_pa - d.g_pa).abs() / d.g_pa;
    assert!(
        rel < 0.015,
        "quasi-static G {} Pa, slow dynamic G {} Pa: {rel}",
        q.g_pa,
        d.g_pa
    );
    // The same compression.
    let dc = (q.compression_strain - d.compression_strain).abs() / d.compression_strain;
    assert!(
        dc < 5e-3,
        "compression {} vs {}",
        q.compression_strain,
        d.compression_strain
    );
    // The regularisation is torque-free at convergence: its moment is recorded and small.
    let lx = qs.layout().unwrap().width_m();
    let fx_r = q.g_pa * lx * qs.protocol.gamma_max * qs.radius_m;
    assert!(q.max_regularisation_moment > 0.0, "the moment is recorded");
    assert!(
        q.max_regularisation_moment < 1e-3 * fx_r,
        "moment {} N m/m",
        q.max_regularisation_moment
    );
    assert!(!q.flags.contains(&Flag::RegularisationMoment));
    assert!(q.valid || q.flags == [Flag::PoorFit], "{:?}", q.flags);
    assert!(q
        .curve
        .iter()
        .all(|r| r.stage == "compression" || r.proximal_iterations >= 1));
    // The protocol's dynamic G is lower by the viscous stress: stated in the README.
    let protocol = simulate(&SimulationParams::new(Design::DONUT, 1, 1), &mut |_| {}).unwrap();
    let viscous = (q.g_pa - protocol.g_pa) / q.g_pa;
    assert!(
        (0.05..0.2).contains(&viscous),
        "protocol dynamic G {} Pa vs quasi-static {} Pa",
        protocol.g_pa,
        q.g_pa
    );
}

#[test]
fn a_quasi_static_peanut_at_high_friction_matches_its_slow_dynamic_g() {
    // One peanut at mu = 0.5, coarse, sheared to 1.2 %: the slow dynamic
    // run (beta = 1e-4 s, Vx = 0.01 m/s; 0.6545 MPa, and 0.6556 at ten
    // times slower still) is the quasi-static limit. Quasi-statically each
    // increment's proximal repetitions are one backward-Euler step of the
    // friction law (they commit trial forces): measured 0.6487 MPa, 0.9 %
    // below. With each repetition committing its return-mapped forces, a
    // friction step of its own (versions 6 to 10), 0.6240 (4.7 % below;
    // five N_lobe=2 grains at mu 0.5: 42 % below).
    use metagrain::experiment::Mode;
    let mut p = peanuts(1, 1, true);
    p.contact.friction = 0.5;
    let mut slow = p.clone();
    slow.damping.beta_s = 1e-4;
    slow.protocol.shear_speed_m_s = 0.01;
    let d = simulate(&slow, &mut |_| {}).expect("slow dynamic run");
    p.mode = Mode::quasi_static(24);
    let q = simulate(&p, &mut |_| {}).expect("quasi-static run");
    let rel = (q.g_pa - d.g_pa).abs() / d.g_pa;
    assert!(
        rel < 0.02,
        "quasi-static G {} Pa against slow dynamic {} Pa: {rel:.3}",
        q.g_pa,
        d.g_pa
    );
    assert!(q.fit_r2 > 0.99, "R^2 {}", q.fit_r2);
}

#[test]
fn a_failed_quasi_static_increment_is_cut_back_and_equals_two_half_increments() {
    // Five donuts, coarse, sheared in 2 strain increments with a Newton
    // limit of 15 iterations, which the first increment's solve exceeds and
    // a half increment does not: the increment is redone as two halves from
    // the restored state. Those are exactly the first two increments of a
    // run in 4 (same states, same predictors; it needs no cut): F_x at
    // gamma = 1.5 % agrees to round-off (measured: to the last digit), so
    // the cut-back restores everything a step changes.
    use metagrain::experiment::Mode;
    let mut p = SimulationParams::new(Design::DONUT, 2, 3);
    p.mesh.size_m = 1e-3;
    p.newton.max_iterations = 15;
    let run = |n: usize| {
        let mut q = p.clone();
        q.mode = Mode::quasi_static(n);
        simulate(&q, &mut |_| {}).expect("quasi-static run")
    };
    let (two, four) = (run(2), run(4));
    let shear = |o: &metagrain::experiment::Outcome| -> Vec<(f64, f64, usize)> {
        o.curve
            .iter()
            .filter(|r| r.stage == "shear")
            .map(|r| (r.gamma, r.fx, r.cuts))
            .collect()
    };
    let (a, b) = (shear(&two), shear(&four));
    assert!(a[0].2 >= 1, "the first of two increments was not cut: {a:?}");
    assert!(b.iter().all(|r| r.2 == 0), "{b:?}");
    assert!(
        (a[0].0 - b[1].0).abs() < 1e-12 && (a[0].1 - b[1].1).abs() <= 1e-9 * b[1].1.abs(),
        "{a:?} against {b:?}"
    );
}

#[test]
fn a_quasi_static_packing_reaches_the_dynamic_compression_and_a_sound_shear() {
    // Five donuts, quasi-static: the compression reaches the same static
    // equilibrium as the dynamic one (which ends on the equilibrium
    // criterion; measured 1.9759e-2 against 1.9822e-2, 0.3 %), the shear
    // gives a finite positive G with every increment converged (the
    // regularisation's moment recorded and small against F_x R) and no
    // penetration beyond tolerance. Coarse mesh, 1.2 % shear.
    use metagrain::experiment::Mode;
    let mut qs = SimulationParams::new(Design::DONUT, 2, 3);
    qs.mesh.size_m = 1e-3;
    qs.protocol.gamma_max = 0.012;
    let dynamic = simulate(&qs, &mut |_| {}).expect("dynamic run");
    qs.mode = Mode::quasi_static(24);
    let q = simulate(&qs, &mut |_| {}).expect("quasi-static run");
    let dc = (q.compression_strain - dynamic.compression_strain).abs() / dynamic.compression_strain;
    assert!(
        dc < 1e-2,
        "compression {} against {}",
        q.compression_strain,
        dynamic.compression_strain
    );
    assert!(q.g_pa.is_finite() && q.g_pa > 0.0, "G = {}", q.g_pa);
    assert!(!q.flags.contains(&Flag::RegularisationMoment), "{:?}", q.flags);
    assert!(!q.flags.contains(&Flag::PenetrationExceeded), "{:?}", q.flags);
    assert!(q.curve.iter().filter(|r| r.stage == "shear").count() == 24);
    // The Newton iterates of one active set are mixed (Anderson, version
    // 14): 6688 Newton iterations here, against 8780 unmixed (version 13).
    assert!(
        q.newton_iterations < 7500,
        "{} Newton iterations: is the quasi-static mixing working? (6688 at version 14, 8780 without it)",
        q.newton_iterations
    );
}

#[test]
fn contacts_obey_coulombs_law_and_both_stick_and_slide() {
    // One donut at mu = 0.5, sheared: at every step every node contact has
    // |tau| <= mu lambda; a sliding one sits on the cone, a sticking one's
    // elastic trial force lies inside it. Both states occur. The law holds
    // within the hysteresis of the frozen stick/slip states: 0.2 % of
    // mu lambda, or what the Newton tolerance (1e-7 h) resolves of a
    // tangential force, 10 eps_t l tol h = 6.2e-3 N/m (half a percent of
    // mu P l, the friction of a boundary node under the pressure P).
    let mu = 0.5;
    let resolved = 10.0 * 0.01 * 1000.0 * 5e6 / 5e-4 * 1.25e-4 * 1e-7 * 5e-4;
    let mut p = SimulationParams::new(Design::DONUT, 1, 1);
    p.contact.friction = mu;
    p.protocol.gamma_max = 0.01;
    let (mut stick, mut slip) = (0usize, 0usize);
    let mut worst: f64 = 0.0;
    simulate(&p, &mut |pr| {
        for c in pr.contacts {
            let cap = mu * c.lambda.max(0.0);
            let scale = cap.max(1e-6);
            worst = worst.max((c.tau.abs() - cap - resolved) / scale);
            if c.stick {
                stick += 1;
                assert!(
                    c.trial.abs() <= cap * (1.0 + 2e-3) + resolved,
                    "stick outside the cone: {} > {cap}",
                    c.trial
                );
                assert!(
                    (c.tau - c.trial).abs() <= 1e-9 * scale + 1e-12,
                    "a sticking force is its trial force"
                );
            } else {
                slip += 1;
                assert!(
                    (c.tau.abs() - cap).abs() <= 1e-6 * scale,
                    "slip off the cone: |{}| vs {cap}",
                    c.tau
                );
                // Within the hysteresis of the frozen stick/slip states (what the Newton tolerance resolves).
                assert!(
                    c.trial.abs() >= cap * (1.0 - 2e-3) - resolved,
                    "slip inside the cone: {} < {cap}",
                    c.trial
                );
            }
        }
    })
    .expect("the run completes");
    // Within the hysteresis of the frozen stick/slip states (what the Newton tolerance resolves).
    assert!(worst <= 2e-3, "|tau| beyond mu lambda by {worst}");
    assert!(stick > 0 && slip > 0, "stick {stick}, slip {slip}");
}

#[test]
fn five_donuts_at_the_highest_friction_complete_with_a_finite_result() {
    // mu = 0.9 (PROTOCOL.md's highest): the Newton solves with sliding
    // friction converge only linearly near the solution; the run must
    // complete with finite numbers, flagged at most for its large strains.
    let mut p = SimulationParams::new(Design::DONUT, 2, 3);
    p.contact.friction = 0.9;
    let o = simulate(&p, &mut |_| {}).expect("the run completes");
    assert!(
        o.g_pa.is_finite() && o.g_pa > 0.5e6 && o.g_pa < 2e6,
        "G = {} Pa",
        o.g_pa
    );
    assert!(o.fit_r2 > 0.99, "R^2 {}", o.fit_r2);
    assert!(o.anisotropy.is_finite() && o.max_strain.is_finite());
    assert!(o.flags.iter().all(|f| *f == Flag::BeyondSmallStrain), "{:?}", o.flags);
    assert!(o.curve.iter().all(|r| r.max_penetration_rel < 0.02));
}

#[test]
fn a_high_friction_packing_that_used_to_stall_completes() {
    // Five N = 4, A = 0.16 grains at mu = 0.5, seed 1: a contact unloading
    // within a Newton solve kept its frozen stick force until it opened and
    // then dropped it, a jump that stalled Newton at shear step 11. Its
    // stick force is now held within 1.5 mu lambda (contact::STICK_CAP).
    let mut p = SimulationParams::new(Design::new(4, 0.16).unwrap(), 2, 3);
    p.contact.friction = 0.5;
    p.orientation = metagrain::geometry::OrientationProtocol::Random { seed: 1 };
    let o = simulate(&p, &mut |_| {}).expect("the run completes");
    assert!(
        o.g_pa.is_finite() && o.g_pa > 0.3e6 && o.g_pa < 1.0e6,
        "G = {} Pa",
        o.g_pa
    );
    assert!(o.fit_r2 > 0.99, "R^2 {}", o.fit_r2);
}

/// `G` from the condensed (fast) path and from the direct reference path
/// (the global sparse system factored every Newton iteration, every
/// compliance product a solve) with otherwise equal parameters.
/// `G` of the condensed and the direct path, and their Newton iterations.
fn both_paths(mut p: SimulationParams) -> (f64, f64, usize, usize) {
    use metagrain::experiment::LinearSolver;
    p.newton.linear_solver = LinearSolver::Condensed;
    let fast = simulate(&p, &mut |_| {}).expect("condensed run");
    p.newton.linear_solver = LinearSolver::Direct;
    let direct = simulate(&p, &mut |_| {}).expect("direct run");
    assert!(fast.g_pa.is_finite() && fast.g_pa > 0.0, "G = {}", fast.g_pa);
    (fast.g_pa, direct.g_pa, fast.newton_iterations, direct.newton_iterations)
}

fn peanuts(columns: usize, rows: usize, coarse: bool) -> SimulationParams {
    let mut p = SimulationParams::new(Design::new(2, 0.16).unwrap(), columns, rows);
    if coarse {
        p.mesh.size_m = 1e-3;
        p.protocol.gamma_max = 0.012;
    }
    p
}

#[test]
fn the_condensed_and_the_direct_solver_give_the_same_g_on_one_and_five_grains() {
    // Up to version 17 one peanut was compared at the default tolerance
    // (8e-13 apart) and five coarse ones at 1e-8 h (1.1e-7; at the default
    // 1e-7 h the paths' iterates differ within the tolerance and the
    // compression amplified that to 1.6e-6 in G). Since version 18 the
    // compression steps at twice the shear's time step (below mu = 0.05;
    // version 19: four times, at every friction), where such differences grow further through a small packing's
    // compression (one peanut, rolling almost freely between the platens:
    // 1e-6 of F_y at step 20, 2e-4 at step 140 at 1e-8 h, the compressions
    // ending at other steps, G 1.4e-4 apart at 1e-7 and 1e-8 h; five
    // coarse peanuts 1e-4 at 1e-8 h). At 1e-10 h the two stay within 3e-8
    // of F_y through one peanut's compression and end it at the same step:
    // both packings are compared there, the linear algebra and not two
    // paths. Measured: 1.9e-10 (one peanut), 5.7e-10 (five), 6.0e-7 (one
    // at mu = 0.5, the non-symmetric system through LU, at the default
    // tolerance); version 19: 1.7e-10, 2.8e-10 and 4.1e-8. Since version
    // 21 the compression is solved to ten times the tolerance below mu =
    // 0.05 by default (five coarse peanuts then 4.8e-8 apart): here it is
    // solved to the shear's.
    for (name, p, bound) in [
        (
            "one peanut",
            {
                let mut p = peanuts(1, 1, false);
                p.newton.tolerance_rel = 1e-10;
                p.newton.compression_factor = Some(1.0);
                p
            },
            1e-8,
        ),
        (
            "five peanuts, coarse",
            {
                let mut p = peanuts(2, 3, true);
                p.newton.tolerance_rel = 1e-10;
                p.newton.compression_factor = Some(1.0);
                p
            },
            1e-8,
        ),
        (
            "one peanut at mu = 0.5",
            {
                let mut p = peanuts(1, 1, true);
                p.contact.friction = 0.5;
                p
            },
            1e-6,
        ),
    ] {
        let (fast, direct, its_fast, its_direct) = both_paths(p);
        let rel = (fast - direct).abs() / direct.abs();
        println!("{name}: condensed G {fast} against direct {direct}: {rel:.2e}");
        assert!(
            rel < bound,
            "{name}: condensed G {fast} against direct {direct}: {rel:.2e}"
        );
        // The same tangent: the direct path factors the friction coupling
        // of sliding contacts exactly (LU of the global system), the
        // condensed one, below mu = 0.05, by C's Cholesky factorisation and
        // one step of refinement. Measured: 642 against 637 iterations on
        // one peanut, 844 against 844 on five (870 against 871 at version
        // 11, at 1e-7 h); with the coupling left out
        // the condensed path needs 860 on one peanut. Since version 17 a
        // step's later iterations on the condensed path solve through the
        // kept factorisation of C, a tangent a little off: one peanut 559
        // against 549, five 787 against 778, one at mu = 0.5 458 against
        // 445 (2.9 %); version 18, at 1e-10 h: one peanut 702 against 694,
        // five 938 against 907 (3.4 %); version 19 (the compression's four
        // times longer steps, more iterations each, where the kept C serves
        // more of them): 567 against 559, 754 against 720 (4.7 %).
        let dits = its_fast.abs_diff(its_direct) as f64 / its_direct as f64;
        println!("{name}: condensed {its_fast} Newton iterations against direct {its_direct}");
        assert!(
            dits < 0.06,
            "{name}: condensed {its_fast} Newton iterations against direct {its_direct}"
        );
    }
    // Quasi-static: the rigid modes' lowered regularisation, a rank-3
    // update of the condensed compliance on one path and Woodbury on the
    // direct path's global system. Each increment's proximal iteration
    // stops once the regularisation force is within a fraction of the
    // load, so the equilibrium is settled to that, not to round-off: at
    // mu = 0.5 the two paths' G differ by 1.05e-4 at the default 1e-5
    // (version 11; 1.1e-5 to 2e-5 at versions 6 to 10, whose repetitions
    // each committed their friction forces) and by 3.6e-5 at 1e-6, the
    // tolerance taken here. At mu = 0.001 a peanut rolls almost freely
    // between the platens and its compression ends in another rolled
    // position on either path (G 5e-4 apart): not a comparison of the
    // linear algebra.
    let mut p = peanuts(1, 1, true);
    p.contact.friction = 0.5;
    p.mode = metagrain::experiment::Mode::quasi_static(24);
    if let metagrain::experiment::Mode::QuasiStatic {
        proximal_tolerance_rel, ..
    } = &mut p.mode
    {
        *proximal_tolerance_rel = 1e-6;
    }
    let (fast, direct, _, _) = both_paths(p);
    let rel = (fast - direct).abs() / direct.abs();
    assert!(
        rel < 1e-4,
        "one peanut, quasi-static, mu = 0.5: condensed G {fast} against direct {direct}: {rel:.2e}"
    );
}

#[test]
fn a_dynamic_step_starts_from_the_last_steps_increments() {
    // The predictor of a dynamic step is the last step's boundary
    // increments (MODEL_VERSION 16): the shear moves the boundary at a
    // nearly steady rate, so a shear step mostly converges in one Newton
    // iteration. Measured on five coarse peanuts: 1.30 iterations a step
    // and 59 of 108 shear steps in one; with the forces-held predictor of
    // version 15, 1.68 and 10 of 108.
    // At the shear's time step throughout (the compression's longer
    // steps of version 18 need more iterations each: 1.76 a step, 56 of
    // 108 shear steps in one).
    let mut p = peanuts(2, 3, true);
    p.protocol.compression_dt_factor = Some(1.0);
    let o = simulate(&p, &mut |_| {}).expect("five coarse peanuts");
    let per_step = o.newton_iterations as f64 / o.steps as f64;
    assert!(per_step < 1.45, "{per_step:.3} Newton iterations a step");
    let shear: Vec<_> = o.curve.iter().filter(|r| r.stage == "shear").collect();
    let one = shear.iter().filter(|r| r.newton_iterations == 1).count();
    assert!(
        one * 10 >= shear.len() * 4,
        "{one} of {} shear steps in one Newton iteration",
        shear.len()
    );
}

#[test]
#[ignore = "heavy: the direct path on 39 grains takes about 9 minutes"]
fn the_condensed_and_the_direct_solver_give_the_same_g_on_39_grains() {
    // Coarse mesh, 1.2 % shear. Since MODEL_VERSION 9 the two paths' Newton
    // iterates differ by more than round-off: the friction coupling of
    // sliding contacts is in the tangent, factored exactly on the direct
    // path (LU of the global system) and by C's Cholesky factorisation and
    // one step of refinement (an error of order mu^2) on the condensed one.
    // At the default tolerance (1e-7 h) each step then converges to
    // another point within it, and friction's path dependence carries that
    // along: G 1.9e-6 apart (version 8, identical iterates: 2.6e-8).
    // Converged to 1e-9 h the two solve the same discrete model within
    // 1e-6 (passes; 520 s for the two runs on this 2-core machine). The
    // compression too (since version 21 it is solved to ten times the
    // tolerance at low friction by default: there the two paths' `G` were
    // 1.03e-6 apart).
    let mut p = peanuts(6, 7, true);
    p.newton.tolerance_rel = 1e-9;
    p.newton.compression_factor = Some(1.0);
    let (fast, direct, _, _) = both_paths(p);
    let rel = (fast - direct).abs() / direct.abs();
    println!("39 peanuts at 1e-9 h: condensed G {fast} against direct {direct}: {rel:.2e}");
    assert!(rel < 1e-6, "condensed G {fast} against direct {direct}: {rel:.2e}");
}

/// Compression steps, the platen's lowest position during the compression
/// and its position at the end of it, of a dynamic run of `p`.
fn compression_path(p: &SimulationParams) -> (usize, f64, f64, metagrain::experiment::Outcome) {
    let (mut steps, mut lowest, mut last) = (0, 0.0f64, 0.0);
    let o = simulate(p, &mut |pr| {
        if pr.stage == "compression" {
            steps += 1;
            lowest = lowest.min(pr.scene.platen.y);
            last = pr.scene.platen.y;
        }
    })
    .expect("the run completes");
    (steps, lowest, last, o)
}

#[test]
fn the_platen_dashpot_damps_the_packings_vertical_mode_and_moves_no_equilibrium() {
    // The dashpot is a fraction of critical damping of the packing's
    // fundamental vertical mode, whose mass is the platen's plus half the
    // grains' (39 grains: 7 disks of platen, 25 of grains). At the critical
    // ratio the platen comes down without overshoot (it did overshoot by 5 %
    // of its travel on 137 peanuts at version 11, which took the platen's
    // mass alone); at the default half of critical it overshoots little and
    // the hold ends sooner than with version 11's dashpot, emulated here by
    // the ratio 0.5 sqrt(m_p / (m_p + m_g / 2)). Measured (coarse mesh,
    // version 13): overshoot 0 (critical), 0.56 % (default, 515 compression
    // steps) and 6.8 % (version 11, 610 steps) of the travel; compression
    // strains within 0.21 % of each other, and each compression ending
    // with the packing's force on the platen within 1e-4 of the load (at
    // version 12, before the force balance was an equilibrium criterion,
    // the third run stopped at a turning point of its ringing after 430
    // steps, 0.34 % out of balance and 0.7 % less compressed).
    let mut p = peanuts(6, 7, true);
    p.protocol.gamma_max = 0.0051;
    let (m_p, m_g): (f64, f64) = (7.0, 39.0 * 0.64);
    let mut runs = Vec::new();
    for ratio in [0.5, 1.0, 0.5 * (m_p / (m_p + 0.5 * m_g)).sqrt()] {
        p.protocol.platen_damping_ratio = ratio;
        let (steps, lowest, last, o) = compression_path(&p);
        assert!(!o.flags.contains(&Flag::NotEquilibrated), "{:?}", o.flags);
        let load = p.protocol.pressure_pa * p.layout().unwrap().width_m();
        let end = o
            .curve
            .iter()
            .rfind(|r| r.stage == "compression")
            .expect("a compression");
        assert!(
            (end.fy + load).abs() <= 1e-4 * load,
            "ratio {ratio}: the compression ends {:e} of the load out of balance",
            (end.fy + load).abs() / load
        );
        let overshoot = (last - lowest) / -last;
        eprintln!(
            "ratio {ratio:.3}: {steps} compression steps, overshoot {overshoot:.2e}, strain {:.5e}",
            o.compression_strain
        );
        runs.push((steps, overshoot, o.compression_strain));
    }
    let [default, critical, v11] = [runs[0], runs[1], runs[2]];
    assert!(critical.1 < 1e-3, "critical damping overshoots by {:e}", critical.1);
    assert!(
        default.1 < 0.02 && v11.1 > 0.04,
        "overshoots {:e} (default), {:e} (version 11)",
        default.1,
        v11.1
    );
    assert!(
        default.0 < v11.0,
        "{} compression steps against version 11's {}",
        default.0,
        v11.0
    );
    let strains: Vec<f64> = runs.iter().map(|r| r.2).collect();
    let (lo, hi) = strains
        .iter()
        .fold((f64::MAX, 0.0f64), |(l, h), &s| (l.min(s), h.max(s)));
    assert!(hi - lo < 5e-3 * lo, "compression strains {strains:?}");
}

#[test]
fn the_compression_at_four_times_the_time_step_reaches_the_same_packing() {
    // Version 19: the dynamic compression steps at four times the shear's
    // time step (its own factorisation of the design) by Newmark's rule
    // with gamma_N = 0.6; its ramp, dashpot and equilibrium criteria are
    // the same, and so is the equilibrium it ends in, to the path's
    // sensitivity: against the compression at the shear's step and rule
    // (version 17's). Measured: one donut 335 -> 85 compression steps,
    // strains 5.1e-5 apart, G 6.6e-6; five peanuts (default mesh) 345 ->
    // 90, 7.6e-5 and 6.8e-5. At four times the step by average
    // acceleration the donut's compression does not come to rest within the
    // hold (its grains' stiff modes alternate from step to step, undamped).
    use metagrain::experiment::{run_with, DesignData};
    use std::sync::Arc;
    for (name, p) in [
        ("one donut", SimulationParams::new(Design::DONUT, 1, 1)),
        ("five peanuts", peanuts(2, 3, false)),
    ] {
        let design = Arc::new(DesignData::build(&p).expect("design"));
        assert!(
            design.compression.is_some(),
            "{name}: one factorisation for the compression"
        );
        let mut at_dt = p.clone();
        at_dt.protocol.compression_dt_factor = Some(1.0);
        at_dt.protocol.compression_gamma_n = Some(0.5);
        let (steps_4, _, _, o4) = compression_path(&p);
        let (steps_1, _, _, o1) = compression_path(&at_dt);
        let strain = (o4.compression_strain - o1.compression_strain).abs() / o1.compression_strain;
        let g = (o4.g_pa - o1.g_pa).abs() / o1.g_pa;
        eprintln!("{name}: {steps_1} -> {steps_4} compression steps, strain {strain:.1e} apart, G {g:.1e}");
        assert!(
            steps_4 * 10 <= steps_1 * 4,
            "{name}: {steps_1} -> {steps_4} compression steps"
        );
        // Each ends once the packing's force is within 1e-4 of the load (and
        // the platen and grains at rest), on its way down the creep tail.
        assert!(strain < 5e-4, "{name}: compression strains {strain:.1e} apart");
        assert!(
            g < 2e-4,
            "{name}: G {} against {} at the shear's step: {g:.1e}",
            o4.g_pa,
            o1.g_pa
        );
        assert!(!o4.flags.contains(&Flag::NotEquilibrated), "{name}: {:?}", o4.flags);
        // Data factorised for other parameters are refused, not used.
        let other = Arc::new(DesignData::build(&at_dt).expect("design"));
        assert!(other.compression.is_none());
        let err = run_with(&p, other, &mut |_| {}).expect_err("refused").to_string();
        assert!(err.contains("the compression steps with"), "{err}");
        let mut other_rule = p.clone();
        other_rule.protocol.compression_gamma_n = Some(0.5);
        let other = Arc::new(DesignData::build(&other_rule).expect("design"));
        let err = run_with(&p, other, &mut |_| {}).expect_err("refused").to_string();
        assert!(err.contains("the compression steps with"), "{err}");
        let mut other_dt = p.clone();
        other_dt.mode = metagrain::experiment::Mode::Dynamic { dt_s: 2e-5 };
        let other = Arc::new(DesignData::build(&other_dt).expect("design"));
        let err = run_with(&p, other, &mut |_| {}).expect_err("refused").to_string();
        assert!(err.contains("the shear steps with"), "{err}");
    }
    // Without the rule's damping the long steps do not settle, solved to
    // the shear's tolerance (out of balance by 1.7e-4 of the load after
    // the whole hold). At the default ten times that tolerance (model
    // version 21) this donut does settle, in 200 steps.
    let mut average = SimulationParams::new(Design::DONUT, 1, 1);
    average.protocol.compression_gamma_n = Some(0.5);
    average.newton.compression_factor = Some(1.0);
    let o = simulate(&average, &mut |_| {}).expect("the run completes");
    assert!(o.flags.contains(&Flag::NotEquilibrated), "{:?}", o.flags);
    // Four times the shear's step, at most 1.6e-4 s unless dt is longer, at
    // every friction (at the default pressure).
    let mut p = peanuts(1, 1, true);
    for (dt, compression) in [
        (2e-5, 8e-5),
        (4e-5, 1.6e-4),
        (6e-5, 1.6e-4),
        (1e-4, 1.6e-4),
        (2e-4, 2e-4),
    ] {
        p.mode = metagrain::experiment::Mode::Dynamic { dt_s: dt };
        assert_eq!(p.compression_dt_s(), Some(compression), "dt {dt}");
    }
    // Above 10 kPa a factor smaller in proportion to the pressure, at least 1.
    p.mode = metagrain::experiment::Mode::Dynamic { dt_s: 4e-5 };
    for (pa, compression) in [(1e3, 1.6e-4), (2e4, 8e-5), (1e5, 4e-5), (1e6, 4e-5)] {
        p.protocol.pressure_pa = pa;
        assert_eq!(p.compression_dt_s(), Some(compression), "P {pa}");
    }
    p.mode = metagrain::experiment::Mode::Dynamic { dt_s: 2e-4 };
    p.protocol.compression_dt_factor = Some(3.0);
    assert_eq!(p.compression_dt_s(), Some(3.0 * 2e-4), "the factor as given");
    p.mode = metagrain::experiment::Mode::quasi_static(20);
    assert_eq!(p.compression_dt_s(), None);
    let mut p = peanuts(1, 1, true);
    p.contact.friction = 0.9;
    assert_eq!(p.compression_dt_s(), Some(1.6e-4));
    assert_eq!(p.compression_gamma_n(), 0.6);
    assert!(DesignData::build(&p).expect("design").compression.is_some());
    // Values out of range are refused before any work, by name.
    p.protocol.compression_dt_factor = Some(0.0);
    let err = simulate(&p, &mut |_| {}).expect_err("refused").to_string();
    assert!(
        err.contains("compression_dt_factor") && err.contains("[0.1, 10]"),
        "{err}"
    );
    p.protocol.compression_dt_factor = None;
    for gamma in [0.4, 1.5, f64::NAN] {
        p.protocol.compression_gamma_n = Some(gamma);
        let err = simulate(&p, &mut |_| {}).expect_err("refused").to_string();
        assert!(err.contains("compression_gamma_n") && err.contains("[0.5, 1]"), "{err}");
    }
}
