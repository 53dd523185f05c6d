//! `metagrain submit` for real: the generated scripts run by hand (no Slurm
//! needed), and a campaign submitted to a one-node Slurm cluster that this
//! file starts on localhost (munged, slurmctld, slurmd from Debian's
//! packages, installed by `.ci/run`), stops by PID and leaves nothing
//! running. Where Slurm is not installed (or we are not root) the cluster
//! test says so on the terminal and returns; `.ci/run` sets
//! `METAGRAIN_REQUIRE_SLURM=1` after installing it, which turns a skip into
//! a failure.

mod common;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use metagrain::campaign::Store;

const BIN: &str = env!("CARGO_BIN_EXE_metagrain");

use common::spec;

fn run(cmd: &mut Command) -> Output {
    let o = cmd.output().expect("command starts");
    assert!(
        o.status.success(),
        "{cmd:?} failed: {}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// For every job of `campaign`: (results, attempts ended `done`), and the job count.
fn once_each(db: &Path, campaign: &str) -> (Vec<(String, i64, i64)>, usize) {
    let s = Store::open_existing(db).unwrap();
    let rows: Vec<(String, i64, i64)> = s
        .conn()
        .prepare(
            "SELECT cj.job_id,
               (SELECT COUNT(*) FROM results r WHERE r.job_id = cj.job_id),
               (SELECT COUNT(*) FROM attempts a WHERE a.job_id = cj.job_id AND a.outcome = 'done')
             FROM campaign_jobs cj WHERE cj.campaign = ?1 ORDER BY cj.job_id",
        )
        .unwrap()
        .query_map([campaign], |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)))
        .unwrap()
        .collect::<Result<_, _>>()
        .unwrap();
    let n = rows.len();
    (rows, n)
}

fn state_counts(db: &Path, campaign: &str) -> (i64, i64) {
    Store::open_existing(db)
        .unwrap()
        .conn()
        .query_row(
            "SELECT done, pending FROM campaign_status WHERE campaign = ?1",
            [campaign],
            |r| Ok((r.get(0)?, r.get(1)?)),
        )
        .unwrap()
}

/// The results of `campaign`, as text, to compare before and after merges.
fn results_dump(db: &Path, campaign: &str) -> String {
    let s = Store::open_existing(db).unwrap();
    let rows: Vec<String> = s
        .conn()
        .prepare(
            "SELECT r.job_id, r.attempt_id, r.g_pa, r.finished_at FROM results r
             JOIN campaign_jobs cj ON cj.job_id = r.job_id WHERE cj.campaign = ?1 ORDER BY r.job_id",
        )
        .unwrap()
        .query_map([campaign], |r| {
            Ok(format!(
                "{} {} {:?} {}",
                r.get::<_, String>(0)?,
                r.get::<_, String>(1)?,
                r.get::<_, Option<f64>>(2)?,
                r.get::<_, f64>(3)?
            ))
        })
        .unwrap()
        .collect::<Result<_, _>>()
        .unwrap();
    rows.join("\n")
}

/// The shards (of `n`) that hold jobs of `campaign`, as `--array` takes them.
fn expected_tasks(db: &Path, campaign: &str, n: i64) -> String {
    let v: Vec<u32> = Store::open_existing(db)
        .unwrap()
        .conn()
        .prepare(
            "SELECT DISTINCT j.shard_key % ?2 FROM jobs j JOIN campaign_jobs cj ON cj.job_id = j.id
             WHERE cj.campaign = ?1 ORDER BY 1",
        )
        .unwrap()
        .query_map(rusqlite::params![campaign, n], |r| r.get(0))
        .unwrap()
        .collect::<Result<_, _>>()
        .unwrap();
    metagrain::campaign::slurm::task_ranges(&v)
}

/// How many indices `0-2,4` names.
fn count_tasks(ranges: &str) -> usize {
    ranges
        .split(',')
        .map(|r| match r.split_once('-') {
            Some((a, b)) => b.parse::<usize>().unwrap() - a.parse::<usize>().unwrap() + 1,
            None => 1,
        })
        .sum()
}

fn inbox(db: &Path) -> PathBuf {
    PathBuf::from(format!("{}.slurm/inbox", db.display()))
}

