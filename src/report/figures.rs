//! The figures of PROTOCOL.md section 7, drawn from a campaign store as SVG
//! and PNG (plotters; text in the embedded DejaVu Sans, no system fonts),
//! each with a CSV of exactly the numbers plotted, and an HTML index.
//!
//! Every number comes from the store's views (`ensemble`, `job_g_tilde`),
//! the same that `metagrain aggregate` prints. A figure whose campaign is
//! incomplete says so on the figure (done of planned jobs).

use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::campaign::{ensemble, EnsembleRow, Filter, Store};
use crate::error::{Error, Result};
use crate::io::write_atomic;

/// The campaign names the figures read (the specs in campaigns/).
pub const UNIFORM: &str = "paper-uniform";
/// Campaign 2.
pub const RANDOM: &str = "paper-random";
/// Campaign 3.
pub const FRICTION: &str = "paper-friction";
/// Campaign 4.
pub const SIZE137: &str = "paper-size137";

/// One plotted point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Point {
    /// Abscissa (the angle in degrees on a polar plot).
    pub x: f64,
    /// Ordinate (the radius on a polar plot).
    pub y: f64,
    /// Half-height of the error bar.
    pub error: Option<f64>,
    /// An ensemble mean's members: its usable sweep points and, of those,
    /// the unflagged (the `ensemble` view's `n` and `n_valid`); `None` for
    /// one job's value.
    pub members: Option<(i64, i64)>,
}

impl Point {
    /// An ensemble row's mean `G~` at `x`, its error bar the SD.
    fn mean(x: f64, r: &EnsembleRow) -> Self {
        Point {
            x,
            y: r.g_tilde_mean,
            error: r.g_tilde_sd,
            members: Some((r.n, r.n_valid)),
        }
    }

    /// One value.
    fn value(x: f64, y: f64) -> Self {
        Point {
            x,
            y,
            error: None,
            members: None,
        }
    }
}

/// One plotted series.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Legend.
    pub label: String,
    /// Points.
    pub points: Vec<Point>,
}

/// One figure.
#[derive(Debug, Clone)]
pub struct Figure {
    /// File stem.
    pub name: String,
    /// Title.
    pub title: String,
    /// Axis labels, with units.
    pub x_label: String,
    /// Axis label.
    pub y_label: String,
    /// The data.
    pub series: Vec<Series>,
    /// Polar: `x` is the angle in degrees, `y` the radius.
    pub polar: bool,
    /// Completeness of the campaigns it shows, e.g. "paper-uniform: 900 of 1350 jobs done".
    pub status: Vec<String>,
    /// Whether every campaign it shows is complete.
    pub complete: bool,
}

/// Done and planned jobs of a campaign (0, 0 when it is not planned).
fn progress(store: &Store, campaign: &str) -> Result<(i64, i64)> {
    Ok(store.conn().query_row(
        "SELECT COUNT(*), COALESCE(SUM(j.state = 'done'), 0) FROM campaign_jobs cj JOIN jobs j ON j.id = cj.job_id
         WHERE cj.campaign = ?1",
        [campaign],
        |r| Ok((r.get::<_, i64>(1)?, r.get::<_, i64>(0)?)),
    )?)
}

fn status_of(store: &Store, campaigns: &[&str]) -> Result<(Vec<String>, bool)> {
    let mut lines = Vec::new();
    let mut complete = true;
    for c in campaigns {
        let (done, total) = progress(store, c)?;
        if total == 0 {
            lines.push(format!("{c}: not planned"));
            complete = false;
        } else if done < total {
            lines.push(format!("{c}: incomplete, {done} of {total} jobs done"));
            complete = false;
        } else {
            lines.push(format!("{c}: complete, {total} jobs"));
        }
    }
    Ok((lines, complete))
}

fn rows(store: &Store, campaign: &str) -> Result<Vec<EnsembleRow>> {
    ensemble(store, &Filter::campaign(Some(campaign.to_string())))
}

fn grains(n: i64) -> String {
    if n == 1 {
        "1 grain".into()
    } else {
        format!("{n} grains")
    }
}

