//! Stability at the extremes (issue: the speed-accuracy trade): nearly
//! circular voids, pressures over three decades, the extreme design on 39
//! grains, 137 grains. Every run ends with a result that is valid or
//! flagged with its reason, never a NaN or a Newton failure without a
//! diagnostic. The heavy ones are ignored by default and run with
//! `cargo test --release --test stability -- --ignored` (README, "Stability").

use metagrain::experiment::{simulate, Mode, Outcome, SimulationParams};
use metagrain::geometry::{CellLayout, Design, DEFAULT_RADIUS_M};

fn run(design: Design, n_grains: usize, pressure_pa: f64) -> Result<Outcome, metagrain::Error> {
    let l = CellLayout::named(n_grains, DEFAULT_RADIUS_M).unwrap();
    let mut p = SimulationParams::new(design, l.columns, l.rows);
    p.protocol.pressure_pa = pressure_pa;
    simulate(&p, &mut |_| {})
}

/// A run that ended: every number finite, and valid or flagged with reasons.
fn sound_or_flagged(o: &Outcome, what: &str) {
    assert!(
        o.compression_strain.is_finite() && o.max_strain.is_finite() && o.anisotropy.is_finite(),
        "{what}: non-finite measurement"
    );
    if o.valid {
        assert!(o.g_pa.is_finite() && o.g_pa > 0.0, "{what}: valid with G = {}", o.g_pa);
        assert!(o.flags.is_empty(), "{what}");
    } else {
        assert!(!o.flags.is_empty(), "{what}: invalid without a reason");
        assert!(o.g_pa.is_finite() || o.g_pa.is_nan(), "{what}");
    }
}

/// A run of a packing whose voids cross themselves: not valid, flagged void
/// self-contact at a strain above 30 %, and without `G` if it collapsed.
fn broken_and_flagged(o: &Outcome) {
    use metagrain::experiment::Flag;
    assert!(!o.valid, "{:?}", o.flags);
    assert!(
        o.flags.contains(&Flag::VoidSelfContact) && o.max_strain > 0.3,
        "flags {:?}, max strain {}",
        o.flags,
        o.max_strain
    );
    if o.flags.contains(&Flag::Collapsed) {
        assert!(o.g_pa.is_nan(), "collapsed with G = {}", o.g_pa);
    }
}

#[test]
fn a_nearly_circular_void_gives_g_tilde_near_one_and_tends_to_it_linearly() {
    let g0 = run(Design::DONUT, 1, 1e4).unwrap().g_pa;
    let g_tilde = |n: u32, a: f64| {
        let o = run(Design::new(n, a).unwrap(), 1, 1e4).unwrap();
        assert!(o.valid || o.g_pa.is_finite(), "N = {n}, A = {a}: {:?}", o.flags);
        o.g_pa / g0
    };
    // A = 0.02 R: within a few percent of the donut for every lobe number
    // (measured 0.985, 0.973, 0.962, 0.938 for 2, 6, 12, 42 lobes: the
    // corrugation thins the load-bearing wall, more so the more lobes).
    let mut last = 1.0;
    for n in [2, 6, 12, 42] {
        let g = g_tilde(n, 0.02);
        assert!((g - 1.0).abs() < 0.07, "N = {n}: G~ = {g}");
        assert!(g < last + 0.01, "N = {n}: G~ = {g} after {last}");
        last = g;
    }
    // Continuously: at 42 lobes the departure from 1 (well above the mesh's
    // 1 to 2 % noise) halves as A halves (measured 0.062, 0.029, 0.012).
    let d: Vec<f64> = [0.02, 0.01, 0.005].iter().map(|&a| 1.0 - g_tilde(42, a)).collect();
    for w in d.windows(2) {
        let ratio = w[1] / w[0];
        assert!((0.3..0.7).contains(&ratio), "departures {d:?}");
    }
}