fn inbox_files(db: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(inbox(db))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

/// A fresh directory whose path has a space and a quote in it.
fn test_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("metagrain-slurm-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    let d2 = d.join("my campaign's");
    std::fs::create_dir_all(&d2).unwrap();
    d2
}

#[test]
fn the_dry_run_scripts_run_by_hand_deliver_each_shard_once_and_merge_idempotently() {
    let d = test_dir("dry");
    let spec_path = d.join("tiny.json");
    std::fs::write(&spec_path, spec("tiny", &[2, 4], &[0.0, 30.0])).unwrap();
    let db = d.join("st ore.sqlite");
    let o = run(Command::new(BIN)
        .args([
            "submit",
            spec_path.to_str().unwrap(),
            "--db",
            db.to_str().unwrap(),
            "--shards",
            "3",
            "--dry-run",
        ])
        .env("PATH", "/usr/bin:/bin")); // sbatch or not: a dry run never calls it
    let out = stdout(&o);
    assert!(out.contains("planned 6 jobs of campaign tiny"), "{out}");
    assert!(out.contains("dry run: nothing submitted"), "{out}");
    let sub = PathBuf::from(format!("{}.slurm/dry-run", db.display()));
    let tasks: Vec<u32> = (0..3)
        .filter(|i| sub.join(format!("seeds/shard-{i}.sqlite")).exists())
        .collect();
    assert!(!tasks.is_empty());
    let tmp = d.join("node local");
    std::fs::create_dir_all(&tmp).unwrap();
    for &i in &tasks {
        run(Command::new("bash")
            .arg(sub.join("array.sbatch"))
            .env("SLURM_ARRAY_TASK_ID", i.to_string())
            .env("SLURM_ARRAY_JOB_ID", "7")
            .env("TMPDIR", &tmp));
    }
    assert_eq!(inbox_files(&db).len(), tasks.len(), "one delivered shard per task");
    assert_eq!(
        std::fs::read_dir(&tmp).unwrap().count(),
        0,
        "the node-local folders are cleaned up"
    );
    // Nothing merged yet: the store is untouched by the tasks.
    assert_eq!(state_counts(&db, "tiny"), (0, 6));
    for _ in 0..2 {
        run(Command::new("bash").arg(sub.join("merge.sbatch")));
    }
    let (rows, n) = once_each(&db, "tiny");
    assert_eq!(n, 6);
    for (id, results, done) in rows {
        assert_eq!((results, done), (1, 1), "job {id}");
    }
    // Everything is done: a new submission has nothing to do.
    let o = run(Command::new(BIN).args(["submit", db.to_str().unwrap(), "--shards", "3", "--dry-run"]));
    assert!(stdout(&o).contains("nothing to submit"), "{}", stdout(&o));
}

#[test]
fn a_task_stopped_by_sigterm_delivers_its_finished_jobs_and_only_its_shard_is_resubmitted() {
    use std::os::unix::process::CommandExt;
    let d = test_dir("term");
    let spec_path = d.join("five.json");
    let text = spec("five", &[2], &[0.0, 30.0, 60.0]).replace("\"sizes\":[1]", "\"sizes\":[5]");
    assert!(text.contains("\"sizes\":[5]"), "{text}");
    std::fs::write(&spec_path, text).unwrap();
    let db = d.join("store.sqlite");
    run(Command::new(BIN).args([
        "submit",
        spec_path.to_str().unwrap(),
        "--db",
        db.to_str().unwrap(),
        "--shards",
        "1",
        "--dry-run",
    ]));
    let sub = PathBuf::from(format!("{}.slurm/dry-run", db.display()));
    let tmp = d.join("node");
    std::fs::create_dir_all(&tmp).unwrap();
    let task = Command::new("bash")
        .arg(sub.join("array.sbatch"))
        .env("SLURM_ARRAY_TASK_ID", "0")
        .env("SLURM_ARRAY_JOB_ID", "8")
        .env("TMPDIR", &tmp)
        .process_group(0)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Wait for the first finished job in the node-local shard, then SIGTERM the task's process group.
    let local = tmp.join("metagrain-8-0/shard.sqlite");
    let t0 = Instant::now();
    loop {
        let n: i64 = Store::open_existing(&local)
            .ok()
            .and_then(|s| {
                s.conn()
                    .query_row("SELECT COUNT(*) FROM results", [], |r| r.get(0))
                    .ok()
            })
            .unwrap_or(0);
        if n >= 1 {
            break;
        }
        assert!(t0.elapsed() < Duration::from_secs(120), "no job finished");
        std::thread::sleep(Duration::from_millis(50));
    }
    let pgid = task.id() as i32;
    run(Command::new("kill").args(["-s", "TERM", "--", &format!("-{pgid}")]));
    let out = task.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("SIGTERM"), "{err}");
    let files = inbox_files(&db);
    assert_eq!(
        files,
        vec!["sub-0000-shard-0-of-1.sqlite".to_string()],
        "delivered after SIGTERM: {err}"
    );
    run(Command::new(BIN)
        .args(["merge"])
        .arg(inbox(&db).join(&files[0]))
        .args(["--into", db.to_str().unwrap()]));
    let (done, pending) = state_counts(&db, "five");
    assert!(
        done >= 1 && pending >= 1 && done + pending == 6,
        "done {done}, pending {pending}"
    );
    let open: i64 = Store::open_existing(&db)
        .unwrap()
        .conn()
        .query_row("SELECT COUNT(*) FROM attempts WHERE outcome IS NULL", [], |r| r.get(0))
        .unwrap();
    assert_eq!(open, 0, "no attempt left open by the stopped task");
    // Resubmitting with 3 shards sends only the shards with pending jobs.
    let o = run(Command::new(BIN).args(["submit", db.to_str().unwrap(), "--shards", "3", "--dry-run"]));
    let pending_tasks = {
        let s = Store::open_existing(&db).unwrap();
        let v: Vec<u32> = s
            .conn()
            .prepare("SELECT DISTINCT shard_key % 3 FROM jobs WHERE state = 'pending' ORDER BY 1")
            .unwrap()
            .query_map([], |r| r.get(0))
            .unwrap()
            .collect::<Result<_, _>>()
            .unwrap();
        metagrain::campaign::slurm::task_ranges(&v)
    };
    assert!(
        stdout(&o).contains(&format!("{pending} pending jobs of the store in"))
            && stdout(&o).contains(&format!("({pending_tasks} of 3)")),
        "{}",
        stdout(&o)
    );
}

