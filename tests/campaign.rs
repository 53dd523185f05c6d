//! The campaign runner on real processes and real SQLite files: planning,
//! concurrent workers, a SIGKILL and a restart, failures and panics,
//! shards and merges, bad specs, migrations, and the aggregation against a
//! hand computation.

mod common;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use metagrain::campaign::{ensemble, expand, CampaignSpec, Filter, ProcessId, Store};
use metagrain::experiment::Outcome;

const BIN: &str = env!("CARGO_BIN_EXE_metagrain");

/// A fresh directory for one test.
fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("metagrain-campaign-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

use common::spec;

fn write(d: &Path, file: &str, text: &str) -> PathBuf {
    let p = d.join(file);
    std::fs::write(&p, text).unwrap();
    p
}

fn metagrain(args: &[&str]) -> Output {
    Command::new(BIN).args(args).output().expect("metagrain runs")
}

fn ok(args: &[&str]) -> String {
    let o = metagrain(args);
    assert!(
        o.status.success(),
        "metagrain {args:?} failed: {}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8(o.stdout).unwrap()
}

fn spawn_run(db: &Path, extra: &[&str], env: &[(&str, &str)]) -> Child {
    let mut c = Command::new(BIN);
    c.args(["run", "--db", db.to_str().unwrap(), "--quiet", "--lease", "5"])
        .args(extra);
    for (k, v) in env {
        c.env(k, v);
    }
    c.stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn run")
}

fn scalar(db: &Path, sql: &str) -> i64 {
    let s = Store::open(db).unwrap();
    s.conn().query_row(sql, [], |r| r.get(0)).unwrap()
}

/// Every job done exactly once: one result and one `done` attempt each, no claim left.
fn assert_each_done_once(db: &Path) {
    let jobs = scalar(db, "SELECT COUNT(*) FROM jobs");
    assert!(jobs > 0);
    assert_eq!(scalar(db, "SELECT COUNT(*) FROM jobs WHERE state = 'done'"), jobs);
    assert_eq!(scalar(db, "SELECT COUNT(*) FROM results"), jobs);
    assert_eq!(
        scalar(db, "SELECT COUNT(*) FROM (SELECT job_id FROM attempts WHERE outcome = 'done' GROUP BY job_id HAVING COUNT(*) = 1)"),
        jobs
    );
    assert_eq!(scalar(db, "SELECT COUNT(*) FROM attempts WHERE outcome = 'done'"), jobs);
    assert_eq!(scalar(db, "SELECT COUNT(*) FROM attempts WHERE outcome IS NULL"), 0);
    assert_eq!(scalar(db, "SELECT COUNT(*) FROM jobs WHERE lease_owner IS NOT NULL"), 0);
    assert!(scalar(db, "SELECT COUNT(*) FROM curves") > 10 * jobs);
    // Each result carries the model version its job was planned at (its mode's).
    assert_eq!(
        scalar(
            db,
            "SELECT COUNT(*) FROM results r JOIN jobs j ON j.id = r.job_id WHERE r.model_version != j.model_version"
        ),
        0
    );
}

#[test]
fn planning_twice_adds_nothing_and_an_extension_adds_only_the_new_jobs() {
    let d = dir("plan");
    let db = d.join("c.sqlite");
    let a = write(&d, "a.json", &spec("t", &[2, 4], &[0.0, 20.0]));
    // Dry run: the total on the first line, nothing written.
    let out = ok(&["plan", a.to_str().unwrap(), "--db", db.to_str().unwrap(), "--dry-run"]);
    assert_eq!(out.lines().next().unwrap(), "6 jobs", "{out}");
    assert!(out.contains("1 grains:"), "{out}");
    assert!(!db.exists(), "a dry run writes nothing");
    let out = ok(&["plan", a.to_str().unwrap(), "--db", db.to_str().unwrap()]);
    assert!(out.contains("6 added, 0 already"), "{out}");
    let out = ok(&["plan", a.to_str().unwrap(), "--db", db.to_str().unwrap()]);
    assert!(out.contains("0 added, 6 already"), "{out}");
    // A new lobe number and a new angle: (3 designs + 1) x 3 angles = 12, of which 6 exist.
    let b = write(&d, "b.json", &spec("t", &[2, 4, 6], &[0.0, 20.0, 40.0]));
    let out = ok(&["plan", b.to_str().unwrap(), "--db", db.to_str().unwrap()]);
    assert!(out.contains("12 jobs") && out.contains("6 added, 6 already"), "{out}");
    assert_eq!(scalar(&db, "SELECT COUNT(*) FROM jobs"), 12);
    assert_eq!(scalar(&db, "SELECT COUNT(*) FROM campaign_jobs"), 12);
    // A job of an earlier model version in the campaign (its id hashes the
    // version): a new plan takes it out of the campaign, not out of the store.
    {
        let c = rusqlite::Connection::open(&db).unwrap();
        c.execute_batch(
            "INSERT INTO jobs SELECT 'old' || substr(id, 4), lobes, amplitude_r, columns, rows, n_grains, friction,
               pressure_pa, orientation, theta_deg, seed, mode, dt_s, mesh_size_m, element_order, group_key, shard_key,
               model_version - 1, params_json, state, attempts, lease_owner, lease_expires, last_error, created_at
               FROM jobs LIMIT 1;
             INSERT INTO campaign_jobs (campaign, job_id) SELECT 't', id FROM jobs WHERE id LIKE 'old%';",
        )
        .unwrap();
    }
    // The SQL the plan's note gives finds it, and only it.
    let stale = format!(
        "SELECT COUNT(*) FROM jobs WHERE {}",
        metagrain::campaign::stale_versions_sql()
    );
    assert_eq!(scalar(&db, &stale), 1);
    // Each re-plan: what it says, then the campaign's members; the store keeps all 13 jobs.
    let replan = |spec: &Path, says: [&str; 2], members: i64| {
        let out = ok(&["plan", spec.to_str().unwrap(), "--db", db.to_str().unwrap()]);
        assert!(says.iter().all(|s| out.contains(s)), "{out}");
        assert_eq!(scalar(&db, "SELECT COUNT(*) FROM campaign_jobs"), members);
        assert_eq!(scalar(&db, "SELECT COUNT(*) FROM jobs"), 13);
    };
    replan(&b, ["0 added, 12 already", "1 jobs of an earlier plan"], 12);
    // A narrower spec again: its campaign is the 6 jobs it holds; the others stay stored.
    replan(&a, ["0 added, 6 already", "6 jobs of an earlier plan"], 6);
    ok(&["plan", b.to_str().unwrap(), "--db", db.to_str().unwrap()]);
    // Ids hash the complete parameters: the same spec gives the same ids in another process.
    let ids1: Vec<String> = expand(&CampaignSpec::from_json(&spec("t", &[2, 4, 6], &[0.0, 20.0, 40.0])).unwrap())
        .unwrap()
        .into_iter()
        .map(|j| j.id)
        .collect();
    let store = Store::open(&db).unwrap();
    let mut stored: Vec<String> = store
        .conn()
        .prepare("SELECT job_id FROM campaign_jobs WHERE campaign = 't'")
        .unwrap()
        .query_map([], |r| r.get(0))
        .unwrap()
        .map(|r| r.unwrap())
        .collect();
    let mut ids = ids1.clone();
    ids.sort();
    stored.sort();
    assert_eq!(ids, stored);
}

#[test]
fn bad_specs_name_the_field_and_write_nothing() {
    let d = dir("bad");
    let db = d.join("c.sqlite");
    let good = write(&d, "good.json", &spec("t", &[2], &[0.0]));
    ok(&["plan", good.to_str().unwrap(), "--db", db.to_str().unwrap()]);
    let before = std::fs::read(&db).unwrap();
    let cases: Vec<(serde_json::Value, &str, &str)> = vec![
        (
            serde_json::json!({"name": "t", "sweep": {"amplitude": [0.16], "lobez": [2]}}),
            "$.sweep.lobez",
            "one of the fields",
        ),
        (
            serde_json::json!({"name": "t", "sweep": {"amplitude": ["0.16"], "lobes": [2]}}),
            "$.sweep.amplitude[0]",
            "an amplitude A in [0, 0.5)",
        ),
        (
            serde_json::json!({"name": "t", "sweep": {"amplitude": [0.16], "lobes": [2, 300]}}),
            "$.sweep.lobes[1]",
            "an integer from 0 to 256",
        ),
        (
            serde_json::json!({"name": "t", "sweep": {"amplitude": [0.16], "lobes": [2], "pressure_pa": [-1]}}),
            "$.sweep.pressure_pa[0]",
            "a pressure in (0, 1e9] Pa",
        ),
        (
            serde_json::json!({"name": "t", "base": {"protocol": {"presure_pa": 1}}, "sweep": {"amplitude": [0.16], "lobes": [2]}}),
            "$.base.protocol.presure_pa",
            "pressure_pa",
        ),
        (
            serde_json::json!({"name": "t", "base": {"protocol": {"pressure_pa": -5}}, "sweep": {"amplitude": [0.16], "lobes": [2]}}),
            "$.base: protocol.pressure_pa (pressure P)",
            "a finite pressure > 0",
        ),
        (
            serde_json::json!({"name": "t", "base": {"protocol": {"equilibrium_force_rel": 0}}, "sweep": {"amplitude": [0.16], "lobes": [2]}}),
            "$.base: protocol.equilibrium_force_rel (equilibrium force fraction)",
            "a finite fraction > 0 of P Lx",
        ),
        (
            serde_json::json!({"name": "t", "sweep": {"amplitude": [0.49], "lobes": [2]}}),
            "$.sweep.amplitude[0] with $.sweep.lobes[0]",
            "void",
        ),
        (
            serde_json::json!({"name": "t", "sweep": {"amplitude": [0.16], "lobes": [2], "sizes": [{"columns": 2, "rows": 4}]}}),
            "$.sweep.sizes[0]",
            "odd",
        ),
        (
            serde_json::json!({"name": "t", "sweep": {"amplitude": [0.16], "lobes": [2], "orientation": [{"protocol": "spiral"}]}}),
            "$.sweep.orientation[0].protocol",
            "\"uniform\" or \"random\"",
        ),
        (
            serde_json::json!({"name": "t t", "sweep": {"amplitude": [0.16], "lobes": [2]}}),
            "$.name",
            "letters, digits",
        ),
        (
            serde_json::json!({"name": "t", "sweep": {"amplitude": [0.16], "lobes": [2], "solver": [{"mode": "dynamic", "order": 3}]}}),
            "$.sweep.solver[0].order",
            "1 or 2",
        ),
        (
            serde_json::json!({"name": "t", "preset": "quick", "sweep": {"amplitude": [0.16], "lobes": [2]}}),
            "$.preset",
            "\"fast\", \"paper\" or \"accurate\"",
        ),
    ];
    for (i, (bad, path, accepted)) in cases.iter().enumerate() {
        let f = write(&d, &format!("bad{i}.json"), &bad.to_string());
        let o = metagrain(&["plan", f.to_str().unwrap(), "--db", db.to_str().unwrap()]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "case {i} accepted");
        assert!(err.contains(path) && err.contains(accepted), "case {i}: {err}");
        // A fresh store is not even created.
        let fresh = d.join(format!("fresh{i}.sqlite"));
        assert!(
            !metagrain(&["plan", f.to_str().unwrap(), "--db", fresh.to_str().unwrap()])
                .status
                .success()
        );
        assert!(!fresh.exists(), "case {i} created a store");
    }
    assert_eq!(std::fs::read(&db).unwrap(), before, "a bad spec changed the store");
}

#[test]
fn two_run_processes_complete_every_job_exactly_once() {
    let d = dir("two");
    let db = d.join("c.sqlite");
    let s = write(&d, "s.json", &spec("t", &[2, 4, 6], &[0.0, 20.0, 40.0, 60.0]));
    ok(&["plan", s.to_str().unwrap(), "--db", db.to_str().unwrap()]);
    let mut a = spawn_run(&db, &["--workers", "1"], &[]);
    let mut b = spawn_run(&db, &["--workers", "1"], &[]);
    assert!(a.wait().unwrap().success() && b.wait().unwrap().success());
    assert_each_done_once(&db);
    // Both processes took part.
    assert_eq!(scalar(&db, "SELECT COUNT(DISTINCT pid) FROM attempts"), 2);
}

#[test]
fn a_run_killed_mid_campaign_resumes_with_nothing_lost_or_done_twice() {
    let d = dir("kill");
    let db = d.join("c.sqlite");
    let s = write(&d, "s.json", &spec("t", &[2, 4, 6], &[0.0, 20.0, 40.0, 60.0, 80.0]));
    ok(&["plan", s.to_str().unwrap(), "--db", db.to_str().unwrap()]);
    let total = scalar(&db, "SELECT COUNT(*) FROM jobs");
    let mut child = spawn_run(&db, &["--workers", "1"], &[]);
    let t0 = Instant::now();
    while scalar(&db, "SELECT COUNT(*) FROM jobs WHERE state = 'done'") < 3 {
        assert!(t0.elapsed() < Duration::from_secs(120), "no progress");
        std::thread::sleep(Duration::from_millis(20));
    }
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    let done = scalar(&db, "SELECT COUNT(*) FROM jobs WHERE state = 'done'");
    assert!(done < total, "the campaign finished before the kill");
    // The restart releases the dead process's claim at once (its lease of 5 s has not expired).
    let t1 = Instant::now();
    let out = ok(&["run", "--db", db.to_str().unwrap(), "--workers", "2"]);
    assert!(out.contains("finished"), "{out}");
    assert_each_done_once(&db);
    let abandoned = scalar(&db, "SELECT COUNT(*) FROM attempts WHERE outcome = 'abandoned'");
    assert!(abandoned <= 1, "{abandoned}");
    if abandoned == 1 {
        assert!(out.contains("released 1 claims"), "{out}");
    }
    assert!(t1.elapsed() < Duration::from_secs(60));
}

#[test]
fn failing_and_panicking_jobs_keep_their_errors_and_the_others_go_on() {
    let d = dir("fail");
    let db = d.join("c.sqlite");
    let s = write(&d, "s.json", &spec("t", &[2], &[0.0, 20.0, 40.0]));
    ok(&["plan", s.to_str().unwrap(), "--db", db.to_str().unwrap()]);
    let mut c = spawn_run(
        &db,
        &["--workers", "2", "--max-attempts", "2"],
        &[("METAGRAIN_FAULT", "panic@20,error@40")],
    );
    assert!(c.wait().unwrap().success());
    // 2 designs x 3 angles: the 2 jobs at 20 degrees panicked twice each,
    // the 2 at 40 failed numerically once each (a numerical failure repeats
    // exactly: no second attempt), the rest done.
    assert_eq!(scalar(&db, "SELECT COUNT(*) FROM jobs WHERE state = 'done'"), 2);
    assert_eq!(
        scalar(
            &db,
            "SELECT COUNT(*) FROM jobs WHERE state = 'failed' AND attempts = 2 AND theta_deg = 20"
        ),
        2
    );
    assert_eq!(
        scalar(
            &db,
            "SELECT COUNT(*) FROM jobs WHERE state = 'failed' AND attempts = 1 AND theta_deg = 40"
        ),
        2
    );
    assert_eq!(
        scalar(&db, "SELECT COUNT(*) FROM jobs WHERE state = 'failed' AND theta_deg = 20 AND last_error LIKE 'panic: injected fault%'"),
        2
    );
    assert_eq!(
        scalar(&db, "SELECT COUNT(*) FROM jobs WHERE state = 'failed' AND theta_deg = 40 AND last_error LIKE 'numerical failure: injected fault%'"),
        2
    );
    assert_eq!(
        scalar(
            &db,
            "SELECT COUNT(*) FROM attempts WHERE outcome = 'failed' AND error IS NOT NULL"
        ),
        6
    );
    let status = ok(&["status", "--db", db.to_str().unwrap()]);
    assert!(status.contains("injected fault"), "{status}");
    // retry requeues them; without the fault they complete.
    assert!(ok(&["retry", "--db", db.to_str().unwrap()]).contains("4 failed jobs requeued"));
    ok(&["run", "--db", db.to_str().unwrap(), "--quiet"]);
    assert_eq!(scalar(&db, "SELECT COUNT(*) FROM jobs WHERE state = 'done'"), 6);
    assert_eq!(scalar(&db, "SELECT COUNT(*) FROM results"), 6);
}

/// The rows of a query, each as its values joined by `|`.
fn rows_of(conn: &rusqlite::Connection, sql: &str) -> Vec<String> {
    let mut stmt = conn.prepare(sql).unwrap();
    let n = stmt.column_count();
    let rows = stmt
        .query_map([], |r| {
            Ok((0..n)
                .map(|i| format!("{:?}", r.get::<_, rusqlite::types::Value>(i).unwrap()))
                .collect::<Vec<_>>()
                .join("|"))
        })
        .unwrap();
    rows.map(|r| r.unwrap()).collect()
}

fn dump(db: &Path) -> Vec<String> {
    let s = Store::open(db).unwrap();
    let mut out = Vec::new();
    for t in ["campaigns", "jobs", "campaign_jobs", "attempts", "results", "curves"] {
        let rows = rows_of(s.conn(), &format!("SELECT * FROM {t} ORDER BY 1, 2"));
        out.extend(rows.into_iter().map(|r| format!("{t}: {r}")));
    }
    out
}

#[test]
fn shards_cover_every_job_once_and_merging_twice_equals_merging_once() {
    let d = dir("shard");
    let s = write(&d, "s.json", &spec("t", &[2, 4], &[0.0, 20.0, 40.0]));
    let main = d.join("main.sqlite");
    ok(&["plan", s.to_str().unwrap(), "--db", main.to_str().unwrap()]);
    let total = scalar(&main, "SELECT COUNT(*) FROM jobs");
    let mut shards = Vec::new();
    let mut seen = std::collections::BTreeSet::new();
    for i in 0..3 {
        let p = d.join(format!("shard{i}.sqlite"));
        ok(&["plan", s.to_str().unwrap(), "--db", p.to_str().unwrap()]);
        ok(&[
            "run",
            "--db",
            p.to_str().unwrap(),
            "--shard",
            &format!("{i}/3"),
            "--quiet",
        ]);
        let st = Store::open(&p).unwrap();
        let done: Vec<String> = st
            .conn()
            .prepare("SELECT id FROM jobs WHERE state = 'done'")
            .unwrap()
            .query_map([], |r| r.get(0))
            .unwrap()
            .map(|r| r.unwrap())
            .collect();
        for id in done {
            assert!(seen.insert(id), "a job in two shards");
        }
        shards.push(p);
    }
    assert_eq!(seen.len() as i64, total, "the shards cover every job");
    let args: Vec<&str> = ["merge"]
        .into_iter()
        .chain(shards.iter().map(|p| p.to_str().unwrap()))
        .chain(["--into", main.to_str().unwrap()])
        .collect();
    ok(&args);
    assert_each_done_once(&main);
    let once = dump(&main);
    ok(&args);
    assert_eq!(dump(&main), once, "merging again changed the store");
}

#[test]
fn a_store_of_the_first_schema_version_is_migrated_in_place_without_loss() {
    let d = dir("migrate");
    let db = d.join("old.sqlite");
    // A store of schema version 1 holding a planned campaign: its rows as
    // version 1 knew them, copied from a store planned now.
    let spec = CampaignSpec::from_json(&spec("t", &[2], &[0.0, 20.0])).unwrap();
    let jobs = expand(&spec).unwrap();
    let planned = d.join("planned.sqlite");
    Store::open(&planned).unwrap().plan(&spec, &jobs).unwrap();
    {
        let old = Store::open_at_version(&db, 1).unwrap();
        assert_eq!(old.version().unwrap(), 1);
        old.conn()
            .execute_batch(&format!(
                "ATTACH DATABASE '{}' AS p;
                 INSERT INTO campaigns SELECT * FROM p.campaigns;
                 INSERT INTO jobs SELECT * FROM p.jobs;
                 INSERT INTO campaign_jobs (campaign, job_id) SELECT campaign, job_id FROM p.campaign_jobs;
                 DETACH DATABASE p;",
                planned.display()
            ))
            .unwrap();
        let views: i64 = old
            .conn()
            .query_row("SELECT COUNT(*) FROM sqlite_master WHERE type = 'view'", [], |r| {
                r.get(0)
            })
            .unwrap();
        assert_eq!(views, 0);
    }
    // The version-1 rows, read without migrating.
    let rows = |sql: &str| rows_of(&rusqlite::Connection::open(&db).unwrap(), sql);
    let tables = [
        "SELECT * FROM campaigns ORDER BY 1",
        "SELECT * FROM jobs ORDER BY 1",
        "SELECT campaign, job_id FROM campaign_jobs ORDER BY 1, 2",
    ];
    let before: Vec<Vec<String>> = tables.iter().map(|t| rows(t)).collect();
    assert_eq!(before[1].len(), 4);
    let mut store = Store::open(&db).unwrap();
    assert_eq!(store.version().unwrap(), metagrain::campaign::MIGRATIONS.len());
    let after: Vec<Vec<String>> = tables.iter().map(|t| rows(t)).collect();
    assert_eq!(after, before, "migration changed the data");
    // Memberships planned before the weights stand for one sweep point each.
    let w: i64 = store
        .conn()
        .query_row("SELECT SUM(weight) FROM campaign_jobs", [], |r| r.get(0))
        .unwrap();
    assert_eq!(w, 4);
    let n: i64 = store
        .conn()
        .query_row("SELECT COUNT(*) FROM campaign_status", [], |r| r.get(0))
        .unwrap();
    assert_eq!(n, 1);
    // A result stored after the migrations keeps its discarded Newton
    // iterations beside the counted ones.
    let me = ProcessId::current();
    let c = store.claim(&me, "test", &Filter::default(), 60.0).unwrap().unwrap();
    assert!(store.complete(&c, &outcome(1.0)).unwrap());
    let (counted, discarded): (i64, Option<i64>) = store
        .conn()
        .query_row(
            "SELECT newton_iterations, discarded_newton_iterations FROM results WHERE job_id = ?1",
            [&c.job_id],
            |r| Ok((r.get(0)?, r.get(1)?)),
        )
        .unwrap();
    assert_eq!((counted, discarded), (30, Some(7)));
}

/// A result stored before migration 5 reads NULL discarded Newton
/// iterations (not counted then), and the migration keeps the rest of it.
#[test]
fn a_result_stored_before_the_discarded_iterations_reads_null() {
    let d = dir("discarded");
    let db = d.join("c.sqlite");
    let spec = CampaignSpec::from_json(&spec("t", &[2], &[0.0])).unwrap();
    let jobs = expand(&spec).unwrap();
    {
        let mut old = Store::open_at_version(&db, 4).unwrap();
        old.plan(&spec, &jobs).unwrap();
        old.conn()
            .execute(
                "INSERT INTO results (job_id, attempt_id, g_pa, fit_r2, fit_points, anisotropy, anisotropy_contacts,
                   compression_strain, max_strain, fx_before_shear, max_penetration_rel, max_regularisation_moment,
                   valid, usable, flags, steps, newton_iterations, dofs_per_grain, wall_s, setup_s, steps_s,
                   code_version, model_version, finished_at)
                 VALUES (?1, 'a', 1e5, 0.99, 10, 0.1, 3, 0.005, 0.02, 0.0, 1e-3, 0.0, 1, 1, '[]', 10, 30, 100,
                   0.1, 0.01, 0.09, 'old', 22, 0.0)",
                [&jobs[0].id],
            )
            .unwrap();
    }
    let store = Store::open(&db).unwrap();
    assert_eq!(store.version().unwrap(), metagrain::campaign::MIGRATIONS.len());
    let (g, counted, discarded): (f64, i64, Option<i64>) = store
        .conn()
        .query_row(
            "SELECT g_pa, newton_iterations, discarded_newton_iterations FROM results WHERE job_id = ?1",
            [&jobs[0].id],
            |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)),
        )
        .unwrap();
    assert_eq!((g, counted, discarded), (1e5, 30, None));
}