/// Every figure of PROTOCOL.md section 7 with its data.
pub fn figures(store: &Store) -> Result<Vec<Figure>> {
    let mut out = Vec::new();
    let uniform = rows(store, UNIFORM)?;
    let (status, complete) = status_of(store, &[UNIFORM])?;
    let sizes = [1i64, 5, 39];
    // 1. <G~>_theta against N_lobe for each system size (campaign 1).
    let series = sizes
        .iter()
        .map(|&n| Series {
            label: grains(n),
            points: uniform
                .iter()
                .filter(|r| r.n_grains == n && r.orientation == "uniform" && r.lobes > 0)
                .map(|r| Point::mean(r.lobes as f64, r))
                .collect(),
        })
        .collect();
    out.push(Figure {
        name: "uniform_gtilde_vs_lobes".into(),
        title: "Uniform orientation, A = 0.16: <G~> over theta".into(),
        x_label: "N_lobe".into(),
        y_label: "<G~>_theta = <G / G_ref> (error bar: SD over theta)".into(),
        series,
        polar: false,
        status: status.clone(),
        complete,
    });
    // 2. The reference's <G>_theta against N_grain, normalised by one grain.
    let refs: Vec<&EnsembleRow> = uniform
        .iter()
        .filter(|r| r.lobes == 0 && r.orientation == "uniform")
        .collect();
    let g1 = refs.iter().find(|r| r.n_grains == 1).map(|r| r.g_mean_pa);
    let points = match g1 {
        Some(g1) => refs
            .iter()
            .map(|r| Point {
                y: r.g_mean_pa / g1,
                error: None,
                ..Point::mean(r.n_grains as f64, r)
            })
            .collect(),
        None => Vec::new(),
    };
    out.push(Figure {
        name: "uniform_reference_g_vs_size".into(),
        title: "Reference design (donut): <G>_theta against system size".into(),
        x_label: "N_grain".into(),
        y_label: "<G_ref>_theta / <G_ref>_theta(N_grain = 1)".into(),
        series: vec![Series {
            label: "donut".into(),
            points,
        }],
        polar: false,
        status: status.clone(),
        complete,
    });
    // 3. Polar plots of G~(theta) for N_lobe = 0, 2, 4, 42 and the three sizes.
    // A job's angle is reduced to one symmetry period (360 / N_lobe); the
    // plot repeats each over the full turn, where the grain is the same.
    for lobes in [0i64, 2, 4, 42] {
        let mut series = Vec::new();
        for &n in &sizes {
            let mut stmt = store.conn().prepare(
                "SELECT theta_deg, g_tilde FROM job_g_tilde WHERE campaign = ?1 AND lobes = ?2 AND n_grains = ?3
                 AND orientation = 'uniform' AND usable = 1 AND g_tilde IS NOT NULL ORDER BY theta_deg",
            )?;
            let reduced: Vec<(f64, f64)> = stmt
                .query_map(rusqlite::params![UNIFORM, lobes, n], |r| Ok((r.get(0)?, r.get(1)?)))?
                .collect::<std::result::Result<_, _>>()?;
            let copies = lobes.max(1);
            let mut points: Vec<Point> = (0..copies)
                .flat_map(|k| {
                    let shift = 360.0 * k as f64 / copies as f64;
                    reduced.iter().map(move |&(t, g)| Point::value(t + shift, g))
                })
                .collect();
            points.sort_by(|a, b| a.x.total_cmp(&b.x));
            series.push(Series {
                label: grains(n),
                points,
            });
        }
        out.push(Figure {
            name: format!("polar_gtilde_lobes_{lobes}"),
            title: format!(
                "G~(theta), N_lobe = {lobes}{}",
                if lobes > 0 {
                    ", A = 0.16 (each angle repeated every 360/N_lobe deg)"
                } else {
                    " (donut)"
                }
            ),
            x_label: "theta (deg)".into(),
            y_label: "G~".into(),
            series,
            polar: true,
            status: status.clone(),
            complete,
        });
    }
    // 4. <G~>_theta against N_lobe for each amplitude (campaign 2).
    let random = rows(store, RANDOM)?;
    let (status2, complete2) = status_of(store, &[RANDOM])?;
    let mut amps: Vec<f64> = random.iter().filter(|r| r.lobes > 0).map(|r| r.amplitude_r).collect();
    amps.sort_by(f64::total_cmp);
    amps.dedup();
    out.push(Figure {
        name: "random_gtilde_vs_lobes".into(),
        title: "Random orientation, 39 grains: <G~> over configurations".into(),
        x_label: "N_lobe".into(),
        y_label: "<G~>_theta (error bar: SD over 5 configurations)".into(),
        series: amps
            .iter()
            .map(|&a| Series {
                label: format!("A = {a}"),
                points: random
                    .iter()
                    .filter(|r| r.lobes > 0 && r.amplitude_r == a)
                    .map(|r| Point::mean(r.lobes as f64, r))
                    .collect(),
            })
            .collect(),
        polar: false,
        status: status2.clone(),
        complete: complete2,
    });
    // 5. <G~> against the anisotropy, campaign 2 with 3 and 4 overlaid.
    let mut series = Vec::new();
    for (campaign, label) in [
        (RANDOM, "campaign 2 (mu = 0.001, 39 grains)"),
        (SIZE137, "campaign 4 (137 grains)"),
    ] {
        series.push(Series {
            label: label.into(),
            points: rows(store, campaign)?
                .iter()
                .filter(|r| r.lobes > 0)
                .map(|r| Point::mean(r.anisotropy_mean, r))
                .collect(),
        });
    }
    let friction = rows(store, FRICTION)?;
    let mut mus: Vec<f64> = friction.iter().map(|r| r.friction).collect();
    mus.sort_by(f64::total_cmp);
    mus.dedup();
    for mu in mus {
        series.push(Series {
            label: format!("campaign 3 (mu = {mu})"),
            points: friction
                .iter()
                .filter(|r| r.lobes > 0 && r.friction == mu)
                .map(|r| Point::mean(r.anisotropy_mean, r))
                .collect(),
        });
    }
    let (status5, complete5) = status_of(store, &[RANDOM, FRICTION, SIZE137])?;
    out.push(Figure {
        name: "gtilde_vs_anisotropy".into(),
        title: "<G~> against the contact-force anisotropy".into(),
        x_label: "<lambda_max - lambda_min> at the end of shear (grain-grain contacts)".into(),
        y_label: "<G~>_theta".into(),
        series,
        polar: false,
        status: status5,
        complete: complete5,
    });
    Ok(out)
}