/// Every run of a pressure sweep ends with an outcome, valid or flagged (a
/// packing that collapses under 1 MPa is flagged, not failed): version 19
/// as first made, its compression at four times the step at every
/// pressure, failed five donuts at 1 MPa in a compression step at a strain
/// of 26 %, before the collapse (hence the shorter step above 10 kPa).
fn pressure_sweep(n_grains: usize) {
    for design in [Design::DONUT, Design::new(2, 0.16).unwrap()] {
        for pa in [1e3, 1e4, 1e5, 1e6] {
            let what = format!("{} grains, {}, {pa:e} Pa", n_grains, design.label());
            match run(design, n_grains, pa) {
                Ok(o) => sound_or_flagged(&o, &what),
                Err(e) => panic!("{what}: failed where it should end flagged: {e}"),
            }
        }
    }
}

#[test]
fn every_run_of_a_pressure_sweep_on_one_grain_is_valid_or_flagged() {
    pressure_sweep(1);
}

#[test]
#[ignore = "heavy: 8 five-grain runs, about 20 s"]
fn every_run_of_a_pressure_sweep_on_five_grains_is_valid_or_flagged() {
    pressure_sweep(5);
}

#[test]
#[ignore = "heavy: 39 grains of the extreme design (23620 DOFs each)"]
fn the_extreme_design_on_39_grains_ends_valid_or_flagged() {
    let o = run(Design::new(42, 0.30).unwrap(), 39, 1e4).unwrap();
    sound_or_flagged(&o, "39 grains, N = 42, A = 0.30");
}

#[test]
#[ignore = "heavy: 137 peanuts, about 3 minutes"]
fn one_hundred_thirty_seven_grains_end_valid_or_flagged() {
    let o = run(Design::new(2, 0.16).unwrap(), 137, 1e4).unwrap();
    sound_or_flagged(&o, "137 peanuts");
    assert!(o.g_pa.is_finite() && o.g_pa > 0.0, "G = {}", o.g_pa);
}

/// A high-friction packing whose Newton solve once cycled (39 grains,
/// `N_lobe = 6`, `A = 0.16`, `mu_p = 0.9`, orientation seed 3: at shear step
/// 417 a frozen sticking contact crossed the stick cap in every trial and
/// the non-symmetric tangent's increments, 60 to 670 times the residual,
/// pointed along a nearly singular direction). With the symmetric tangent
/// taken for such an increment it runs through, and to the `G` another
/// path (the round-off of `MODEL_VERSION` 7) found: 0.908204 MPa.
#[test]
#[ignore = "heavy: 39 grains at mu 0.9, twice, about a minute"]
fn a_high_friction_packing_at_a_nearly_singular_tangent_runs_through() {
    let l = CellLayout::named(39, DEFAULT_RADIUS_M).unwrap();
    let mut p = SimulationParams::new(Design::new(6, 0.16).unwrap(), l.columns, l.rows);
    p.contact.friction = 0.9;
    p.orientation = metagrain::geometry::OrientationProtocol::Random { seed: 3 };
    let o = simulate(&p, &mut |_| {}).unwrap();
    sound_or_flagged(&o, "39 grains, N = 6, A = 0.16, mu 0.9, seed 3");
    // Flagged beyond small strain at the contacts (as at version 7), with a
    // G: 0.908204 MPa at versions 8 to 11, 0.906883 at version 12 (its
    // compression: the packing's own equilibrium, reached by another path),
    // 0.905878 at versions 13 to 15 (the narrower penalty band, the
    // compression held until the platen's force balances the load),
    // 0.911122 at version 16 (each step's Newton iteration from the last
    // step's increments: another state within the stick/slip hysteresis),
    // 0.911275 since version 17 (a step's later iterations through the
    // kept factorisation of C: another path within the tolerance).
    assert!(
        (o.g_pa / 0.911275e6 - 1.0).abs() < 1e-4,
        "G = {} Pa, flags {:?}",
        o.g_pa,
        o.flags
    );
    // Against the time step halved (an independent reference for which of
    // those states the protocol's step should find): 0.911376 MPa at
    // version 17, 0.911366 at version 16 and 0.911359 at version 15, so
    // version 17's G at the protocol's step is 1.1e-4 from it, version
    // 16's 2.7e-4, version 15's 6.0e-3.
    let Mode::Dynamic { dt_s } = p.mode else {
        unreachable!("the protocol's mode is dynamic")
    };
    p.mode = Mode::Dynamic { dt_s: dt_s / 2.0 };
    let half = simulate(&p, &mut |_| {}).unwrap();
    let rel = (o.g_pa / half.g_pa - 1.0).abs();
    assert!(
        rel < 5e-4,
        "G = {} Pa at dt, {} Pa at dt / 2: {rel:.2e}",
        o.g_pa,
        half.g_pa
    );
}

