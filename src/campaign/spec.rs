//! Campaign specs: JSON files (see `schema/campaign.schema.json`) read into
//! a checked [`CampaignSpec`]. Every error names the JSON path of the field,
//! the value and what is accepted, and comes before anything is written.
//!
//! A spec's `base` is a partial [`SimulationParams`] document merged over
//! the protocol's defaults (so a left-out parameter takes its default); its
//! `sweep` lists the axes whose Cartesian product is the campaign.

use serde_json::{Map, Value};

use crate::error::{Error, Result};
use crate::experiment::{Mode, SimulationParams};
use crate::fem::ElementOrder;
use crate::geometry::{CellLayout, Design, NAMED_SIZES};

/// One value of the orientation axis.
#[derive(Debug, Clone, PartialEq)]
pub enum OrientationSweep {
    /// Every grain at the same `theta`, one job per angle (degrees).
    Uniform(Vec<f64>),
    /// Random orientations, one job per seed.
    Random(Vec<u64>),
}

/// One value of the solver-settings axis: what it leaves out comes from `base`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolverSetting {
    /// `Some(true)` quasi-static, `Some(false)` dynamic.
    pub quasi_static: Option<bool>,
    /// Time step (s), dynamic mode.
    pub dt_s: Option<f64>,
    /// Shear increments, quasi-static mode.
    pub shear_increments: Option<usize>,
    /// Mesh size (m).
    pub mesh_size_m: Option<f64>,
    /// Element order.
    pub order: Option<ElementOrder>,
}

/// A checked campaign spec.
#[derive(Debug, Clone)]
pub struct CampaignSpec {
    /// Unique name (letters, digits, `-`, `_`, `.`).
    pub name: String,
    /// What the campaign is for.
    pub description: String,
    /// The complete base parameters (defaults merged with the spec's `base`).
    pub base: SimulationParams,
    /// Designs, the reference first (added when absent).
    pub designs: Vec<Design>,
    /// System sizes `(columns, rows)`.
    pub sizes: Vec<(usize, usize)>,
    /// Friction coefficients.
    pub friction: Vec<f64>,
    /// Pressures (Pa).
    pub pressure_pa: Vec<f64>,
    /// Orientation protocols.
    pub orientations: Vec<OrientationSweep>,
    /// Solver settings.
    pub solvers: Vec<SolverSetting>,
    /// The spec as read.
    pub raw: Value,
}

fn err(path: &str, value: impl std::fmt::Display, accepted: impl Into<String>) -> Error {
    Error::invalid(path, value, accepted)
}

fn show(v: &Value) -> String {
    let s = v.to_string();
    if s.len() > 80 {
        format!("{}...", &s[..77])
    } else {
        s
    }
}

fn object<'a>(v: &'a Value, path: &str) -> Result<&'a Map<String, Value>> {
    v.as_object().ok_or_else(|| err(path, show(v), "a JSON object"))
}

fn known(map: &Map<String, Value>, path: &str, keys: &[&str]) -> Result<()> {
    for k in map.keys() {
        if !keys.contains(&k.as_str()) {
            return Err(err(
                &format!("{path}.{k}"),
                "(unknown field)",
                format!("one of the fields {}", keys.join(", ")),
            ));
        }
    }
    Ok(())
}

fn array<'a>(v: &'a Value, path: &str) -> Result<&'a Vec<Value>> {
    match v.as_array() {
        Some(a) if !a.is_empty() => Ok(a),
        _ => Err(err(path, show(v), "a non-empty JSON array")),
    }
}

fn number(v: &Value, path: &str, ok: impl Fn(f64) -> bool, accepted: &str) -> Result<f64> {
    match v.as_f64() {
        Some(x) if x.is_finite() && ok(x) => Ok(x),
        _ => Err(err(path, show(v), accepted)),
    }
}

