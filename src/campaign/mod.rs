//! Campaigns: specs expanded into jobs, kept in a resumable SQLite store,
//! run by a worker pool, aggregated into `G~` with error bars
//! (PROTOCOL.md sections 5 to 7).

mod aggregate;
mod plan;
mod runner;
pub mod slurm;
mod spec;
mod store;

pub use aggregate::{ensemble, export_curves, export_results, EnsembleRow};
pub use plan::{estimated_cost_s, expand, grain_dofs, protocol_name, Job};
pub use runner::{install_ctrlc, run, DesignCache, RunOptions, RunSummary, STOP};
pub use spec::{CampaignSpec, OrientationSweep, SolverSetting};
pub use store::{
    now_s, stale_versions_sql, Claim, Counts, Filter, PlanReport, ProcessId, Store, Submission, MIGRATIONS,
    UNUSABLE_FLAGS,
};