/// A synthetic outcome with modulus `g`.
fn outcome(g: f64) -> Outcome {
    Outcome {
        g_pa: g,
        fit_r2: 0.99,
        fit_points: 10,
        anisotropy: 0.1,
        anisotropy_contacts: 3,
        compression_strain: 0.005,
        max_strain: 0.02,
        fx_before_shear: 0.0,
        max_penetration_rel: 1e-3,
        max_regularisation_moment: 0.0,
        steps: 10,
        newton_iterations: 30,
        discarded_newton_iterations: 7,
        model_version: metagrain::experiment::DYNAMIC_MODEL_VERSION,
        dofs_per_grain: 100,
        n_grains: 1,
        wall_s: 0.1,
        setup_s: 0.01,
        steps_s: 0.09,
        valid: true,
        flags: vec![],
        curve: vec![],
    }
}

#[test]
fn aggregation_matches_a_hand_computation() {
    let d = dir("agg");
    let db = d.join("c.sqlite");
    let spec = CampaignSpec::from_json(&spec("t", &[2], &[0.0, 20.0, 40.0])).unwrap();
    let jobs = expand(&spec).unwrap();
    let mut store = Store::open(&db).unwrap();
    store.plan(&spec, &jobs).unwrap();
    // Reference G 1, 2, 3 (mean 2); peanut G 1, 1.5, 3.5 over the three angles.
    let me = ProcessId::current();
    let g_of = |j: &metagrain::campaign::Job| {
        let theta = match j.params.orientation {
            metagrain::geometry::OrientationProtocol::Uniform { theta_deg } => theta_deg,
            _ => unreachable!(),
        };
        let k = (theta / 20.0) as usize;
        if j.params.design.is_reference() {
            [1.0, 2.0, 3.0][k]
        } else {
            [1.0, 1.5, 3.5][k]
        }
    };
    while let Some(c) = store.claim(&me, "test", &Filter::default(), 60.0).unwrap() {
        let j = jobs.iter().find(|j| j.id == c.job_id).unwrap();
        assert!(store.complete(&c, &outcome(g_of(j))).unwrap());
    }
    let rows = ensemble(&store, &Filter::default()).unwrap();
    assert_eq!(rows.len(), 2);
    let peanut = rows.iter().find(|r| r.lobes == 2).unwrap();
    let reference = rows.iter().find(|r| r.lobes == 0).unwrap();
    // By hand: G~ = G / 2 -> 0.5, 0.75, 1.75: mean 1.0, sample sd sqrt(((0.5)^2 + (0.25)^2 + (0.75)^2) / 2).
    let sd = ((0.25f64 + 0.0625 + 0.5625) / 2.0).sqrt();
    assert!((peanut.g_tilde_mean - 1.0).abs() < 1e-12, "{peanut:?}");
    assert!((peanut.g_tilde_sd.unwrap() - sd).abs() < 1e-12, "{peanut:?}");
    assert!((peanut.g_tilde_sem.unwrap() - sd / 3f64.sqrt()).abs() < 1e-12);
    assert_eq!(peanut.n, 3);
    assert!((reference.g_tilde_mean - 1.0).abs() < 1e-12);
    assert!((reference.g_tilde_sd.unwrap() - 0.5).abs() < 1e-12, "{reference:?}");
    assert!((peanut.g_mean_pa - 2.0).abs() < 1e-12);
    // The command prints the same numbers (JSON), from the same view.
    let out = ok(&["aggregate", "--db", db.to_str().unwrap(), "--format", "json"]);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let p = v.as_array().unwrap().iter().find(|r| r["lobes"] == 2).unwrap();
    assert!((p["g_tilde_sd"].as_f64().unwrap() - sd).abs() < 1e-12);
    // And each job's G~ in the job_g_tilde view.
    let g: f64 = store
        .conn()
        .query_row(
            "SELECT g_tilde FROM job_g_tilde WHERE lobes = 2 AND theta_deg = 40",
            [],
            |r| r.get(0),
        )
        .unwrap();
    assert!((g - 1.75).abs() < 1e-12);
}