fn integer(v: &Value, path: &str, lo: u64, hi: u64) -> Result<u64> {
    match v.as_u64() {
        Some(x) if (lo..=hi).contains(&x) => Ok(x),
        _ => Err(err(path, show(v), format!("an integer from {lo} to {hi}"))),
    }
}

/// Merges `over` into `base`, both JSON documents; every key of `over` must
/// exist in `base` (so an unknown or misspelt parameter is an error, with
/// its path), objects merge recursively, other values replace.
fn merge(base: &mut Value, over: &Value, path: &str) -> Result<()> {
    let Some(over_map) = over.as_object() else {
        *base = over.clone();
        return Ok(());
    };
    // A tagged enum (the mode) switching variant starts from that variant's defaults.
    if let (Some(kind), Some(b)) = (over_map.get("kind"), base.as_object()) {
        if b.get("kind") != Some(kind) {
            *base = match kind.as_str() {
                Some("dynamic") => serde_json::to_value(Mode::DYNAMIC).expect("serialises"),
                Some("quasi_static") => serde_json::to_value(Mode::QUASI_STATIC).expect("serialises"),
                _ => {
                    return Err(err(
                        &format!("{path}.kind"),
                        show(kind),
                        "\"dynamic\" or \"quasi_static\"",
                    ))
                }
            };
        }
    }
    let Some(base_map) = base.as_object_mut() else {
        *base = over.clone();
        return Ok(());
    };
    let keys: Vec<String> = base_map.keys().cloned().collect();
    for (k, v) in over_map {
        let p = format!("{path}.{k}");
        match base_map.get_mut(k) {
            Some(b) if b.is_object() && v.is_object() => merge(b, v, &p)?,
            Some(b) => *b = v.clone(),
            // An optional parameter the defaults leave out of the document.
            None if SimulationParams::OPTIONAL_FIELDS.contains(&k.as_str()) => {
                base_map.insert(k.clone(), v.clone());
            }
            None => {
                return Err(err(
                    &p,
                    "(unknown field)",
                    format!("one of the fields {}", keys.join(", ")),
                ))
            }
        }
    }
    Ok(())
}

/// The sweep axes that are not parameters of `base`.
const SWEEP_KEYS: [&str; 7] = [
    "amplitude",
    "lobes",
    "sizes",
    "friction",
    "pressure_pa",
    "orientation",
    "solver",
];
/// Parameters that are set per job by the sweep, never in `base`.
const BASE_FORBIDDEN: [&str; 4] = ["design", "columns", "rows", "orientation"];

impl CampaignSpec {
    /// Reads and checks a spec file.
    pub fn from_file(path: &std::path::Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        Self::from_json(&text)
    }