/// Registers the embedded font once (PNG text needs it; SVG names it).
fn font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, dejavu::sans::regular());
    });
}

const COLORS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
    RGBColor(23, 190, 207),
];

fn bounds(values: impl Iterator<Item = f64>, pad: f64) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    if hi - lo < 1e-12 {
        return (lo - 0.5, hi + 0.5);
    }
    let d = (hi - lo) * pad;
    (lo - d, hi + d)
}

fn draw<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, fig: &Figure) -> std::result::Result<(), String>
where
    DB::ErrorType: 'static,
{
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| format!("{e:?}");
    root.fill(&WHITE).map_err(e)?;
    let (plot, foot) = root.split_vertically(root.dim_in_pixel().1 - 28 * fig.status.len().max(1) as u32);
    let pts: Vec<(f64, f64, f64)> = fig
        .series
        .iter()
        .flat_map(|s| s.points.iter())
        .map(|p| {
            if fig.polar {
                let t = p.x.to_radians();
                (p.y * t.cos(), p.y * t.sin(), 0.0)
            } else {
                (p.x, p.y, p.error.unwrap_or(0.0))
            }
        })
        .collect();
    let (x0, x1, y0, y1) = if fig.polar {
        let r = pts.iter().map(|p| p.0.hypot(p.1)).fold(0.0, f64::max).max(1e-3) * 1.1;
        (-r, r, -r, r)
    } else {
        let (x0, x1) = bounds(pts.iter().map(|p| p.0), 0.05);
        let (y0, y1) = bounds(pts.iter().flat_map(|p| [p.1 - p.2, p.1 + p.2]), 0.08);
        (x0, x1, y0, y1)
    };
    let mut chart = ChartBuilder::on(&plot)
        .caption(&fig.title, ("sans-serif", 22))
        .margin(16)
        .x_label_area_size(48)
        .y_label_area_size(64)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(e)?;
    let (xl, yl) = if fig.polar {
        ("G~ cos(theta)".to_string(), "G~ sin(theta)".to_string())
    } else {
        (fig.x_label.clone(), fig.y_label.clone())
    };
    chart
        .configure_mesh()
        .x_desc(xl)
        .y_desc(yl)
        .label_style(("sans-serif", 14))
        .axis_desc_style(("sans-serif", 15))
        .draw()
        .map_err(e)?;
    for (k, s) in fig.series.iter().enumerate() {
        let color = COLORS[k % COLORS.len()];
        let xy: Vec<(f64, f64)> = s
            .points
            .iter()
            .map(|p| {
                if fig.polar {
                    let t = p.x.to_radians();
                    (p.y * t.cos(), p.y * t.sin())
                } else {
                    (p.x, p.y)
                }
            })
            .collect();
        let mut line = xy.clone();
        if fig.polar && !line.is_empty() {
            line.push(line[0]);
        }
        chart
            .draw_series(LineSeries::new(line, color.stroke_width(2)))
            .map_err(e)?
            .label(s.label.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
        chart
            .draw_series(xy.iter().map(|&p| Circle::new(p, 4, color.filled())))
            .map_err(e)?;
        if !fig.polar {
            chart
                .draw_series(s.points.iter().filter_map(|p| {
                    (p.error).map(|d| ErrorBar::new_vertical(p.x, p.y - d, p.y, p.y + d, color.stroke_width(1), 8))
                }))
                .map_err(e)?;
        }
    }
    chart
        .configure_series_labels()
        .label_font(("sans-serif", 14))
        .border_style(BLACK)
        .background_style(WHITE.mix(0.85))
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(e)?;
    for (i, line) in fig.status.iter().enumerate() {
        let color = if fig.complete {
            RGBColor(60, 60, 60)
        } else {
            RGBColor(200, 0, 0)
        };
        foot.draw(&Text::new(
            line.clone(),
            (16, 4 + 26 * i as i32),
            ("sans-serif", 16).into_font().color(&color),
        ))
        .map_err(e)?;
    }
    root.present().map_err(e)?;
    Ok(())
}

/// The CSV of a figure: exactly the numbers plotted, and behind an
/// ensemble mean its members: `n` usable sweep points (angles or
/// configurations; the others collapsed, inverted an element, or gave no
/// fit) of which `n_unflagged` carry no flag. Blank for one job's value.
pub fn csv(fig: &Figure) -> String {
    let (x, y) = if fig.polar {
        ("theta_deg", "g_tilde")
    } else {
        ("x", "y")
    };
    let mut s = format!(
        "# {}\n# x: {}; y: {}\n# {}\nseries,{x},{y},error,n,n_unflagged\n",
        fig.title,
        fig.x_label,
        fig.y_label,
        fig.status.join("; ")
    );
    let blank = |v: Option<String>| v.unwrap_or_default();
    for ser in &fig.series {
        for p in &ser.points {
            s.push_str(&format!(
                "{},{},{},{},{},{}\n",
                crate::io::csv_field(&ser.label),
                p.x,
                p.y,
                blank(p.error.map(|v| v.to_string())),
                blank(p.members.map(|m| m.0.to_string())),
                blank(p.members.map(|m| m.1.to_string())),
            ));
        }
    }
    s
}

/// Draws every figure into `out` (SVG, PNG, CSV) with an `index.html`;
/// returns the figures.
pub fn report(store: &Store, out: &Path) -> Result<Vec<Figure>> {
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    font();
    let figs = figures(store)?;
    let mut html = String::from(
        "<!doctype html><html><head><meta charset=\"utf-8\"><title>metagrain report</title>\
         <style>body{font-family:sans-serif;max-width:1100px;margin:auto}figure{display:inline-block;margin:8px}\
         img{width:520px;border:1px solid #ccc}.incomplete{color:#c00}</style></head><body><h1>metagrain report</h1>\n",
    );
    for f in &figs {
        let path = |ext: &str| -> PathBuf { out.join(format!("{}.{ext}", f.name)) };
        // Polar plots square, so that a circle looks like one.
        let size = if f.polar { (760, 800) } else { (900, 640) };
        draw(SVGBackend::new(&path("svg"), size).into_drawing_area(), f)
            .map_err(|e| Error::Numerical(format!("drawing {}: {e}", f.name)))?;
        draw(BitMapBackend::new(&path("png"), size).into_drawing_area(), f)
            .map_err(|e| Error::Numerical(format!("drawing {}: {e}", f.name)))?;
        write_atomic(&path("csv"), csv(f).as_bytes())?;
        html.push_str(&format!(
            "<figure><a href=\"{n}.svg\"><img src=\"{n}.png\" alt=\"{t}\"></a><figcaption>{t}<br><span class=\"{c}\">{s}</span> \
             (<a href=\"{n}.csv\">data</a>)</figcaption></figure>\n",
            n = f.name,
            t = f.title,
            c = if f.complete { "complete" } else { "incomplete" },
            s = f.status.join("; ")
        ));
    }
    html.push_str("</body></html>\n");
    write_atomic(&out.join("index.html"), html.as_bytes())?;
    Ok(figs)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A series label with a comma (the anisotropy figure's "campaign 2
    /// (mu = 0.001, 39 grains)") is one quoted field: every data row has
    /// the header's six fields. Up to session 26 such rows had seven.
    #[test]
    fn a_figure_csv_row_has_the_header_fields_whatever_its_label() {
        let fig = Figure {
            name: "f".into(),
            title: "t".into(),
            x_label: "x".into(),
            y_label: "y".into(),
            series: vec![Series {
                label: "campaign 2 (mu = 0.001, 39 grains)".into(),
                points: vec![Point {
                    x: 0.19,
                    y: 0.99,
                    error: Some(0.01),
                    members: Some((5, 0)),
                }],
            }],
            polar: false,
            status: vec![],
            complete: true,
        };
        let text = csv(&fig);
        let row = text.lines().last().unwrap();
        assert_eq!(row, "\"campaign 2 (mu = 0.001, 39 grains)\",0.19,0.99,0.01,5,0");
    }
}