#[test]
fn angles_a_symmetry_period_apart_are_one_job_counted_for_each_in_the_ensemble() {
    // The peanut (N_lobe 2) repeats every 180 degrees: 0 and 180 are one
    // simulation, 20 and 200 another; the donut's five angles are five.
    let d = dir("weights");
    let db = d.join("c.sqlite");
    let spec = CampaignSpec::from_json(&spec("t", &[2], &[0.0, 20.0, 180.0, 200.0, 40.0])).unwrap();
    let jobs = expand(&spec).unwrap();
    let theta = |j: &metagrain::campaign::Job| match j.params.orientation {
        metagrain::geometry::OrientationProtocol::Uniform { theta_deg } => theta_deg,
        _ => unreachable!(),
    };
    let peanut: Vec<(f64, u32)> = jobs
        .iter()
        .filter(|j| !j.params.design.is_reference())
        .map(|j| (theta(j), j.weight))
        .collect();
    assert_eq!(peanut, vec![(0.0, 2), (20.0, 2), (40.0, 1)]);
    assert_eq!(jobs.iter().filter(|j| j.params.design.is_reference()).count(), 5);
    assert!(jobs
        .iter()
        .filter(|j| j.params.design.is_reference())
        .all(|j| j.weight == 1));
    let mut store = Store::open(&db).unwrap();
    store.plan(&spec, &jobs).unwrap();
    // Planning again, or with an angle listed twice, weights nothing twice.
    let twice = CampaignSpec::from_json(&common::spec("t", &[2], &[0.0, 20.0, 180.0, 200.0, 40.0, 180.0])).unwrap();
    store.plan(&twice, &expand(&twice).unwrap()).unwrap();
    let w: Vec<i64> = {
        let mut st = store
            .conn()
            .prepare("SELECT cj.weight FROM campaign_jobs cj JOIN jobs j ON j.id = cj.job_id WHERE j.lobes = 2 ORDER BY j.theta_deg")
            .unwrap();
        st.query_map([], |r| r.get(0)).unwrap().map(|r| r.unwrap()).collect()
    };
    assert_eq!(w, vec![2, 2, 1]);
    // Reference G 2 at every angle; the peanut's G 1, 1.5 and 3.5 at 0, 20, 40.
    let me = ProcessId::current();
    while let Some(c) = store.claim(&me, "test", &Filter::default(), 60.0).unwrap() {
        let j = jobs.iter().find(|j| j.id == c.job_id).unwrap();
        let g = if j.params.design.is_reference() {
            2.0
        } else {
            [1.0, 1.5, 3.5][(theta(j) / 20.0) as usize]
        };
        assert!(store.complete(&c, &outcome(g)).unwrap());
    }
    // By hand over the five listed angles: G~ 0.5, 0.75, 0.5, 0.75, 1.75.
    let listed = [0.5, 0.75, 0.5, 0.75, 1.75];
    let mean = listed.iter().sum::<f64>() / 5.0;
    let sd = (listed.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / 4.0).sqrt();
    let rows = ensemble(&store, &Filter::default()).unwrap();
    let p = rows.iter().find(|r| r.lobes == 2).unwrap();
    assert_eq!((p.n, p.n_jobs, p.n_valid), (5, 3, 5), "{p:?}");
    assert!((p.g_tilde_mean - mean).abs() < 1e-12, "{p:?}");
    assert!((p.g_tilde_sd.unwrap() - sd).abs() < 1e-12, "{p:?} against {sd}");
    assert!((p.g_tilde_sem.unwrap() - sd / 5f64.sqrt()).abs() < 1e-12, "{p:?}");
    assert!((p.g_mean_pa - 2.0 * mean).abs() < 1e-12, "{p:?}");
    let r = rows.iter().find(|r| r.lobes == 0).unwrap();
    assert_eq!((r.n, r.n_jobs), (5, 5));
}