    /// Parses and checks a spec.
    pub fn from_json(text: &str) -> Result<Self> {
        let raw: Value =
            serde_json::from_str(text).map_err(|e| err("$", format!("(not JSON: {e})"), "a JSON object"))?;
        let top = object(&raw, "$")?;
        known(top, "$", &["$schema", "name", "description", "preset", "base", "sweep"])?;
        let name = match top.get("name") {
            Some(Value::String(s))
                if !s.is_empty()
                    && s.len() <= 64
                    && s.chars().all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c)) =>
            {
                s.clone()
            }
            Some(v) => {
                return Err(err(
                    "$.name",
                    show(v),
                    "a name of 1 to 64 letters, digits, '-', '_' or '.'",
                ))
            }
            None => return Err(err("$.name", "(missing)", "a campaign name")),
        };
        let description = match top.get("description") {
            Some(Value::String(s)) => s.clone(),
            None => String::new(),
            Some(v) => return Err(err("$.description", show(v), "a string")),
        };
        // Base parameters over the protocol's defaults, with the preset's
        // numerical settings, if any (what `base` sets wins).
        let mut defaults = SimulationParams::new(Design::DONUT, 1, 1);
        match top.get("preset") {
            None => {}
            Some(Value::String(name)) => crate::experiment::Preset::parse(name)
                .map_err(|_| err("$.preset", show(&top["preset"]), "\"fast\", \"paper\" or \"accurate\""))?
                .settings()
                .apply(&mut defaults),
            Some(v) => return Err(err("$.preset", show(v), "\"fast\", \"paper\" or \"accurate\"")),
        }
        let mut base_value = serde_json::to_value(defaults).expect("serialises");
        if let Some(b) = top.get("base") {
            let bm = object(b, "$.base")?;
            for k in BASE_FORBIDDEN {
                if bm.contains_key(k) {
                    return Err(err(
                        &format!("$.base.{k}"),
                        show(&bm[k]),
                        "nothing: the design, the system size and the orientation are sweep axes",
                    ));
                }
            }
            merge(&mut base_value, b, "$.base")?;
        }
        let base: SimulationParams = serde_json::from_value(base_value).map_err(|e| {
            err(
                "$.base",
                format!("(does not read: {e})"),
                "parameters as in schema/campaign.schema.json",
            )
        })?;
        base.validate().map_err(|e| prefix("$.base", e))?;

        let sweep = match top.get("sweep") {
            Some(s) => object(s, "$.sweep")?.clone(),
            None => return Err(err("$.sweep", "(missing)", "an object with the sweep axes")),
        };
        known(&sweep, "$.sweep", &SWEEP_KEYS)?;
        // Designs: the product of amplitudes and lobe numbers, plus the reference.
        let (amps, lobes) = match (sweep.get("amplitude"), sweep.get("lobes")) {
            (Some(a), Some(l)) => (a, l),
            (None, _) => {
                return Err(err(
                    "$.sweep.amplitude",
                    "(missing)",
                    "a list of amplitudes A in units of R",
                ))
            }
            (_, None) => return Err(err("$.sweep.lobes", "(missing)", "a list of lobe numbers N_lobe")),
        };
        let amps: Vec<f64> = array(amps, "$.sweep.amplitude")?
            .iter()
            .enumerate()
            .map(|(i, v)| {
                number(
                    v,
                    &format!("$.sweep.amplitude[{i}]"),
                    |x| (0.0..0.5).contains(&x),
                    "an amplitude A in [0, 0.5) in units of R",
                )
            })
            .collect::<Result<_>>()?;
        let lobes: Vec<u32> = array(lobes, "$.sweep.lobes")?
            .iter()
            .enumerate()
            .map(|(i, v)| {
                integer(v, &format!("$.sweep.lobes[{i}]"), 0, crate::geometry::MAX_LOBES as u64).map(|x| x as u32)
            })
            .collect::<Result<_>>()?;
        let mut designs = vec![Design::DONUT];
        for (ia, &a) in amps.iter().enumerate() {
            for (il, &n) in lobes.iter().enumerate() {
                if a == 0.0 || n == 0 {
                    continue;
                }
                let d = Design::new(n, a)
                    .map_err(|e| prefix(&format!("$.sweep.amplitude[{ia}] with $.sweep.lobes[{il}]"), e))?;
                if !designs.contains(&d) {
                    designs.push(d);
                }
            }
        }
        let sizes = match sweep.get("sizes") {
            None => vec![(base.columns, base.rows)],
            Some(v) => array(v, "$.sweep.sizes")?
                .iter()
                .enumerate()
                .map(|(i, s)| size(s, &format!("$.sweep.sizes[{i}]"), base.radius_m))
                .collect::<Result<_>>()?,
        };
        let friction = list_or(
            &sweep,
            "friction",
            base.contact.friction,
            |x| (0.0..=10.0).contains(&x),
            "a friction coefficient in [0, 10]",
        )?;
        let pressure_pa = list_or(
            &sweep,
            "pressure_pa",
            base.protocol.pressure_pa,
            |x| x > 0.0 && x <= 1e9,
            "a pressure in (0, 1e9] Pa",
        )?;
        let orientations = match sweep.get("orientation") {
            None => vec![OrientationSweep::Uniform(vec![0.0])],
            Some(v) => array(v, "$.sweep.orientation")?
                .iter()
                .enumerate()
                .map(|(i, o)| orientation(o, &format!("$.sweep.orientation[{i}]")))
                .collect::<Result<_>>()?,
        };
        let solvers = match sweep.get("solver") {
            None => vec![SolverSetting {
                quasi_static: None,
                dt_s: None,
                shear_increments: None,
                mesh_size_m: None,
                order: None,
            }],
            Some(v) => array(v, "$.sweep.solver")?
                .iter()
                .enumerate()
                .map(|(i, s)| solver(s, &format!("$.sweep.solver[{i}]")))
                .collect::<Result<_>>()?,
        };
        Ok(CampaignSpec {
            name,
            description,
            base,
            designs,
            sizes,
            friction,
            pressure_pa,
            orientations,
            solvers,
            raw,
        })
    }
}

