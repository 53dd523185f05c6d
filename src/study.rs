//! `metagrain study accuracy`: what each numerical knob costs and buys;
//! `metagrain study presets`: `G~` at each named preset (and the other
//! candidate settings) against `accurate`, which defines the presets;
//! `metagrain study pressure`: `G` and `G~` over three decades of pressure.
//! One knob at a time is varied around the protocol's defaults (mesh size,
//! the void's resolution and the refinement's angle bound, element order, time step, compression time step, mode and quasi-static increments, frames
//! (fixed or co-rotational), penalty) for
//! a few designs and system sizes; each run's `G`, its difference from the
//! finest setting of that knob and its wall time are tabulated, and the
//! mesh levels give a Richardson estimate of the default mesh's
//! discretisation error.

use crate::error::Result;
use crate::experiment::{simulate, Mode, NumericalSettings, Preset, SimulationParams};
use crate::fem::ElementOrder;
use crate::geometry::{CellLayout, Design, DEFAULT_RADIUS_M};

/// One run of the study.
#[derive(Debug, Clone, serde::Serialize)]
pub struct StudyRun {
    /// Design label.
    pub design: String,
    /// Grains.
    pub n_grains: usize,
    /// The knob varied.
    pub knob: &'static str,
    /// Its value, as written in the table.
    pub level: String,
    /// Whether this level is the protocol's default.
    pub default: bool,
    /// `G` (Pa); `None` when the run produced none.
    pub g_pa: Option<f64>,
    /// DOFs of one grain's model; `None` when the run failed.
    pub dofs_per_grain: Option<usize>,
    /// `(G - G_finest) / G_finest` for this knob.
    pub rel_to_finest: Option<f64>,
    /// Valid (no flag).
    pub valid: bool,
    /// Flags, or the error.
    pub note: String,
    /// Wall time (s).
    pub wall_s: f64,
}

/// A Richardson estimate from the mesh levels.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Richardson {
    /// Design label.
    pub design: String,
    /// Grains.
    pub n_grains: usize,
    /// Observed order in `h`, when the three finest levels are in the
    /// asymptotic range (monotone, order in [0.5, 4]).
    pub order: Option<f64>,
    /// Extrapolated `G` (Pa), then.
    pub g_extrapolated_pa: Option<f64>,
    /// `(G(default h) - G_extrapolated) / G_extrapolated`, then.
    pub default_error_rel: Option<f64>,
    /// Spread `(max - min) / G(finest)` of the three finest levels: the
    /// error estimate when there is no asymptotic range.
    pub spread_rel: f64,
}

/// One level of a knob: its label, whether it is the default, and how it sets the parameters.
type Level = (String, bool, Box<dyn Fn(&mut SimulationParams)>);

/// The levels of a knob that is one number: `values` (the last the
/// finest), `default` marked, each labelled by `label` and set by `set`.
fn numeric(values: &[f64], default: f64, label: fn(f64) -> String, set: fn(&mut SimulationParams, f64)) -> Vec<Level> {
    values
        .iter()
        .map(|&v| {
            let f: Box<dyn Fn(&mut SimulationParams)> = Box::new(move |p| set(p, v));
            (label(v), v == default, f)
        })
        .collect()
}