#[test]
fn the_paper_uniform_campaign_runs_each_distinct_angle_once() {
    // 30 angles (0 to 348 in steps of 12) reduced modulo 360 / N_lobe: the
    // distinct ones are 30 / (the number of k in 0..30 with 12 k a multiple
    // of the period); every design's weights add up to the 30.
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/campaigns/paper-uniform.json");
    let jobs = expand(&CampaignSpec::from_file(Path::new(path)).unwrap()).unwrap();
    let expected = [
        (0, 30),
        (2, 15),
        (3, 10),
        (4, 15),
        (5, 6),
        (6, 5),
        (7, 30),
        (8, 15),
        (9, 10),
        (10, 3),
        (11, 30),
        (12, 5),
        (18, 5),
        (26, 15),
        (42, 5),
    ];
    for n_grains in [1, 5, 39] {
        for (lobes, distinct) in expected {
            let of: Vec<&metagrain::campaign::Job> = jobs
                .iter()
                .filter(|j| j.params.design.lobes() == lobes && j.params.layout().unwrap().n_grains() == n_grains)
                .collect();
            assert_eq!(of.len(), distinct, "N_lobe {lobes}, {n_grains} grains");
            assert!(
                of.iter().all(|j| j.weight as usize * distinct == 30),
                "N_lobe {lobes}: equal weights"
            );
        }
    }
    assert_eq!(jobs.len(), 3 * 199);
}