/// Prefixes a parameter error with the JSON path of the part it came from.
pub(crate) fn prefix(path: &str, e: Error) -> Error {
    match e {
        Error::InvalidParameter { name, value, accepted } => Error::InvalidParameter {
            name: format!("{path}: {name}"),
            value,
            accepted,
        },
        other => other,
    }
}

fn list_or(
    sweep: &Map<String, Value>,
    key: &str,
    default: f64,
    ok: impl Fn(f64) -> bool + Copy,
    accepted: &str,
) -> Result<Vec<f64>> {
    let path = format!("$.sweep.{key}");
    match sweep.get(key) {
        None => Ok(vec![default]),
        Some(v) => array(v, &path)?
            .iter()
            .enumerate()
            .map(|(i, x)| number(x, &format!("{path}[{i}]"), ok, accepted))
            .collect(),
    }
}

fn size(v: &Value, path: &str, radius_m: f64) -> Result<(usize, usize)> {
    let accepted = format!(
        "a named size ({}) or {{\"columns\": c, \"rows\": r}} with r odd",
        NAMED_SIZES
            .iter()
            .map(|s| s.0.to_string())
            .collect::<Vec<_>>()
            .join(", ")
    );
    let (c, r) = match v {
        Value::Number(_) => {
            let n = v.as_u64().ok_or_else(|| err(path, show(v), accepted.clone()))?;
            let l = CellLayout::named(n as usize, radius_m).map_err(|_| err(path, show(v), accepted.clone()))?;
            (l.columns, l.rows)
        }
        Value::Object(m) => {
            known(m, path, &["columns", "rows"])?;
            let c = m
                .get("columns")
                .ok_or_else(|| err(&format!("{path}.columns"), "(missing)", "a column count"))?;
            let r = m
                .get("rows")
                .ok_or_else(|| err(&format!("{path}.rows"), "(missing)", "a row count"))?;
            (
                integer(c, &format!("{path}.columns"), 1, 1000)? as usize,
                integer(r, &format!("{path}.rows"), 1, 1001)? as usize,
            )
        }
        _ => return Err(err(path, show(v), accepted)),
    };
    CellLayout::new(c, r, radius_m).map_err(|e| prefix(path, e))?;
    Ok((c, r))
}