#[test]
fn bad_submit_options_are_refused_before_anything_is_written() {
    let d = test_dir("bad");
    let spec_path = d.join("tiny.json");
    std::fs::write(&spec_path, spec("tiny", &[2], &[0.0])).unwrap();
    let db = d.join("store.sqlite");
    // `metagrain submit SPEC --db STORE` with `extra` options.
    let submit = |extra: &[&str]| {
        let mut c = Command::new(BIN);
        c.args(["submit", spec_path.to_str().unwrap(), "--db", db.to_str().unwrap()])
            .args(extra);
        c
    };
    for (args, needle) in [
        (vec!["--shards", "0"], "--shards"),
        (vec!["--shards", "2", "--time", "1:5"], "--time"),
        (vec!["--shards", "2", "--partition", "a b"], "--partition"),
        (vec!["--shards", "2", "--max-parallel", "0"], "--max-parallel"),
        (vec!["--shards", "2", "--cpus-per-task", "0"], "--cpus-per-task"),
    ] {
        let o = submit(&args).arg("--dry-run").output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && err.contains(needle), "{args:?}: {err}");
        assert!(!db.exists(), "{args:?} created the store");
    }
    // No reachable Slurm (no client, or a controller that does not answer):
    // refused before the spec is planned.
    let o = submit(&["--shards", "2"])
        .env("SLURM_CONF", {
            // An empty configuration: scontrol fails at once (a missing
            // file makes it try DNS for a minute).
            let conf = d.join("empty slurm.conf");
            std::fs::write(&conf, "").unwrap();
            conf
        })
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && (err.contains("Slurm:") || err.contains("sbatch not found")),
        "{err}"
    );
    assert!(!db.exists(), "an unreachable Slurm created the store");
    let o = Command::new(BIN)
        .args(["submit", d.join("missing.json").to_str().unwrap(), "--shards", "2"])
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&o.stderr).contains("SPEC_OR_DB"));
}

// ------------------------------------------------------------------ the cluster