/// The study's knobs and levels (the last of each is its finest).
fn levels() -> Vec<(&'static str, Vec<Level>)> {
    let mut knobs: Vec<(&'static str, Vec<Level>)> = Vec::new();
    knobs.push((
        "mesh size",
        numeric(
            &[1.0, 0.7, 0.5, 0.35, 0.25],
            0.5,
            |h| format!("{h} mm"),
            |p, h| p.mesh.size_m = h * 1e-3,
        ),
    ));
    // The void's own resolution (segments per lobe width at the default
    // size) and the refinement's angle bound: together they set how many
    // elements the fine void needs and how fast the mesh coarsens away
    // from it (the DOFs of the high lobe numbers).
    knobs.push((
        "void resolution",
        numeric(
            &[1.5, 2.0, 3.0, 4.5, 6.0],
            3.0,
            |r| format!("{r} a lobe width"),
            |p, r| p.mesh.lobe_resolution = r,
        ),
    ));
    knobs.push((
        "refinement angle",
        numeric(
            &[20.0, 24.0, 28.0, 30.0],
            28.0,
            |a| format!("{a} deg"),
            |p, a| p.mesh.refine_angle_deg = a,
        ),
    ));
    knobs.push((
        "element order",
        [(1u8, ElementOrder::Linear), (2, ElementOrder::Quadratic)]
            .into_iter()
            .map(|(k, o)| {
                let f: Box<dyn Fn(&mut SimulationParams)> = Box::new(move |p| p.order = o);
                (format!("P{k}"), k == 1, f)
            })
            .collect(),
    ));
    knobs.push((
        "time step",
        numeric(
            &[8e-5, 4e-5, 2e-5],
            4e-5,
            |dt| format!("{dt:e} s"),
            |p, dt| p.mode = Mode::Dynamic { dt_s: dt },
        ),
    ));
    // The dynamic compression's own step and rule (version 19: four times
    // the shear's, Newmark's gamma_N = 0.6), the shear's held at its
    // default; the finest level is the shear's step and rule.
    knobs.push((
        "compression time step",
        [(8.0, 0.6), (4.0, 0.6), (2.0, 0.6), (1.0, 0.6), (1.0, 0.5)]
            .into_iter()
            .map(|(k, gamma): (f64, f64)| {
                let f: Box<dyn Fn(&mut SimulationParams)> = Box::new(move |p| {
                    p.protocol.compression_dt_factor = Some(k);
                    p.protocol.compression_gamma_n = Some(gamma);
                });
                let label = if gamma == 0.5 {
                    format!("{k} dt, average acceleration")
                } else {
                    format!("{k} dt, gamma_N {gamma}")
                };
                (label, k == 4.0 && gamma == 0.6, f)
            })
            .collect(),
    ));
    let mut modes: Vec<Level> = vec![("dynamic".to_string(), true, Box::new(|_p: &mut SimulationParams| {}))];
    for n in [30usize, 60, 120] {
        modes.push((
            format!("quasi-static, {n} increments"),
            false,
            Box::new(move |p: &mut SimulationParams| p.mode = Mode::quasi_static(n)),
        ));
    }
    knobs.push(("mode", modes));
    // Not a numerical knob of the protocol's model but the model beyond it
    // (README, "Rotations"): the finest level is the co-rotational one at
    // the threshold that has converged `G`.
    knobs.push((
        "frames",
        [None, Some(1e-3), Some(1e-4)]
            .into_iter()
            .map(|t: Option<f64>| {
                let f: Box<dyn Fn(&mut SimulationParams)> = Box::new(move |p| p.corotation_threshold_rad = t);
                let label = match t {
                    None => "fixed (the protocol's)".to_string(),
                    Some(t) => format!("co-rotational, {t:e} rad"),
                };
                (label, t.is_none(), f)
            })
            .collect(),
    ));
    knobs.push((
        "penalty",
        numeric(
            &[300.0, 1000.0, 3000.0, 10000.0],
            1000.0,
            |e| format!("{e} E/h"),
            |p, e| p.contact.penalty_factor = e,
        ),
    ));
    knobs
}

/// The knobs of [`accuracy`], in the order it varies them.
pub fn knob_names() -> Vec<&'static str> {
    levels().into_iter().map(|(k, _)| k).collect()
}

