//! `metagrain study accuracy | presets | pressure`.

use std::path::PathBuf;

use clap::{Args, Subcommand};

use crate::error::{Error, Result};
use crate::geometry::Design;
use crate::io::write_atomic;

/// `metagrain study`.
#[derive(Debug, Args)]
pub struct StudyArgs {
    #[command(subcommand)]
    what: Study,
}

#[derive(Debug, Subcommand)]
enum Study {
    /// Vary one numerical knob at a time around the defaults (mesh size,
    /// element order, time step, the compression's time step, mode,
    /// frames: fixed or co-rotational, penalty); print G, its difference
    /// from the knob's finest setting and the wall time, and a Richardson
    /// estimate of the default mesh's error.
    Accuracy(AccuracyArgs),
    /// G~ (G over the donut's in the same cell with the same settings) at
    /// the presets fast, paper and accurate and at other candidate
    /// settings, and each one's difference from accurate: the table that
    /// defines the presets.
    Presets(AccuracyArgs),
    /// G and G~ over pressures (default three decades, 1 kPa to 1 MPa),
    /// every other parameter at its default; each run valid or flagged.
    Pressure(PressureArgs),
}

#[derive(Debug, Args)]
struct PressureArgs {
    /// System sizes (named grain counts), comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "1,5")]
    grains: Vec<usize>,
    /// Designs as N_LOBE:A, comma-separated (the donut is always added).
    #[arg(long, value_delimiter = ',', default_value = "2:0.16")]
    designs: Vec<String>,
    /// Pressures in Pa, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "1e3,1e4,1e5,1e6")]
    pressures: Vec<f64>,
    /// Write every run as JSON to FILE.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
}

#[derive(Debug, Args)]
struct AccuracyArgs {
    /// System sizes (named grain counts), comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "1,5")]
    grains: Vec<usize>,
    /// Designs as N_LOBE:A, comma-separated (default: the donut, the peanut and the extreme 42:0.30).
    #[arg(long, value_delimiter = ',', default_value = "0:0,2:0.16,42:0.30")]
    designs: Vec<String>,
    /// `study accuracy`: the knobs to vary, comma-separated (default:
    /// every one): mesh size, void resolution, refinement angle, element
    /// order, time step, compression time step, mode, frames, penalty.
    #[arg(long, value_delimiter = ',', value_name = "KNOBS")]
    knobs: Vec<String>,
    /// Write every run and the Richardson estimates as JSON to FILE.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
}

fn design(s: &str) -> Result<Design> {
    let bad = || Error::invalid("--designs", s, "N_LOBE:A, e.g. 2:0.16 (0:0 for the donut)");
    let (n, a) = s.split_once(':').ok_or_else(bad)?;
    Design::new(
        n.trim().parse().map_err(|_| bad())?,
        a.trim().parse().map_err(|_| bad())?,
    )
}

pub fn study(a: StudyArgs) -> Result<()> {
    let a = match a.what {
        Study::Accuracy(a) => a,
        Study::Presets(a) => return presets(a),
        Study::Pressure(a) => return pressure(a),
    };
    let designs: Vec<Design> = a.designs.iter().map(|s| design(s)).collect::<Result<_>>()?;
    let knobs: Vec<String> = a.knobs.iter().map(|k| k.trim().to_string()).collect();
    check_sizes(&a.grains)?;
    // The header with the first run (the knobs are checked before it).
    let mut header = true;
    let (runs, rich) = crate::study::accuracy(&designs, &a.grains, &knobs, &mut |r| {
        if std::mem::take(&mut header) {
            println!(
                "{:<14} {:>6} {:<16} {:<28} {:>10} {:>7} {:>8}  notes",
                "design", "grains", "knob", "level", "G MPa", "DOFs", "wall s"
            );
        }
        println!(
            "{:<14} {:>6} {:<16} {:<28} {:>10} {:>7} {:>8.2}  {}",
            r.design,
            r.n_grains,
            r.knob,
            format!("{}{}", r.level, if r.default { " (default)" } else { "" }),
            r.g_pa.map_or("-".into(), |g| format!("{:.5}", g * 1e-6)),
            r.dofs_per_grain.map_or("-".into(), |d| d.to_string()),
            r.wall_s,
            r.note
        );
    })?;
    println!("\nrelative to the finest setting of each knob:");
    for r in &runs {
        println!(
            "{:<14} {:>6} {:<16} {:<28} {:>10} {:>10}",
            r.design,
            r.n_grains,
            r.knob,
            r.level,
            r.g_pa.map_or("-".into(), |g| format!("{:.5}", g * 1e-6)),
            r.rel_to_finest.map_or("-".into(), |d| format!("{:+.2} %", 100.0 * d))
        );
    }
    if !rich.is_empty() {
        println!("\nRichardson (mesh 0.5, 0.35, 0.25 mm):");
    }
    for r in &rich {
        match (r.order, r.g_extrapolated_pa, r.default_error_rel) {
            (Some(p), Some(g), Some(e)) => println!(
                "{:<14} {:>6} order {p:.2}, G* = {:.5} MPa, default mesh error {:+.2} %",
                r.design,
                r.n_grains,
                g * 1e-6,
                100.0 * e
            ),
            _ => println!(
                "{:<14} {:>6} no asymptotic range (not monotone, or order outside 0.5 to 4); the three finest levels spread {:.2} %",
                r.design,
                r.n_grains,
                100.0 * r.spread_rel
            ),
        }
    }
    if let Some(p) = &a.json {
        let v = serde_json::json!({ "runs": runs, "richardson": rich });
        write_atomic(p, serde_json::to_string_pretty(&v).expect("serialises").as_bytes())?;
    }
    Ok(())
}