/// Says why the cluster test does not run, on the terminal (not captured).
fn skip(why: &str, install_hint: bool) {
    if std::env::var_os("METAGRAIN_REQUIRE_SLURM").is_some() {
        panic!("METAGRAIN_REQUIRE_SLURM is set but the Slurm test cannot run: {why}");
    }
    let hint = if install_hint {
        "\n*** .ci/run installs it: apt-get install -y --no-install-recommends slurmctld slurmd slurm-client munge"
    } else {
        ""
    };
    let _ = writeln!(
        std::io::stderr(),
        "\n*** SKIPPED the one-node Slurm integration test: {why}.{hint}\n"
    );
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// A throw-away one-node Slurm cluster on localhost.
struct Cluster {
    base: PathBuf,
    conf: PathBuf,
    daemons: std::cell::RefCell<Vec<(&'static str, Child)>>,
}

const NODE: &str = "metagrain-ci";

impl Cluster {
    fn start() -> Cluster {
        let base = std::env::temp_dir().join(format!("metagrain-slurmd-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&base);
        for d in ["munge", "munge-sock", "state", "spool", "log"] {
            std::fs::create_dir_all(base.join(d)).unwrap();
        }
        use std::os::unix::fs::PermissionsExt;
        let perm = |p: &Path, m: u32| std::fs::set_permissions(p, std::fs::Permissions::from_mode(m)).unwrap();
        perm(&base, 0o755);
        perm(&base.join("munge"), 0o700);
        perm(&base.join("munge-sock"), 0o755);
        let c = Cluster {
            conf: base.join("slurm.conf"),
            base,
            daemons: Default::default(),
        };
        let key = c.base.join("munge/munge.key");
        let ok = Command::new("mungekey")
            .args(["--create", "--keyfile"])
            .arg(&key)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|s| s.success());
        if !ok {
            let bytes: Vec<u8> = (0..1024u32)
                .map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8)
                .collect();
            std::fs::write(&key, bytes).unwrap();
        }
        perm(&key, 0o600);
        let sock = c.base.join("munge-sock/munge.socket");
        let logdir = c.base.join("log");
        let log = |name: &str| std::fs::File::create(logdir.join(name)).unwrap();
        let munged = Command::new("munged")
            .arg("--foreground")
            .arg(format!("--key-file={}", key.display()))
            .arg(format!("--socket={}", sock.display()))
            .arg(format!("--pid-file={}", c.base.join("munge/munged.pid").display()))
            .arg(format!("--seed-file={}", c.base.join("munge/munged.seed").display()))
            .arg(format!("--log-file={}", c.base.join("log/munged.log").display()))
            .stdin(Stdio::null())
            .stdout(log("munged.out"))
            .stderr(log("munged.err"))
            .spawn()
            .expect("munged starts");
        c.daemons.borrow_mut().push(("munged", munged));
        c.wait_for(15.0, "munged answers", || {
            Command::new("bash")
                .arg("-c")
                .arg(format!("munge -n -S '{0}' | unmunge -S '{0}'", sock.display()))
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .status()
                .is_ok_and(|s| s.success())
        });
        let ncpu = std::thread::available_parallelism().map_or(1, |n| n.get());
        let b = c.base.display().to_string();
        std::fs::write(
            &c.conf,
            format!(
                "ClusterName=metagrain-ci\nSlurmctldHost=localhost(127.0.0.1)\nSlurmctldPort={}\nSlurmdPort={}\n\
                 SlurmUser=root\nSlurmdUser=root\nAuthType=auth/munge\nCredType=cred/munge\nAuthInfo=socket={}\n\
                 StateSaveLocation={b}/state\nSlurmdSpoolDir={b}/spool\nSlurmctldPidFile={b}/slurmctld.pid\n\
                 SlurmdPidFile={b}/slurmd.pid\nSlurmctldLogFile={b}/log/slurmctld.log\nSlurmdLogFile={b}/log/slurmd.log\n\
                 SlurmctldDebug=info\nSlurmdDebug=info\nProctrackType=proctrack/linuxproc\nTaskPlugin=task/none\n\
                 SelectType=select/cons_tres\nSelectTypeParameters=CR_Core\nMpiDefault=none\nSwitchType=switch/none\n\
                 JobAcctGatherType=jobacct_gather/none\nAccountingStorageType=accounting_storage/none\n\
                 JobCompType=jobcomp/none\nMailProg=/bin/true\nReturnToService=2\nMinJobAge=3600\n\
                 SchedulerParameters=batch_sched_delay=0\n\
                 NodeName={NODE} NodeAddr=127.0.0.1 CPUs={ncpu} State=UNKNOWN\n\
                 PartitionName=debug Nodes={NODE} Default=YES MaxTime=INFINITE State=UP\n",
                free_port(),
                free_port(),
                sock.display()
            ),
        )
        .unwrap();
        let ctld = c
            .cmd("slurmctld")
            .arg("-D")
            .stdin(Stdio::null())
            .stdout(log("slurmctld.out"))
            .stderr(log("slurmctld.err"))
            .spawn()
            .expect("slurmctld starts");
        c.daemons.borrow_mut().push(("slurmctld", ctld));
        c.wait_for(30.0, "slurmctld answers", || {
            c.cmd("scontrol")
                .arg("ping")
                .output()
                .is_ok_and(|o| stdout(&o).contains("is UP"))
        });
        let slurmd = c
            .cmd("slurmd")
            .args(["-D", "-N", NODE])
            .stdin(Stdio::null())
            .stdout(log("slurmd.out"))
            .stderr(log("slurmd.err"))
            .spawn()
            .expect("slurmd starts");
        c.daemons.borrow_mut().push(("slurmd", slurmd));
        c.wait_for(30.0, "the node is idle", || {
            c.cmd("sinfo")
                .args(["-h", "-n", NODE, "-o", "%T"])
                .output()
                .is_ok_and(|o| stdout(&o).trim() == "idle")
        });
        c
    }

    /// A command that finds this cluster (SLURM_CONF).
    fn cmd(&self, program: &str) -> Command {
        let mut c = Command::new(program);
        c.env("SLURM_CONF", &self.conf);
        c
    }

    /// Panics (with the logs) if a daemon has exited.
    fn check_alive(&self, what: &str) {
        let dead = self.daemons.borrow_mut().iter_mut().find_map(|(name, child)| {
            child
                .try_wait()
                .ok()
                .flatten()
                .map(|st| format!("{name} exited ({st})"))
        });
        if let Some(d) = dead {
            panic!("{d} while waiting for {what}\n{}", self.logs());
        }
    }

    fn wait_for(&self, secs: f64, what: &str, mut ready: impl FnMut() -> bool) {
        let t0 = Instant::now();
        loop {
            if ready() {
                return;
            }
            self.check_alive(what);
            if t0.elapsed().as_secs_f64() > secs {
                panic!("timed out after {secs} s waiting for {what}\n{}", self.logs());
            }
            std::thread::sleep(Duration::from_millis(200));
        }
    }

    /// The states of every record of job `id` (array tasks too).
    fn states(&self, id: &str) -> Vec<String> {
        let o = self.cmd("scontrol").args(["-o", "show", "job", id]).output().unwrap();
        stdout(&o)
            .lines()
            .filter_map(|l| l.split_whitespace().find_map(|w| w.strip_prefix("JobState=")))
            .map(str::to_string)
            .collect()
    }

    fn wait_job(&self, id: &str, secs: f64) -> Vec<String> {
        let t0 = Instant::now();
        loop {
            let s = self.states(id);
            if !s.is_empty() && !metagrain::campaign::slurm::any_active(&s) {
                return s;
            }
            if t0.elapsed().as_secs_f64() > secs {
                panic!("job {id} not finished after {secs} s: {s:?}\n{}", self.logs());
            }
            self.check_alive(&format!("job {id}"));
            std::thread::sleep(Duration::from_millis(300));
        }
    }

    fn logs(&self) -> String {
        let mut s = String::new();
        if let Ok(rd) = std::fs::read_dir(self.base.join("log")) {
            for e in rd.flatten() {
                let text = std::fs::read_to_string(e.path()).unwrap_or_default();
                let tail: Vec<&str> = text.lines().rev().take(30).collect();
                s.push_str(&format!("==== {}\n", e.path().display()));
                for l in tail.iter().rev() {
                    s.push_str(l);
                    s.push('\n');
                }
            }
        }
        s
    }
}

impl Drop for Cluster {
    fn drop(&mut self) {
        // Cancel what is left (killing slurmd does not kill job steps), then
        // stop the daemons by PID, last started first.
        if let Ok(o) = self.cmd("squeue").args(["-h", "-o", "%A"]).output() {
            let ids: Vec<String> = stdout(&o).split_whitespace().map(str::to_string).collect();
            if !ids.is_empty() {
                let _ = self.cmd("scancel").args(&ids).status();
                for _ in 0..50 {
                    let left = self.cmd("squeue").args(["-h", "-o", "%A"]).output();
                    if left.map_or(true, |o| stdout(&o).trim().is_empty()) {
                        break;
                    }
                    std::thread::sleep(Duration::from_millis(200));
                }
            }
        }
        while let Some((_, mut child)) = self.daemons.get_mut().pop() {
            let pid = child.id() as i32;
            let _ = Command::new("kill").args(["-TERM", &pid.to_string()]).status();
            let t0 = Instant::now();
            while child.try_wait().ok().flatten().is_none() && t0.elapsed() < Duration::from_secs(15) {
                std::thread::sleep(Duration::from_millis(100));
            }
            if child.try_wait().ok().flatten().is_none() {
                let _ = child.kill();
                let _ = child.wait();
            }
        }
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.base);
        }
    }
}