/// Runs the study for `designs` on the cells of `sizes` (named grain
/// counts), over the knobs named in `knobs` (every knob if empty; an
/// error names an unknown one); `progress` is told of each run as it ends.
pub fn accuracy(
    designs: &[Design],
    sizes: &[usize],
    knobs: &[String],
    progress: &mut dyn FnMut(&StudyRun),
) -> Result<(Vec<StudyRun>, Vec<Richardson>)> {
    let names = knob_names();
    if let Some(bad) = knobs.iter().find(|k| !names.contains(&k.as_str())) {
        return Err(crate::error::Error::invalid(
            "--knobs",
            bad,
            format!("knob names, comma-separated: {}", names.join(", ")),
        ));
    }
    let mut runs = Vec::new();
    let mut rich = Vec::new();
    for &n in sizes {
        let layout = CellLayout::named(n, DEFAULT_RADIUS_M)?;
        for &design in designs {
            let chosen = levels()
                .into_iter()
                .filter(|(k, _)| knobs.is_empty() || knobs.iter().any(|w| w == k));
            for (knob, lv) in chosen {
                let mut these: Vec<StudyRun> = Vec::new();
                for (level, default, apply) in &lv {
                    let mut p = SimulationParams::new(design, layout.columns, layout.rows);
                    apply(&mut p);
                    let t0 = std::time::Instant::now();
                    let r = simulate(&p, &mut |_| {});
                    let wall_s = t0.elapsed().as_secs_f64();
                    let run = match r {
                        Ok(o) => StudyRun {
                            design: design.label(),
                            n_grains: n,
                            knob,
                            level: level.clone(),
                            default: *default,
                            g_pa: o.g_pa.is_finite().then_some(o.g_pa),
                            dofs_per_grain: Some(o.dofs_per_grain),
                            rel_to_finest: None,
                            valid: o.valid,
                            note: o.flags.iter().map(|f| format!("{f:?}")).collect::<Vec<_>>().join(", "),
                            wall_s,
                        },
                        Err(e) => StudyRun {
                            design: design.label(),
                            n_grains: n,
                            knob,
                            level: level.clone(),
                            default: *default,
                            g_pa: None,
                            dofs_per_grain: None,
                            rel_to_finest: None,
                            valid: false,
                            note: format!("failed: {e}"),
                            wall_s,
                        },
                    };
                    progress(&run);
                    these.push(run);
                }
                let finest = these.last().and_then(|r| r.g_pa);
                for r in &mut these {
                    r.rel_to_finest = match (r.g_pa, finest) {
                        (Some(g), Some(f)) if f != 0.0 => Some((g - f) / f),
                        _ => None,
                    };
                }
                if knob == "mesh size" {
                    // The three finest levels 0.5, 0.35, 0.25 mm.
                    let g: Vec<Option<f64>> = these.iter().rev().take(3).map(|r| r.g_pa).collect();
                    if let [Some(g3), Some(g2), Some(g1)] = g[..] {
                        let r = richardson([0.5, 0.35, 0.25], [g1, g2, g3]).filter(|r| (0.5..=4.0).contains(&r.0));
                        let (lo, hi) = (g1.min(g2).min(g3), g1.max(g2).max(g3));
                        rich.push(Richardson {
                            design: design.label(),
                            n_grains: n,
                            order: r.map(|r| r.0),
                            g_extrapolated_pa: r.map(|r| r.1),
                            default_error_rel: r.map(|r| (g1 - r.1) / r.1),
                            spread_rel: (hi - lo) / g3,
                        });
                    }
                }
                runs.extend(these);
            }
        }
    }
    Ok((runs, rich))
}

/// One run of a normalised study (`presets`, `pressure`): `G` and `G~`,
/// the design's `G` over the donut's in the same cell with the same
/// settings.
#[derive(Debug, Clone, serde::Serialize)]
pub struct NormalisedRun {
    /// What the row varies: a preset's name (or `candidate`), or the pressure.
    pub setting: String,
    /// The numerical settings (the preset studies) or `None`.
    pub settings: Option<NumericalSettings>,
    /// Pressure (Pa).
    pub pressure_pa: f64,
    /// Design label.
    pub design: String,
    /// Grains.
    pub n_grains: usize,
    /// `G` (Pa), when the run gave one.
    pub g_pa: Option<f64>,
    /// `G / G_donut` (same cell, settings and pressure), when both exist.
    pub g_tilde: Option<f64>,
    /// `(G~ - G~_accurate) / G~_accurate` (the preset study).
    pub rel_to_accurate: Option<f64>,
    /// Compression strain of the cell.
    pub compression_strain: Option<f64>,
    /// Largest strain in the cell.
    pub max_strain: Option<f64>,
    /// Valid (no flag).
    pub valid: bool,
    /// Flags, or the error.
    pub note: String,
    /// Wall time (s).
    pub wall_s: f64,
}