#[test]
fn the_json_schema_lists_exactly_the_parameters_the_spec_reader_accepts() {
    let schema: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/schema/campaign.schema.json")).unwrap(),
    )
    .unwrap();
    let defaults = serde_json::to_value(metagrain::experiment::SimulationParams::new(
        metagrain::geometry::Design::DONUT,
        1,
        1,
    ))
    .unwrap();
    // Every object of the defaults against the schema's properties, recursively.
    fn check(schema: &serde_json::Value, value: &serde_json::Value, path: &str) {
        let props = schema["properties"]
            .as_object()
            .unwrap_or_else(|| panic!("{path}: no properties"));
        let want: std::collections::BTreeSet<&str> = value.as_object().unwrap().keys().map(String::as_str).collect();
        let have: std::collections::BTreeSet<&str> = props.keys().map(String::as_str).collect();
        assert_eq!(have, want, "{path}");
        for (k, v) in value.as_object().unwrap() {
            if v.is_object() && props[k].get("properties").is_some() {
                check(&props[k], v, &format!("{path}.{k}"));
            }
        }
    }
    let mut base = defaults.clone();
    for k in ["design", "columns", "rows", "orientation"] {
        base.as_object_mut().unwrap().remove(k);
    }
    // The optional parameters, absent from the defaults' document.
    assert!(base.get("corotation_threshold_rad").is_none());
    base["corotation_threshold_rad"] = serde_json::json!(1e-3);
    check(&schema["properties"]["base"], &base, "$.base");
    let modes = schema["properties"]["base"]["properties"]["mode"]["oneOf"]
        .as_array()
        .unwrap();
    for (m, mode) in modes.iter().zip([
        metagrain::experiment::Mode::DYNAMIC,
        metagrain::experiment::Mode::QUASI_STATIC,
    ]) {
        check(m, &serde_json::to_value(mode).unwrap(), "$.base.mode");
    }
    let sweep: std::collections::BTreeSet<&str> = schema["properties"]["sweep"]["properties"]
        .as_object()
        .unwrap()
        .keys()
        .map(String::as_str)
        .collect();
    assert_eq!(
        sweep,
        [
            "amplitude",
            "friction",
            "lobes",
            "orientation",
            "pressure_pa",
            "sizes",
            "solver"
        ]
        .into_iter()
        .collect()
    );
}