#[test]
#[ignore = "heavy: 39 grains of N = 11, A = 0.30, about a minute"]
fn a_packing_that_collapses_in_shear_ends_flagged() {
    // Seed 5 of this design failed with a Newton failure at shear step 282
    // up to version 11 (its residuals of centimetres: local strains of
    // 59 %, the voids crossing themselves). A shear step that fails on a
    // collapsed packing now ends the run flagged, with no G: so it did up
    // to version 16 (a strain of 58 %). Since version 17 (a step's later
    // iterations through the kept factorisation of C) every step of it
    // converges, along another path of the collapsing packing (a strain of
    // 42 %, the voids crossing themselves): the run ends with a G flagged
    // not valid (void self-contact, beyond small strain). Since version 18
    // (its compression at twice the time step) its compression runs out of
    // hold time unsettled and the shear collapses at its step 249 (a
    // strain of 60 %): flagged Collapsed, with no G. Since version 19 (its
    // compression at four times the step, Newmark's gamma_N = 0.6) it
    // collapses in its compression, at step 82 (a strain above 50 %):
    // flagged Collapsed, with no G. Either way the
    // run ends with an outcome, its G never reported as sound, and a
    // Collapsed run carries no G (the failing-step path itself was the
    // quasi-static check's below up to version 23).
    let l = CellLayout::named(39, DEFAULT_RADIUS_M).unwrap();
    let mut p = SimulationParams::new(Design::new(11, 0.30).unwrap(), l.columns, l.rows);
    p.orientation = metagrain::geometry::OrientationProtocol::Random { seed: 5 };
    let o = simulate(&p, &mut |_| {}).expect("the run ends with an outcome");
    sound_or_flagged(&o, "39 grains, N = 11, A = 0.30, seed 5");
    broken_and_flagged(&o);
}

#[test]
#[ignore = "heavy: five grains of N = 12, A = 0.30, quasi-static, about 20 s"]
fn a_quasi_static_packing_whose_voids_cross_ends_flagged() {
    // Up to version 14 this run failed: a proximal iteration that did not
    // settle at shear step 15 (halved three times), its voids crossing
    // themselves, so that without void self-contact the grains' walls had
    // lost their stiffness (the dynamic run of the same cell goes on and is
    // flagged void self-contact). From version 15 to 23 the step that
    // failed there ended the run flagged Collapsed, with no G. Since
    // version 24 (the contacts' geometry linearised in a quasi-static
    // solve) every increment converges, as in the dynamic run: the run
    // ends flagged not valid (void self-contact, beyond small strain at a
    // strain of 52 %, a poor fit), its G not reported as sound. Either way
    // the run ends with an outcome flagged void self-contact, and a
    // Collapsed run carries no G.
    let l = CellLayout::named(5, DEFAULT_RADIUS_M).unwrap();
    let mut p = SimulationParams::new(Design::new(12, 0.30).unwrap(), l.columns, l.rows);
    p.mode = metagrain::experiment::Mode::QUASI_STATIC;
    let o = simulate(&p, &mut |_| {}).expect("the run ends with an outcome");
    sound_or_flagged(&o, "five grains, N = 12, A = 0.30, quasi-static");
    broken_and_flagged(&o);
}