/// Runs every parameter set of `jobs` (one per core at a time, each on
/// one thread, in a fixed order of results), each labelled `(setting, settings, design label)`, and
/// fills in `G~` against the donut of the same setting and cell.
fn normalised(
    jobs: Vec<(String, Option<NumericalSettings>, SimulationParams)>,
    progress: &(dyn Fn(&NormalisedRun) + Sync),
) -> Vec<NormalisedRun> {
    let run_one = |(setting, settings, p): (String, Option<NumericalSettings>, SimulationParams)| {
        let t0 = std::time::Instant::now();
        let r = simulate(&p, &mut |_| {});
        let wall_s = t0.elapsed().as_secs_f64();
        let n_grains = p.layout().map_or(0, |l| l.n_grains());
        let mut run = NormalisedRun {
            setting,
            settings,
            pressure_pa: p.protocol.pressure_pa,
            design: p.design.label(),
            n_grains,
            g_pa: None,
            g_tilde: None,
            rel_to_accurate: None,
            compression_strain: None,
            max_strain: None,
            valid: false,
            note: String::new(),
            wall_s,
        };
        match r {
            Ok(o) => {
                run.g_pa = o.g_pa.is_finite().then_some(o.g_pa);
                run.compression_strain = Some(o.compression_strain);
                run.max_strain = Some(o.max_strain);
                run.valid = o.valid;
                run.note = o.flags.iter().map(|f| format!("{f:?}")).collect::<Vec<_>>().join(", ");
            }
            Err(e) => run.note = format!("failed: {e}"),
        }
        progress(&run);
        run
    };
    let n_jobs = jobs.len();
    let slots: Vec<std::sync::Mutex<Option<NormalisedRun>>> = (0..n_jobs).map(|_| Default::default()).collect();
    let queue = std::sync::Mutex::new(jobs.into_iter().enumerate());
    let threads = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .min(n_jobs.max(1));
    std::thread::scope(|sc| {
        for _ in 0..threads {
            sc.spawn(|| loop {
                let next = queue.lock().expect("queue").next();
                let Some((i, job)) = next else { break };
                *slots[i].lock().expect("slot") = Some(run_one(job));
            });
        }
    });
    let mut runs: Vec<NormalisedRun> = slots
        .into_iter()
        .map(|m| m.into_inner().expect("slot").expect("every job ran"))
        .collect();
    let donut = Design::DONUT.label();
    type Key = (String, Option<NumericalSettings>, usize, f64);
    let key = |r: &NormalisedRun| -> Key { (r.setting.clone(), r.settings, r.n_grains, r.pressure_pa) };
    let reference: Vec<(Key, Option<f64>)> = runs
        .iter()
        .filter(|r| r.design == donut)
        .map(|r| (key(r), r.g_pa))
        .collect();
    for r in &mut runs {
        let k = key(r);
        let g0 = reference.iter().find(|(rk, _)| *rk == k).and_then(|x| x.1);
        r.g_tilde = match (r.g_pa, g0) {
            (Some(g), Some(g0)) if g0 > 0.0 => Some(g / g0),
            _ => None,
        };
    }
    runs
}