#[test]
fn every_campaign_in_the_repository_reads_and_plans() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/campaigns");
    let mut n = 0;
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "json") {
            let spec = CampaignSpec::from_file(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            assert!(!expand(&spec).unwrap().is_empty());
            n += 1;
        }
    }
    assert!(n >= 1);
}

#[test]
fn ctrl_c_stops_cleanly_with_nothing_left_claimed() {
    let d = dir("sigint");
    let db = d.join("c.sqlite");
    let s = write(&d, "s.json", &spec("t", &[2, 4, 6], &[0.0, 20.0, 40.0, 60.0, 80.0]));
    ok(&["plan", s.to_str().unwrap(), "--db", db.to_str().unwrap()]);
    let mut child = spawn_run(&db, &["--workers", "2"], &[]);
    let t0 = Instant::now();
    while scalar(&db, "SELECT COUNT(*) FROM jobs WHERE state = 'done'") < 2 {
        assert!(t0.elapsed() < Duration::from_secs(120), "no progress");
        std::thread::sleep(Duration::from_millis(10));
    }
    let pid = child.id().to_string();
    assert!(Command::new("kill").args(["-INT", &pid]).status().unwrap().success());
    let status = child.wait().unwrap();
    assert!(status.success(), "{status:?}");
    let total = scalar(&db, "SELECT COUNT(*) FROM jobs");
    let done = scalar(&db, "SELECT COUNT(*) FROM jobs WHERE state = 'done'");
    assert!(done < total, "finished before the stop");
    assert_eq!(
        scalar(
            &db,
            "SELECT COUNT(*) FROM jobs WHERE state = 'running' OR lease_owner IS NOT NULL"
        ),
        0
    );
    assert_eq!(scalar(&db, "SELECT COUNT(*) FROM attempts WHERE outcome IS NULL"), 0);
    // Released jobs are pending again, their attempts not counted.
    assert_eq!(
        scalar(
            &db,
            "SELECT COUNT(*) FROM jobs j WHERE state = 'pending' AND attempts != 0"
        ),
        0
    );
    ok(&["run", "--db", db.to_str().unwrap(), "--quiet"]);
    assert_each_done_once_but_released(&db);
}

/// As `assert_each_done_once`, allowing released attempts.
fn assert_each_done_once_but_released(db: &Path) {
    let jobs = scalar(db, "SELECT COUNT(*) FROM jobs");
    assert_eq!(scalar(db, "SELECT COUNT(*) FROM results"), jobs);
    assert_eq!(scalar(db, "SELECT COUNT(*) FROM attempts WHERE outcome = 'done'"), jobs);
    assert_eq!(
        scalar(
            db,
            "SELECT COUNT(*) FROM attempts WHERE outcome NOT IN ('done', 'released')"
        ),
        0
    );
}