fn orientation(v: &Value, path: &str) -> Result<OrientationSweep> {
    let m = object(v, path)?;
    match m.get("protocol").and_then(Value::as_str) {
        Some("uniform") => {
            known(m, path, &["protocol", "theta_deg", "step_deg"])?;
            match (m.get("theta_deg"), m.get("step_deg")) {
                (Some(t), None) => Ok(OrientationSweep::Uniform(
                    array(t, &format!("{path}.theta_deg"))?
                        .iter()
                        .enumerate()
                        .map(|(i, x)| number(x, &format!("{path}.theta_deg[{i}]"), |_| true, "an angle in degrees"))
                        .collect::<Result<_>>()?,
                )),
                (None, Some(s)) => {
                    let step = number(
                        s,
                        &format!("{path}.step_deg"),
                        |x| (0.1..=360.0).contains(&x),
                        "a step in [0.1, 360] degrees",
                    )?;
                    let n = (360.0 / step - 1e-9).ceil() as usize;
                    Ok(OrientationSweep::Uniform((0..n).map(|k| k as f64 * step).collect()))
                }
                _ => Err(err(
                    path,
                    show(v),
                    "a uniform protocol with either theta_deg (a list) or step_deg",
                )),
            }
        }
        Some("random") => {
            known(m, path, &["protocol", "configurations", "seeds"])?;
            match (m.get("configurations"), m.get("seeds")) {
                (Some(n), None) => {
                    let n = integer(n, &format!("{path}.configurations"), 1, 100_000)?;
                    Ok(OrientationSweep::Random((1..=n).collect()))
                }
                (None, Some(s)) => Ok(OrientationSweep::Random(
                    array(s, &format!("{path}.seeds"))?
                        .iter()
                        .enumerate()
                        .map(|(i, x)| integer(x, &format!("{path}.seeds[{i}]"), 0, u64::MAX))
                        .collect::<Result<_>>()?,
                )),
                _ => Err(err(
                    path,
                    show(v),
                    "a random protocol with either configurations (a count) or seeds (a list)",
                )),
            }
        }
        _ => Err(err(
            &format!("{path}.protocol"),
            m.get("protocol").map_or("(missing)".into(), show),
            "\"uniform\" or \"random\"",
        )),
    }
}

fn solver(v: &Value, path: &str) -> Result<SolverSetting> {
    let m = object(v, path)?;
    known(m, path, &["mode", "dt_s", "shear_increments", "mesh_size_mm", "order"])?;
    let quasi_static = match m.get("mode") {
        None => None,
        Some(Value::String(s)) if s == "dynamic" => Some(false),
        Some(Value::String(s)) if s == "quasi_static" => Some(true),
        Some(x) => return Err(err(&format!("{path}.mode"), show(x), "\"dynamic\" or \"quasi_static\"")),
    };
    let dt_s = m
        .get("dt_s")
        .map(|x| {
            number(
                x,
                &format!("{path}.dt_s"),
                |t| t > 0.0 && t <= 1e-2,
                "a time step in (0, 0.01] s",
            )
        })
        .transpose()?;
    let shear_increments = m
        .get("shear_increments")
        .map(|x| integer(x, &format!("{path}.shear_increments"), 2, 100_000).map(|n| n as usize))
        .transpose()?;
    let mesh_size_m = m
        .get("mesh_size_mm")
        .map(|x| {
            number(
                x,
                &format!("{path}.mesh_size_mm"),
                |h| (0.01..=5.0).contains(&h),
                "an element size in [0.01, 5] mm",
            )
            .map(|h| h * 1e-3)
        })
        .transpose()?;
    let order = match m.get("order") {
        None => None,
        Some(x) => match x.as_u64() {
            Some(1) => Some(ElementOrder::Linear),
            Some(2) => Some(ElementOrder::Quadratic),
            _ => return Err(err(&format!("{path}.order"), show(x), "1 or 2")),
        },
    };
    if quasi_static == Some(false) && shear_increments.is_some() {
        return Err(err(
            &format!("{path}.shear_increments"),
            "(set)",
            "nothing in dynamic mode (dt_s sets the steps)",
        ));
    }
    if quasi_static == Some(true) && dt_s.is_some() {
        return Err(err(
            &format!("{path}.dt_s"),
            "(set)",
            "nothing in quasi-static mode (shear_increments sets the increments)",
        ));
    }
    Ok(SolverSetting {
        quasi_static,
        dt_s,
        shear_increments,
        mesh_size_m,
        order,
    })
}