fn check_sizes(grains: &[usize]) -> Result<()> {
    for &n in grains {
        crate::geometry::CellLayout::named(n, crate::geometry::DEFAULT_RADIUS_M)?;
    }
    Ok(())
}

fn opt(v: Option<f64>, scale: f64, digits: usize) -> String {
    v.map_or("-".into(), |x| format!("{:.*}", digits, x * scale))
}

fn print_normalised(title: &str, runs: &[crate::study::NormalisedRun], with_accurate: bool) {
    println!("\n{title}");
    println!(
        "{:<10} {:<38} {:<14} {:>6} {:>10} {:>8} {:>10} {:>9} {:>8}  notes",
        "setting", "", "design", "grains", "G MPa", "G~", "vs accur.", "compr.", "wall s"
    );
    for r in runs {
        println!(
            "{:<10} {:<38} {:<14} {:>6} {:>10} {:>8} {:>10} {:>9} {:>8.1}  {}",
            r.setting,
            r.settings.map_or(String::new(), |s| s.label()),
            r.design,
            r.n_grains,
            opt(r.g_pa, 1e-6, 5),
            opt(r.g_tilde, 1.0, 4),
            if with_accurate {
                r.rel_to_accurate.map_or("-".into(), |d| format!("{:+.2} %", 100.0 * d))
            } else {
                String::new()
            },
            opt(r.compression_strain, 1.0, 4),
            r.wall_s,
            r.note
        );
    }
}

/// What a normalised study prints as each run ends.
fn progress_line(r: &crate::study::NormalisedRun) {
    eprintln!(
        "  {} {} {} {} grains: G {} MPa ({:.1} s) {}",
        r.setting,
        r.settings.map_or(String::new(), |s| s.label()),
        r.design,
        r.n_grains,
        opt(r.g_pa, 1e-6, 5),
        r.wall_s,
        r.note
    )
}

/// Prints a normalised study's table and writes its JSON.
fn finish(
    runs: &[crate::study::NormalisedRun],
    title: &str,
    with_accurate: bool,
    json: &Option<PathBuf>,
) -> Result<()> {
    print_normalised(title, runs, with_accurate);
    if let Some(p) = json {
        let v = serde_json::json!({ "runs": runs });
        write_atomic(p, serde_json::to_string_pretty(&v).expect("serialises").as_bytes())?;
    }
    Ok(())
}

fn presets(a: AccuracyArgs) -> Result<()> {
    if let Some(k) = a.knobs.first() {
        return Err(Error::invalid(
            "--knobs",
            k,
            "nothing: study presets runs its presets' settings (--knobs is for study accuracy)",
        ));
    }
    let designs: Vec<Design> = a.designs.iter().map(|s| design(s)).collect::<Result<_>>()?;
    check_sizes(&a.grains)?;
    let runs = crate::study::presets(&designs, &a.grains, &progress_line)?;
    finish(
        &runs,
        "G~ at each setting, and its difference from accurate's:",
        true,
        &a.json,
    )
}

fn pressure(a: PressureArgs) -> Result<()> {
    let designs: Vec<Design> = a.designs.iter().map(|s| design(s)).collect::<Result<_>>()?;
    check_sizes(&a.grains)?;
    for &p in &a.pressures {
        if !(p.is_finite() && p > 0.0) {
            return Err(Error::invalid("--pressures", p, "pressures > 0 in Pa"));
        }
    }
    let runs = crate::study::pressure(&designs, &a.grains, &a.pressures, &progress_line)?;
    finish(&runs, "G and G~ against pressure:", false, &a.json)
}