#[test]
fn a_worker_whose_lease_was_taken_over_cannot_overwrite_the_newer_attempt() {
    let d = dir("lease");
    let db = d.join("c.sqlite");
    let spec = CampaignSpec::from_json(&spec("t", &[2], &[0.0])).unwrap();
    let jobs = expand(&spec).unwrap();
    let mut store = Store::open(&db).unwrap();
    store.plan(&spec, &jobs).unwrap();
    let me = ProcessId::current();
    let filter = Filter::default();
    let first = store.claim(&me, "slow", &filter, 0.05).unwrap().unwrap();
    std::thread::sleep(Duration::from_millis(100));
    // The lease expired: the job goes back to pending and another worker takes it.
    assert_eq!(store.recover(&me).unwrap(), 1);
    let mut other = Store::open(&db).unwrap();
    let mut second = other.claim(&me, "fast", &filter, 60.0).unwrap().unwrap();
    while second.job_id != first.job_id {
        assert!(other.complete(&second, &outcome(1.0)).unwrap());
        second = other.claim(&me, "fast", &filter, 60.0).unwrap().unwrap();
    }
    assert!(
        !store.complete(&first, &outcome(9.0)).unwrap(),
        "the stale attempt wrote its result"
    );
    assert!(other.complete(&second, &outcome(2.0)).unwrap());
    let (g, attempt): (f64, String) = other
        .conn()
        .query_row(
            "SELECT g_pa, attempt_id FROM results WHERE job_id = ?1",
            [&first.job_id],
            |r| Ok((r.get(0)?, r.get(1)?)),
        )
        .unwrap();
    assert_eq!((g, attempt), (2.0, second.attempt_id.clone()));
    let outcomes: Vec<String> = other
        .conn()
        .prepare("SELECT outcome FROM attempts WHERE job_id = ?1 ORDER BY started_at")
        .unwrap()
        .query_map([&first.job_id], |r| r.get(0))
        .unwrap()
        .map(|r| r.unwrap())
        .collect();
    assert_eq!(outcomes, ["expired", "done"]);
}