/// The settings `study presets` compares: the three presets, then other
/// candidates for `fast` (cheaper or P2 on coarse meshes).
pub fn preset_candidates() -> Vec<(String, NumericalSettings)> {
    let mut c: Vec<(String, NumericalSettings)> = Preset::ALL
        .iter()
        .map(|p| (p.name().to_string(), p.settings()))
        .collect();
    let fast = Preset::Fast.settings();
    for (h, order) in [
        (1.0e-3, ElementOrder::Linear),
        (0.7e-3, ElementOrder::Linear),
        (0.35e-3, ElementOrder::Linear),
        (0.25e-3, ElementOrder::Linear),
        (2.0e-3, ElementOrder::Quadratic),
        (1.5e-3, ElementOrder::Quadratic),
        (1.0e-3, ElementOrder::Quadratic),
        (0.7e-3, ElementOrder::Quadratic),
    ] {
        let s = NumericalSettings {
            mesh_size_m: h,
            order,
            ..fast
        };
        if !c.iter().any(|(_, x)| *x == s) {
            c.push(("candidate".to_string(), s));
        }
    }
    c
}

/// One variant of a normalised study: its label, its numerical settings
/// (preset studies) and how it sets the parameters.
type Variant = (String, Option<NumericalSettings>, Box<dyn Fn(&mut SimulationParams)>);

/// The jobs of a normalised study: every variant for the donut and
/// `designs` on the cells of `sizes`, each checked before any runs.
fn study_jobs(
    designs: &[Design],
    sizes: &[usize],
    variants: &[Variant],
) -> Result<Vec<(String, Option<NumericalSettings>, SimulationParams)>> {
    let mut all = vec![Design::DONUT];
    all.extend(designs.iter().copied().filter(|d| *d != Design::DONUT));
    let mut jobs = Vec::new();
    for &n in sizes {
        let layout = CellLayout::named(n, DEFAULT_RADIUS_M)?;
        for (label, settings, apply) in variants {
            for &d in &all {
                let mut p = SimulationParams::new(d, layout.columns, layout.rows);
                apply(&mut p);
                p.validate()?;
                jobs.push((label.clone(), *settings, p));
            }
        }
    }
    Ok(jobs)
}

/// `G~` of `designs` (the donut added) on the cells of `sizes` at every
/// setting of [`preset_candidates`], and its difference from `accurate`'s.
pub fn presets(
    designs: &[Design],
    sizes: &[usize],
    progress: &(dyn Fn(&NormalisedRun) + Sync),
) -> Result<Vec<NormalisedRun>> {
    let variants: Vec<Variant> = preset_candidates()
        .into_iter()
        .map(|(name, settings)| -> Variant { (name, Some(settings), Box::new(move |p| settings.apply(p))) })
        .collect();
    let mut runs = normalised(study_jobs(designs, sizes, &variants)?, progress);
    let accurate: Vec<(usize, String, Option<f64>)> = runs
        .iter()
        .filter(|r| r.setting == Preset::Accurate.name())
        .map(|r| (r.n_grains, r.design.clone(), r.g_tilde))
        .collect();
    for r in &mut runs {
        let a = accurate
            .iter()
            .find(|(n, d, _)| *n == r.n_grains && *d == r.design)
            .and_then(|x| x.2);
        r.rel_to_accurate = match (r.g_tilde, a) {
            (Some(g), Some(a)) => Some((g - a) / a),
            _ => None,
        };
    }
    Ok(runs)
}

/// `G` and `G~` of `designs` (the donut added) on the cells of `sizes` at
/// each of `pressures` (Pa), the other parameters at their defaults.
pub fn pressure(
    designs: &[Design],
    sizes: &[usize],
    pressures: &[f64],
    progress: &(dyn Fn(&NormalisedRun) + Sync),
) -> Result<Vec<NormalisedRun>> {
    let variants: Vec<Variant> = pressures
        .iter()
        .map(|&pa| -> Variant {
            (
                format!("{pa:e} Pa"),
                None,
                Box::new(move |p| p.protocol.pressure_pa = pa),
            )
        })
        .collect();
    Ok(normalised(study_jobs(designs, sizes, &variants)?, progress))
}

