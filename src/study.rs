//! `metagrain study accuracy`: what each numerical knob costs and buys.
//! One knob at a time is varied around the protocol's defaults (mesh size,
//! element order, time step, mode and quasi-static increments, penalty) for
//! a few designs and system sizes; each run's `G`, its difference from the
//! finest setting of that knob and its wall time are tabulated, and the
//! mesh levels give a Richardson estimate of the default mesh's
//! discretisation error.

use crate::error::Result;
use crate::experiment::{simulate, Mode, SimulationParams};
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

/// The study's knobs and levels (the last of each is its finest).
fn levels(n_grains: usize) -> Vec<(&'static str, Vec<Level>)> {
    let mut knobs: Vec<(&'static str, Vec<Level>)> = Vec::new();
    knobs.push((
        "mesh size",
        [1.0, 0.7, 0.5, 0.35, 0.25]
            .into_iter()
            .map(|h: f64| {
                let f: Box<dyn Fn(&mut SimulationParams)> = Box::new(move |p| p.mesh.size_m = h * 1e-3);
                (format!("{h} mm"), h == 0.5, f)
            })
            .collect(),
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
        [8e-5, 4e-5, 2e-5]
            .into_iter()
            .map(|dt: f64| {
                let f: Box<dyn Fn(&mut SimulationParams)> = Box::new(move |p| p.mode = Mode::Dynamic { dt_s: dt });
                (format!("{dt:e} s"), dt == 4e-5, f)
            })
            .collect(),
    ));
    if n_grains == 1 {
        let mut modes: Vec<Level> = vec![("dynamic".to_string(), true, Box::new(|_p: &mut SimulationParams| {}))];
        for n in [30usize, 60, 120] {
            modes.push((
                format!("quasi-static, {n} increments"),
                false,
                Box::new(move |p: &mut SimulationParams| p.mode = Mode::quasi_static(n)),
            ));
        }
        knobs.push(("mode", modes));
    }
    knobs.push((
        "penalty",
        [300.0, 1000.0, 3000.0, 10000.0]
            .into_iter()
            .map(|e: f64| {
                let f: Box<dyn Fn(&mut SimulationParams)> = Box::new(move |p| p.contact.penalty_factor = e);
                (format!("{e} E/h"), e == 1000.0, f)
            })
            .collect(),
    ));
    knobs
}

/// Runs the study for `designs` on the cells of `sizes` (named grain
/// counts); `progress` is told of each run as it ends.
pub fn accuracy(
    designs: &[Design],
    sizes: &[usize],
    progress: &mut dyn FnMut(&StudyRun),
) -> Result<(Vec<StudyRun>, Vec<Richardson>)> {
    let mut runs = Vec::new();
    let mut rich = Vec::new();
    for &n in sizes {
        let layout = CellLayout::named(n, DEFAULT_RADIUS_M)?;
        for &design in designs {
            for (knob, lv) in levels(n) {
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
    use super::richardson;

    #[test]
    fn richardson_recovers_a_known_order_and_limit() {
        let g = |h: f64| 2.0 + 0.3 * h.powf(1.7);
        let (p, lim) = richardson([0.5, 0.35, 0.25], [g(0.5), g(0.35), g(0.25)]).unwrap();
        assert!((p - 1.7).abs() < 1e-9 && (lim - 2.0).abs() < 1e-9, "{p} {lim}");
        assert!(richardson([0.5, 0.35, 0.25], [1.0, 1.1, 1.0]).is_none());
    }
}