#[test]
fn report_draws_every_figure_with_the_numbers_of_the_views() {
    let d = dir("report");
    let db = d.join("c.sqlite");
    // A small campaign under the name the figures read, run for real.
    let text = spec("paper-uniform", &[2, 4], &[0.0, 120.0, 240.0]);
    let s = write(&d, "s.json", &text);
    ok(&["plan", s.to_str().unwrap(), "--db", db.to_str().unwrap()]);
    ok(&["run", "--db", db.to_str().unwrap(), "--quiet"]);
    let out = d.join("figures");
    let printed = ok(&["report", "--db", db.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert!(printed.contains("8 figures"), "{printed}");
    let names = [
        "uniform_gtilde_vs_lobes",
        "uniform_reference_g_vs_size",
        "polar_gtilde_lobes_0",
        "polar_gtilde_lobes_2",
        "polar_gtilde_lobes_4",
        "polar_gtilde_lobes_42",
        "random_gtilde_vs_lobes",
        "gtilde_vs_anisotropy",
    ];
    let html = std::fs::read_to_string(out.join("index.html")).unwrap();
    for n in names {
        let png = std::fs::read(out.join(format!("{n}.png"))).unwrap();
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n", "{n}.png");
        let svg = std::fs::read_to_string(out.join(format!("{n}.svg"))).unwrap();
        assert!(svg.contains("<svg") && svg.contains("</svg>"), "{n}.svg");
        assert!(html.contains(&format!("{n}.png")), "index lacks {n}");
        assert!(out.join(format!("{n}.csv")).exists());
    }
    // The campaign is complete; the others are said not planned, on the figure and in its CSV.
    let svg = std::fs::read_to_string(out.join("random_gtilde_vs_lobes.svg")).unwrap();
    assert!(svg.contains("paper-random: not planned"));
    let csv = std::fs::read_to_string(out.join("uniform_gtilde_vs_lobes.csv")).unwrap();
    assert!(csv.contains("paper-uniform: complete, 9 jobs"), "{csv}");
    // The CSV holds exactly the ensemble view's numbers (one grain, N_lobe 2 and 4).
    let store = Store::open(&db).unwrap();
    let rows = ensemble(
        &store,
        &Filter {
            campaign: Some("paper-uniform".into()),
            shard: None,
        },
    )
    .unwrap();
    let data: Vec<Vec<String>> = csv
        .lines()
        .filter(|l| !l.starts_with('#') && !l.starts_with("series"))
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect();
    assert_eq!(data.len(), 2, "{csv}");
    for line in &data {
        assert_eq!(line[0], "1 grain");
        let lobes: f64 = line[1].parse().unwrap();
        let r = rows
            .iter()
            .find(|r| r.lobes as f64 == lobes && r.n_grains == 1)
            .unwrap();
        assert_eq!(line[2].parse::<f64>().unwrap(), r.g_tilde_mean);
        assert_eq!(line[3].parse::<f64>().unwrap(), r.g_tilde_sd.unwrap());
        // Its members: the usable sweep points and the unflagged among them.
        assert_eq!(line[4].parse::<i64>().unwrap(), r.n);
        assert_eq!(line[5].parse::<i64>().unwrap(), r.n_valid);
    }
    // And `aggregate --format csv` prints the same means.
    let agg = ok(&["aggregate", "--db", db.to_str().unwrap(), "--format", "csv"]);
    for r in rows.iter().filter(|r| r.lobes > 0) {
        assert!(agg.contains(&r.g_tilde_mean.to_string()), "{agg}");
    }
    // The polar CSV holds each job's G~ of the job_g_tilde view.
    let polar = std::fs::read_to_string(out.join("polar_gtilde_lobes_2.csv")).unwrap();
    let g_at = |theta: i64| -> f64 {
        store
            .conn()
            .query_row(
                "SELECT g_tilde FROM job_g_tilde WHERE lobes = 2 AND theta_deg = ?1",
                [theta],
                |r| r.get(0),
            )
            .unwrap()
    };
    let (g, g60) = (g_at(120), g_at(60));
    assert!(polar.contains(&format!("1 grain,120,{g},")), "{polar}");
    // 240 degrees of the peanut were planned as its 60 (a period of 180 on);
    // the plot repeats each angle a period on: 120 at 300, 60 at 240.
    assert!(polar.contains(&format!("1 grain,300,{g},")), "{polar}");
    assert!(polar.contains(&format!("1 grain,240,{g60},")), "{polar}");
    // A job's picture reruns it with its stored parameters: the same G, and the SVG.
    let (job, g_pa): (String, f64) = store
        .conn()
        .query_row("SELECT job_id, g_pa FROM results ORDER BY job_id LIMIT 1", [], |r| {
            Ok((r.get(0)?, r.get(1)?))
        })
        .unwrap();
    let svg = d.join("job.svg");
    let out = ok(&[
        "picture",
        "--db",
        db.to_str().unwrap(),
        "--job",
        &job,
        "--svg",
        svg.to_str().unwrap(),
    ]);
    assert!(out.contains(&format!("G = {:.6} MPa", g_pa * 1e-6)), "{out} vs {g_pa}");
    assert!(std::fs::read_to_string(&svg).unwrap().contains("stroke=\"#c0392b\""));
}

/// Quasi-static jobs are planned and computed at the quasi-static model
/// version, dynamic ones at the dynamic version; the two modes of one
/// design are two jobs, and the store's SQL for stale jobs finds neither.
#[test]
fn each_mode_plans_and_computes_at_its_own_model_version() {
    use metagrain::experiment::{DYNAMIC_MODEL_VERSION, QUASI_STATIC_MODEL_VERSION};
    let d = dir("modes");
    let db = d.join("m.sqlite");
    let mut qs: serde_json::Value = serde_json::from_str(&spec("qs", &[2], &[0.0])).unwrap();
    qs["base"]["mode"] =
        serde_json::json!({ "kind": "quasi_static", "compression_increments": 5, "shear_increments": 6 });
    let a = write(&d, "qs.json", &qs.to_string());
    let b = write(&d, "dyn.json", &spec("dyn", &[2], &[0.0]));
    for s in [&a, &b] {
        ok(&["plan", s.to_str().unwrap(), "--db", db.to_str().unwrap()]);
    }
    ok(&["run", "--db", db.to_str().unwrap(), "--quiet", "--workers", "2"]);
    assert_each_done_once(&db);
    let count = |mode: &str, v: u32| {
        scalar(
            &db,
            &format!(
                "SELECT COUNT(*) FROM jobs j JOIN results r ON r.job_id = j.id
                 WHERE j.mode = '{mode}' AND j.model_version = {v} AND r.model_version = {v}"
            ),
        )
    };
    assert_eq!(count("quasi_static", QUASI_STATIC_MODEL_VERSION), 2);
    assert_eq!(count("dynamic", DYNAMIC_MODEL_VERSION), 2);
    let stale = format!(
        "SELECT COUNT(*) FROM jobs WHERE {}",
        metagrain::campaign::stale_versions_sql()
    );
    assert_eq!(scalar(&db, &stale), 0);
}

#[test]
fn the_demo_runs_end_to_end_and_a_second_run_resumes_at_once() {
    let d = dir("demo");
    let db = d.join("demo.sqlite");
    let out = ok(&["demo", "--coarse", "--db", db.to_str().unwrap(), "--workers", "2"]);
    assert!(out.contains("demo-coarse campaign: 36 jobs (36 new)"), "{out}");
    assert!(out.contains("36 done, 0 failed, 0 pending, 0 running of 36"), "{out}");
    // The table: the reference and two designs, 1 and 5 grains, uniform and random.
    let table: Vec<&str> = out
        .lines()
        .filter(|l| l.starts_with("demo-coarse ") && !l.contains("campaign:"))
        .collect();
    assert_eq!(table.len(), 12, "{out}");
    assert!(table.iter().any(|l| l.contains(" random ")) && table.iter().any(|l| l.contains(" uniform ")));
    let t = Instant::now();
    let again = ok(&["demo", "--coarse", "--db", db.to_str().unwrap()]);
    assert!(
        again.contains("(0 new)") && again.contains("0 completed here"),
        "{again}"
    );
    assert!(t.elapsed() < Duration::from_secs(5));
    assert_each_done_once(&db);
}

#[test]
fn a_preset_sets_the_numerical_settings_and_base_overrides_it() {
    let base = serde_json::json!({"name": "p", "preset": "fast", "sweep": {"amplitude": [0.16], "lobes": [2]}});
    let s = CampaignSpec::from_json(&base.to_string()).unwrap();
    let fast = metagrain::experiment::Preset::Fast.settings();
    assert_eq!(s.base.mesh.size_m, fast.mesh_size_m);
    assert_eq!(s.base.order, fast.order);
    assert_eq!(s.base.newton.tolerance_rel, fast.newton_tolerance_rel);
    assert_eq!(s.base.mode, metagrain::experiment::Mode::Dynamic { dt_s: fast.dt_s });
    let over = serde_json::json!({"name": "p", "preset": "fast", "base": {"mesh": {"size_m": 0.0005}},
        "sweep": {"amplitude": [0.16], "lobes": [2]}});
    let s = CampaignSpec::from_json(&over.to_string()).unwrap();
    assert_eq!(s.base.mesh.size_m, 0.0005);
    assert_eq!(s.base.order, fast.order);
    // The schema lists exactly the presets the reader knows.
    let schema: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/schema/campaign.schema.json")).unwrap(),
    )
    .unwrap();
    let names: Vec<&str> = metagrain::experiment::Preset::ALL.iter().map(|p| p.name()).collect();
    assert_eq!(schema["properties"]["preset"]["enum"], serde_json::json!(names));
    // simulate: a preset and an explicit setting it makes are refused together.
    let o = metagrain(&["simulate", "--grains", "1", "--preset", "fast", "--dt", "1e-5"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--preset"));
}

#[test]
fn a_spec_may_turn_the_grains_frames_and_leaves_the_ids_alone_when_it_does_not() {
    let plain = spec("t", &[2], &[0.0]);
    let mut turned: serde_json::Value = serde_json::from_str(&plain).unwrap();
    turned["base"]["corotation_threshold_rad"] = serde_json::json!(1e-3);
    let jobs = |s: &str| expand(&CampaignSpec::from_json(s).unwrap()).unwrap();
    let (a, b) = (jobs(&plain), jobs(&turned.to_string()));
    assert_eq!(a.len(), b.len());
    for (a, b) in a.iter().zip(&b) {
        assert_eq!(a.params.corotation_threshold_rad, None);
        assert_eq!(b.params.corotation_threshold_rad, Some(1e-3));
        assert_ne!(a.id, b.id, "another model, another job");
        // Unset, the parameter is not in the canonical document: the ids
        // of every job planned before it existed stand.
        assert!(!a.canonical.contains("corotation"), "{}", a.canonical);
    }
    // Out of range: refused by name.
    for value in [0.5, -1e-3, 0.0] {
        let mut bad = turned.clone();
        bad["base"]["corotation_threshold_rad"] = serde_json::json!(value);
        let e = CampaignSpec::from_json(&bad.to_string())
            .and_then(|s| expand(&s))
            .err()
            .unwrap_or_else(|| panic!("{value} accepted"));
        assert!(e.to_string().contains("corotation_threshold_rad"), "{e}");
    }
    // Quasi-static mode turns frames too (at the ends of increments).
    let mut qs = turned.clone();
    qs["base"]["mode"] = serde_json::json!({ "kind": "quasi_static" });
    let jobs = jobs(&qs.to_string());
    assert!(jobs.iter().all(|j| j.params.corotation_threshold_rad == Some(1e-3)));
}