/// Richardson extrapolation from three levels `h` (decreasing) and their
/// values: the order `p` of `G(h) = G* + C h^p` solved by bisection, and
/// `G*`. `None` when the differences are not monotone (outside the
/// asymptotic range).
pub fn richardson(h: [f64; 3], g: [f64; 3]) -> Option<(f64, f64)> {
    let (d1, d2) = (g[0] - g[1], g[1] - g[2]);
    if d1 == 0.0 || d2 == 0.0 || d1.signum() != d2.signum() {
        return None;
    }
    let target = d1 / d2;
    let f = |p: f64| (h[0].powf(p) - h[1].powf(p)) / (h[1].powf(p) - h[2].powf(p)) - target;
    let (mut lo, mut hi) = (0.1, 8.0);
    if f(lo).signum() == f(hi).signum() {
        return None;
    }
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if f(mid).signum() == f(lo).signum() {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let p = 0.5 * (lo + hi);
    let c = d2 / (h[1].powf(p) - h[2].powf(p));
    Some((p, g[2] - c * h[2].powf(p)))
}

#[cfg(test)]
mod tests {
    use super::{accuracy, knob_names, levels, richardson};

    /// Every knob has exactly one default level; the numeric knobs'
    /// labels, defaults and order (finest last) are as the tables print them.
    #[test]
    fn every_knob_has_one_default_and_its_levels_in_order() {
        for (knob, lv) in levels() {
            assert_eq!(lv.iter().filter(|l| l.1).count(), 1, "{knob}");
        }
        let of = |name: &str| -> Vec<(String, bool)> {
            let (_, lv) = levels().into_iter().find(|(k, _)| *k == name).expect("a knob");
            lv.into_iter().map(|(l, d, _)| (l, d)).collect()
        };
        let want = |labels: &[&str], default: usize| -> Vec<(String, bool)> {
            labels
                .iter()
                .enumerate()
                .map(|(i, l)| (l.to_string(), i == default))
                .collect()
        };
        assert_eq!(
            of("mesh size"),
            want(&["1 mm", "0.7 mm", "0.5 mm", "0.35 mm", "0.25 mm"], 2)
        );
        assert_eq!(of("time step"), want(&["8e-5 s", "4e-5 s", "2e-5 s"], 1));
        assert_eq!(
            of("penalty"),
            want(&["300 E/h", "1000 E/h", "3000 E/h", "10000 E/h"], 1)
        );
        assert_eq!(
            of("refinement angle"),
            want(&["20 deg", "24 deg", "28 deg", "30 deg"], 2)
        );
        let mut p = crate::experiment::SimulationParams::new(crate::geometry::Design::DONUT, 1, 1);
        let (_, lv) = levels()
            .into_iter()
            .find(|(k, _)| *k == "void resolution")
            .expect("a knob");
        (lv[1].2)(&mut p);
        assert_eq!(p.mesh.lobe_resolution, 2.0);
    }

    /// An unknown knob is refused before any run, by name, with the
    /// accepted names; the mesh knobs are among them.
    #[test]
    fn an_unknown_knob_is_refused_before_any_run() {
        let names = knob_names();
        for k in ["mesh size", "void resolution", "refinement angle", "element order"] {
            assert!(names.contains(&k), "{k} in {names:?}");
        }
        let mut ran = 0;
        let e = accuracy(
            &[crate::geometry::Design::DONUT],
            &[1],
            &["void resolution".to_string(), "mesh sise".to_string()],
            &mut |_| ran += 1,
        )
        .unwrap_err()
        .to_string();
        assert_eq!(ran, 0);
        assert!(
            e.contains("--knobs") && e.contains("mesh sise") && e.contains("refinement angle"),
            "{e}"
        );
    }

    #[test]
    fn richardson_recovers_a_known_order_and_limit() {
        let g = |h: f64| 2.0 + 0.3 * h.powf(1.7);
        let (p, lim) = richardson([0.5, 0.35, 0.25], [g(0.5), g(0.35), g(0.25)]).unwrap();
        assert!((p - 1.7).abs() < 1e-9 && (lim - 2.0).abs() < 1e-9, "{p} {lim}");
        assert!(richardson([0.5, 0.35, 0.25], [1.0, 1.1, 1.0]).is_none());
    }
}
