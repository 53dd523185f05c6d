//! Reading results: the ensembles of the `ensemble` view, and exports of
//! results and curves. Every number printed here comes from a documented
//! view or table, so plain SQL gives the same.

use rusqlite::types::Value as SqlValue;

use super::store::{Filter, Store};
use crate::error::Result;

/// One row of the `ensemble` view.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct EnsembleRow {
    /// Campaign.
    pub campaign: String,
    /// `N_lobe`.
    pub lobes: i64,
    /// `A / R`.
    pub amplitude_r: f64,
    /// Grains.
    pub n_grains: i64,
    /// Columns.
    pub columns: i64,
    /// Rows.
    pub rows: i64,
    /// Friction.
    pub friction: f64,
    /// Pressure (Pa).
    pub pressure_pa: f64,
    /// `uniform` or `random`.
    pub orientation: String,
    /// `dynamic` or `quasi_static`.
    pub mode: String,
    /// Mesh size (m).
    pub mesh_size_m: f64,
    /// Element order.
    pub element_order: i64,
    /// Usable sweep points in the ensemble (angles or configurations; a
    /// job stands for `weight` of them).
    pub n: i64,
    /// The distinct simulations behind them.
    pub n_jobs: i64,
    /// Of which unflagged.
    pub n_valid: i64,
    /// Mean `G~`.
    pub g_tilde_mean: f64,
    /// Sample standard deviation of `G~` (the error bar); `None` for one member.
    pub g_tilde_sd: Option<f64>,
    /// Standard error of the mean `G~`.
    pub g_tilde_sem: Option<f64>,
    /// Mean `G` (Pa).
    pub g_mean_pa: f64,
    /// Mean anisotropy `lambda_max - lambda_min`.
    pub anisotropy_mean: f64,
}

/// The ensembles of `filter`'s campaign (all campaigns without one), ordered
/// by campaign, size, orientation, amplitude and lobes.
pub fn ensemble(store: &Store, filter: &Filter) -> Result<Vec<EnsembleRow>> {
    let mut sql = String::from(
        "SELECT campaign, lobes, amplitude_r, n_grains, columns, rows, friction, pressure_pa, orientation, mode,
                mesh_size_m, element_order, n, n_valid, g_tilde_mean, g_tilde_sd, g_tilde_sem, g_mean_pa, anisotropy_mean,
                n_jobs
         FROM ensemble",
    );
    let mut args: Vec<SqlValue> = Vec::new();
    if let Some(c) = &filter.campaign {
        sql.push_str(" WHERE campaign = ?");
        args.push(c.clone().into());
    }
    sql.push_str(" ORDER BY campaign, n_grains, orientation, friction, pressure_pa, mode, mesh_size_m, element_order, amplitude_r, lobes");
    let mut stmt = store.conn().prepare(&sql)?;
    let rows = stmt.query_map(rusqlite::params_from_iter(args), |r| {
        Ok(EnsembleRow {
            campaign: r.get(0)?,
            lobes: r.get(1)?,
            amplitude_r: r.get(2)?,
            n_grains: r.get(3)?,
            columns: r.get(4)?,
            rows: r.get(5)?,
            friction: r.get(6)?,
            pressure_pa: r.get(7)?,
            orientation: r.get(8)?,
            mode: r.get(9)?,
            mesh_size_m: r.get(10)?,
            element_order: r.get(11)?,
            n: r.get(12)?,
            n_valid: r.get(13)?,
            g_tilde_mean: r.get(14)?,
            g_tilde_sd: r.get(15)?,
            g_tilde_sem: r.get(16)?,
            g_mean_pa: r.get(17)?,
            anisotropy_mean: r.get(18)?,
            n_jobs: r.get(19)?,
        })
    })?;
    Ok(rows.collect::<std::result::Result<_, _>>()?)
}

fn cell(v: SqlValue) -> serde_json::Value {
    match v {
        SqlValue::Null => serde_json::Value::Null,
        SqlValue::Integer(i) => i.into(),
        SqlValue::Real(x) => serde_json::Number::from_f64(x).map_or(serde_json::Value::Null, serde_json::Value::Number),
        SqlValue::Text(s) => s.into(),
        SqlValue::Blob(b) => format!("({} bytes)", b.len()).into(),
    }
}

/// Rows of a query as (column names, JSON values).
fn query(store: &Store, sql: &str, args: Vec<SqlValue>) -> Result<(Vec<String>, Vec<Vec<serde_json::Value>>)> {
    let mut stmt = store.conn().prepare(sql)?;
    let names: Vec<String> = stmt.column_names().iter().map(|s| s.to_string()).collect();
    let n = names.len();
    let rows = stmt.query_map(rusqlite::params_from_iter(args), |r| {
        (0..n)
            .map(|i| r.get::<_, SqlValue>(i).map(cell))
            .collect::<std::result::Result<Vec<_>, _>>()
    })?;
    Ok((names, rows.collect::<std::result::Result<_, _>>()?))
}

/// Each result with its job's parameters and `G~` (the `job_g_tilde` view).
pub fn export_results(store: &Store, filter: &Filter) -> Result<(Vec<String>, Vec<Vec<serde_json::Value>>)> {
    let (mut sql, mut args) = (String::from("SELECT * FROM job_g_tilde"), Vec::new());
    if let Some(c) = &filter.campaign {
        sql.push_str(" WHERE campaign = ?");
        args.push(c.clone().into());
    }
    sql.push_str(" ORDER BY campaign, n_grains, lobes, amplitude_r, theta_deg, seed, job_id");
    query(store, &sql, args)
}

/// The per-step records of the campaign's jobs.
pub fn export_curves(store: &Store, filter: &Filter) -> Result<(Vec<String>, Vec<Vec<serde_json::Value>>)> {
    let (mut sql, mut args) = (String::from("SELECT c.* FROM curves c"), Vec::new());
    if let Some(camp) = &filter.campaign {
        sql.push_str(" JOIN campaign_jobs cj ON cj.job_id = c.job_id WHERE cj.campaign = ?");
        args.push(camp.clone().into());
    }
    sql.push_str(" ORDER BY c.job_id, c.step");
    query(store, &sql, args)
}