/// `submission N: array job A (tasks T), merge job M after it` -> (A, T, M).
fn submitted(out: &str) -> (String, String, String) {
    let line = out
        .lines()
        .find(|l| l.starts_with("submission "))
        .unwrap_or_else(|| panic!("no submission line in:\n{out}"));
    let word_after = |key: &str| -> String {
        let i = line.find(key).unwrap_or_else(|| panic!("{key} in {line}")) + key.len();
        line[i..]
            .split(|c: char| !c.is_ascii_alphanumeric() && c != ',' && c != '-')
            .next()
            .unwrap()
            .to_string()
    };
    (
        word_after("array job "),
        word_after("(tasks "),
        word_after("merge job "),
    )
}

#[test]
fn a_campaign_submitted_as_three_shards_runs_once_on_a_real_slurm_and_a_lost_shard_is_recovered() {
    let missing: Vec<&str> = [
        "munged",
        "mungekey",
        "slurmctld",
        "slurmd",
        "sbatch",
        "scontrol",
        "squeue",
        "sinfo",
        "scancel",
    ]
    .into_iter()
    .filter(|b| !metagrain::campaign::slurm::have(b) && !Path::new("/usr/sbin").join(b).exists())
    .collect();
    if !missing.is_empty() {
        return skip(
            &format!("Slurm is not installed here (missing {})", missing.join(", ")),
            true,
        );
    }
    let uid = Command::new("id")
        .arg("-u")
        .output()
        .map(|o| stdout(&o).trim().to_string());
    if uid.as_deref().ok() != Some("0") {
        return skip(
            "the daemons run as root (SlurmUser=root) and this test is not root",
            false,
        );
    }
    let cluster = Cluster::start();
    let d = test_dir("cluster");
    let db = d.join("paper store.sqlite");
    let spec_a = d.join("a.json");
    std::fs::write(&spec_a, spec("slurm-a", &[2, 4], &[0.0, 30.0])).unwrap();
    let submit = |cluster: &Cluster, args: &[&str]| -> String {
        let mut c = cluster.cmd(BIN);
        c.arg("submit").args(args);
        stdout(&run(&mut c))
    };

    // One submission of 6 jobs in 3 shards, two tasks at a time.
    let out = submit(
        &cluster,
        &[
            spec_a.to_str().unwrap(),
            "--db",
            db.to_str().unwrap(),
            "--shards",
            "3",
            "--max-parallel",
            "2",
            "--time",
            "00:10:00",
            "--partition",
            "debug",
        ],
    );
    let (array, tasks, merge) = submitted(&out);
    assert_eq!(tasks, expected_tasks(&db, "slurm-a", 3), "{out}");
    let status = stdout(&run(cluster.cmd(BIN).args(["status", "--db", db.to_str().unwrap()])));
    assert!(status.contains(&format!("array {array}:")), "{status}");
    let a_states = cluster.wait_job(&array, 180.0);
    assert_eq!(a_states, vec!["COMPLETED"; count_tasks(&tasks)], "{}", cluster.logs());
    assert_eq!(cluster.wait_job(&merge, 120.0), vec!["COMPLETED"]);
    let (rows, n) = once_each(&db, "slurm-a");
    assert_eq!(n, 6);
    for (id, results, done) in &rows {
        assert_eq!((*results, *done), (1, 1), "job {id} in {:?}", inbox_files(&db));
    }
    assert_eq!(inbox_files(&db).len(), count_tasks(&tasks));
    let status = stdout(&run(cluster.cmd(BIN).args(["status", "--db", db.to_str().unwrap()])));
    let expected = format!(
        "array {array}: COMPLETED {}; merge {merge}: COMPLETED 1",
        count_tasks(&tasks)
    );
    assert!(status.contains(&expected), "{status}");
    let dump_a = results_dump(&db, "slurm-a");
    // All done: nothing to submit.
    let again = submit(
        &cluster,
        &[db.to_str().unwrap(), "--shards", "3", "--campaign", "slurm-a"],
    );
    assert!(again.contains("nothing to submit"), "{again}");

    // A second campaign, submitted held; the array runs, then one shard's
    // result is lost from the inbox before the merge.
    let spec_b = d.join("b.json");
    std::fs::write(&spec_b, spec("slurm-b", &[2, 4], &[15.0, 45.0])).unwrap();
    let out = submit(
        &cluster,
        &[
            spec_b.to_str().unwrap(),
            "--db",
            db.to_str().unwrap(),
            "--shards",
            "3",
            "--hold",
        ],
    );
    let (array_b, tasks_b, merge_b) = submitted(&out);
    assert!(cluster.states(&array_b).iter().all(|s| s == "PENDING"), "held");
    run(cluster.cmd("scontrol").args(["release", &array_b]));
    let states = cluster.wait_job(&array_b, 180.0);
    assert!(states.iter().all(|s| s == "COMPLETED"), "{states:?}");
    let sub2: Vec<String> = inbox_files(&db)
        .into_iter()
        .filter(|f| f.starts_with("sub-0002-"))
        .collect();
    assert_eq!(tasks_b, expected_tasks(&db, "slurm-b", 3));
    let n_tasks = count_tasks(&tasks_b);
    assert_eq!(sub2.len(), n_tasks, "one delivered shard per task: {sub2:?}");
    let lost = &sub2[0];
    let lost_jobs: i64 = Store::open_existing(&inbox(&db).join(lost))
        .unwrap()
        .conn()
        .query_row("SELECT COUNT(*) FROM results", [], |r| r.get(0))
        .unwrap();
    assert!(lost_jobs > 0);
    std::fs::remove_file(inbox(&db).join(lost)).unwrap();
    run(cluster.cmd("scontrol").args(["release", &merge_b]));
    assert_eq!(cluster.wait_job(&merge_b, 120.0), vec!["COMPLETED"]);
    let (done, pending) = state_counts(&db, "slurm-b");
    assert_eq!(
        (done + pending, pending),
        (6, lost_jobs),
        "the lost shard's jobs are pending"
    );

    // Resubmission sends exactly the lost shard.
    let lost_shard: String = lost
        .trim_start_matches("sub-0002-shard-")
        .split("-of-")
        .next()
        .unwrap()
        .to_string();
    let out = submit(
        &cluster,
        &[db.to_str().unwrap(), "--campaign", "slurm-b", "--shards", "3"],
    );
    let (array_c, tasks_c, merge_c) = submitted(&out);
    assert_eq!(tasks_c, lost_shard, "{out}");
    cluster.wait_job(&array_c, 180.0);
    assert_eq!(cluster.wait_job(&merge_c, 120.0), vec!["COMPLETED"]);
    let (rows, n) = once_each(&db, "slurm-b");
    assert_eq!(n, 6);
    for (id, results, done) in &rows {
        assert_eq!((*results, *done), (1, 1), "job {id}");
    }
    // The first campaign's shards were merged twice more: nothing changed.
    assert_eq!(results_dump(&db, "slurm-a"), dump_a);
    let pids: Vec<u32> = cluster.daemons.borrow().iter().map(|(_, c)| c.id()).collect();
    drop(cluster);
    for p in pids {
        assert!(
            !Path::new(&format!("/proc/{p}")).exists() || {
                let stat = std::fs::read_to_string(format!("/proc/{p}/stat")).unwrap_or_default();
                stat.contains(") Z ")
            },
            "daemon {p} still running"
        );
    }
}
