//! A campaign on a Slurm cluster: one job array whose task `i` runs the
//! shard `i/N` into its own SQLite file in a node-local directory and moves
//! the finished file atomically into an inbox folder, and one dependent
//! job (`afterany`) that merges the inbox into the campaign's store. Compute
//! nodes never write a shared SQLite file; merging is idempotent, so a
//! resubmission (of the shards that still have pending jobs) and a repeated
//! merge change nothing that is done.
//!
//! Layout beside the store `S.sqlite`: `S.sqlite.slurm/inbox/` (finished
//! shards), `logs/` (Slurm output), `sub-NNNN/` (one submission: its two
//! scripts and the seed store of each shard task, `seeds/shard-I.sqlite`).

use std::path::{Path, PathBuf};
use std::process::Command;

use crate::error::{Error, Result};

/// The Slurm options of a submission (validated before any work).
#[derive(Debug, Clone)]
pub struct SlurmSettings {
    /// N: the jobs are split by `shard_key % N`.
    pub shards: u32,
    /// At most this many array tasks at once (`--array=...%M`).
    pub max_parallel: Option<u32>,
    /// `--partition`.
    pub partition: Option<String>,
    /// `--time` (HH:MM:SS or D-HH:MM:SS).
    pub time: Option<String>,
    /// `--cpus-per-task`, also the workers of each task's `metagrain run`.
    pub cpus_per_task: u32,
    /// Submit both jobs held (`scontrol release ID` starts them).
    pub hold: bool,
}

impl SlurmSettings {
    /// Checks every option; the error names the option, the value and what is accepted.
    pub fn validate(&self) -> Result<()> {
        if !(1..=100_000).contains(&self.shards) {
            return Err(Error::invalid(
                "--shards",
                self.shards,
                "a shard count from 1 to 100000",
            ));
        }
        if let Some(m) = self.max_parallel {
            if m == 0 {
                return Err(Error::invalid("--max-parallel", m, "at least 1 task at once"));
            }
        }
        if let Some(p) = &self.partition {
            if p.is_empty() || !p.chars().all(|c| c.is_ascii_alphanumeric() || "_-.,".contains(c)) {
                return Err(Error::invalid(
                    "--partition",
                    p,
                    "a Slurm partition name (letters, digits, _ - . and , between several)",
                ));
            }
        }
        if let Some(t) = &self.time {
            if !valid_time(t) {
                return Err(Error::invalid(
                    "--time",
                    t,
                    "a time limit HH:MM:SS or D-HH:MM:SS (minutes and seconds below 60), e.g. 02:00:00",
                ));
            }
        }
        if !(1..=1024).contains(&self.cpus_per_task) {
            return Err(Error::invalid(
                "--cpus-per-task",
                self.cpus_per_task,
                "1 to 1024 cores per task",
            ));
        }
        Ok(())
    }
}

/// `HH:MM:SS` or `D-HH:MM:SS`.
fn valid_time(t: &str) -> bool {
    let (days, hms) = match t.split_once('-') {
        Some((d, rest)) => (Some(d), rest),
        None => (None, t),
    };
    if let Some(d) = days {
        if d.is_empty() || d.len() > 3 || !d.bytes().all(|b| b.is_ascii_digit()) {
            return false;
        }
    }
    let parts: Vec<&str> = hms.split(':').collect();
    if parts.len() != 3
        || parts
            .iter()
            .any(|p| p.is_empty() || p.len() > 3 || !p.bytes().all(|b| b.is_ascii_digit()))
    {
        return false;
    }
    let n: Vec<u32> = parts.iter().map(|p| p.parse().unwrap_or(u32::MAX)).collect();
    n[1] < 60 && n[2] < 60 && (days.is_none() || n[0] < 24) && (n[0] + n[1] + n[2] > 0 || days.is_some())
}

/// The folders of a store's Slurm work.
#[derive(Debug, Clone)]
pub struct Layout {
    /// `S.sqlite.slurm`.
    pub root: PathBuf,
    /// Finished shard stores, `sub-NNNN-shard-I-of-N.sqlite`.
    pub inbox: PathBuf,
    /// Slurm's output files.
    pub logs: PathBuf,
    /// This submission: scripts and `seeds/`.
    pub submission: PathBuf,
}

impl Layout {
    /// The layout of submission `id` (`None`: a dry run, `dry-run/`) of the store `db` (an absolute path).
    pub fn new(db: &Path, id: Option<i64>) -> Self {
        let mut root = db.as_os_str().to_owned();
        root.push(".slurm");
        let root = PathBuf::from(root);
        let submission = root.join(id.map_or_else(|| "dry-run".to_string(), |i| format!("sub-{i:04}")));
        Layout {
            inbox: root.join("inbox"),
            logs: root.join("logs"),
            submission,
            root,
        }
    }

    /// The seed store of shard task `i`.
    pub fn seed(&self, i: u32) -> PathBuf {
        self.submission.join("seeds").join(format!("shard-{i}.sqlite"))
    }

    /// Creates the folders; refuses a path Slurm would misread in a file pattern.
    pub fn create(&self) -> Result<()> {
        let s = self.root.to_string_lossy();
        if s.contains('%') || s.contains('\\') {
            return Err(Error::invalid(
                "--db",
                s,
                "a store path without % or \\ (Slurm reads them as file-name patterns in --output)",
            ));
        }
        for d in [&self.inbox, &self.logs, &self.submission.join("seeds")] {
            std::fs::create_dir_all(d).map_err(|e| Error::Store(format!("{}: {e}", d.display())))?;
        }
        Ok(())
    }

    /// The finished shard stores in the inbox, sorted by name.
    pub fn inbox_shards(&self) -> Result<Vec<PathBuf>> {
        let mut v = Vec::new();
        let rd = match std::fs::read_dir(&self.inbox) {
            Ok(rd) => rd,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(v),
            Err(e) => return Err(Error::Store(format!("{}: {e}", self.inbox.display()))),
        };
        for e in rd {
            let p = e.map_err(|e| Error::Store(e.to_string()))?.path();
            let name = p
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default();
            if !name.starts_with('.') && name.ends_with(".sqlite") {
                v.push(p);
            }
        }
        v.sort();
        Ok(v)
    }
}

/// Everything the two scripts say.
#[derive(Debug, Clone)]
pub struct ScriptInput<'a> {
    /// The metagrain executable (absolute; compute nodes see the same file system).
    pub metagrain: &'a Path,
    /// The campaign store (absolute).
    pub db: &'a Path,
    /// Only this campaign (`None`: every job of the store).
    pub campaign: Option<&'a str>,
    /// The folders.
    pub layout: &'a Layout,
    /// The submission number (0 for a dry run).
    pub id: i64,
    /// The array indices (shards with pending jobs), ascending.
    pub tasks: &'a [u32],
    /// Pending jobs handed to the array.
    pub jobs: usize,
    /// The options.
    pub settings: &'a SlurmSettings,
    /// The `metagrain submit` command line, as typed.
    pub command_line: &'a str,
}

/// `0-2`, `1,4-6`: the indices as Slurm's `--array` takes them.
pub fn task_ranges(tasks: &[u32]) -> String {
    let mut out: Vec<String> = Vec::new();
    let mut i = 0;
    while i < tasks.len() {
        let mut j = i;
        while j + 1 < tasks.len() && tasks[j + 1] == tasks[j] + 1 {
            j += 1;
        }
        out.push(if j == i {
            tasks[i].to_string()
        } else {
            format!("{}-{}", tasks[i], tasks[j])
        });
        i = j + 1;
    }
    out.join(",")
}

/// One word for a POSIX shell: bare when it is plainly safe, else in single quotes.
pub fn shell_quote(s: &str) -> String {
    if !s.is_empty()
        && s.bytes()
            .all(|b| b.is_ascii_alphanumeric() || b"_-./:=,%@+".contains(&b))
    {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', r"'\''"))
    }
}

/// A command line with each word quoted for a shell.
pub fn shell_line<S: AsRef<str>>(words: &[S]) -> String {
    words
        .iter()
        .map(|w| shell_quote(w.as_ref()))
        .collect::<Vec<_>>()
        .join(" ")
}

fn job_name(input: &ScriptInput, what: &str) -> String {
    let stem = input
        .db
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "store".into());
    let stem: String = stem
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect();
    format!("metagrain-{stem}-{}-{what}", input.id)
}

fn common_args(input: &ScriptInput) -> Vec<String> {
    let s = input.settings;
    let mut a = vec!["--parsable".to_string()];
    if let Some(p) = &s.partition {
        a.push(format!("--partition={p}"));
    }
    if s.hold {
        a.push("--hold".into());
    }
    a.push(format!("--chdir={}", input.layout.root.display()));
    a
}

/// The `sbatch` arguments of the array (the script path comes last).
pub fn array_sbatch_args(input: &ScriptInput) -> Vec<String> {
    let s = input.settings;
    let mut a = common_args(input);
    a.push(format!("--job-name={}", job_name(input, "shards")));
    let mut array = task_ranges(input.tasks);
    if let Some(m) = s.max_parallel {
        array.push_str(&format!("%{m}"));
    }
    a.push(format!("--array={array}"));
    a.push("--ntasks=1".into());
    a.push(format!("--cpus-per-task={}", s.cpus_per_task));
    if let Some(t) = &s.time {
        a.push(format!("--time={t}"));
    }
    a.push(format!(
        "--output={}",
        input.layout.logs.join("shard-%A_%a.out").display()
    ));
    a.push(input.layout.submission.join("array.sbatch").display().to_string());
    a
}

/// The `sbatch` arguments of the merge job, after the array `array_job_id`.
pub fn merge_sbatch_args(input: &ScriptInput, array_job_id: &str) -> Vec<String> {
    let mut a = common_args(input);
    a.push(format!("--job-name={}", job_name(input, "merge")));
    a.push(format!("--dependency=afterany:{array_job_id}"));
    a.push("--ntasks=1".into());
    a.push("--cpus-per-task=1".into());
    if let Some(t) = &input.settings.time {
        a.push(format!("--time={t}"));
    }
    a.push(format!("--output={}", input.layout.logs.join("merge-%j.out").display()));
    a.push(input.layout.submission.join("merge.sbatch").display().to_string());
    a
}

fn header(input: &ScriptInput, what: &str, sbatch_lines: &[String]) -> String {
    let mut h = format!(
        "#!/bin/bash\n\
         # metagrain {what}, written by metagrain {} (model versions: {}).\n\
         # Submission {} of the store {}{}: shards {} of {}, {} pending jobs.\n\
         # Command line: {}\n\
         # Submitted with:\n",
        env!("CARGO_PKG_VERSION"),
        crate::experiment::MODES
            .map(|m| format!("{} {}", crate::experiment::model_version(&m), m.kind()))
            .join(", "),
        input.id,
        input.db.display(),
        input.campaign.map(|c| format!(" (campaign {c})")).unwrap_or_default(),
        task_ranges(input.tasks),
        input.settings.shards,
        input.jobs,
        input.command_line,
    );
    for l in sbatch_lines {
        h.push_str(&format!("#   sbatch {l}\n"));
    }
    h
}

/// The array script: task `i` copies its seed to a node-local folder, runs
/// `metagrain run --shard i/N` there, folds the run's journal into one
/// clean file and moves it into the inbox with an atomic rename.
pub fn array_script(input: &ScriptInput) -> String {
    let q = |p: &Path| shell_quote(&p.to_string_lossy());
    let args = array_sbatch_args(input);
    let mut s = header(input, "shard task (a Slurm job array)", &[shell_line(&args)]);
    s.push_str(&format!(
        r#"# Task i runs the shard i of N into its own SQLite file in a node-local
# folder (SLURM_TMPDIR, else TMPDIR, else /tmp), then moves the finished
# file into the inbox with an atomic rename: nothing here writes a shared
# SQLite file. On SIGTERM (time limit, pre-emption) the run releases its
# jobs in flight and the finished ones are still delivered.
set -uo pipefail
MG={mg}
SEEDS={seeds}
INBOX={inbox}
SHARDS={shards}
WORKERS={workers}
i=${{SLURM_ARRAY_TASK_ID:?this script runs as a Slurm array task}}
name="sub-{id:04}-shard-$i-of-$SHARDS.sqlite"
work="${{SLURM_TMPDIR:-${{TMPDIR:-/tmp}}}}/metagrain-${{SLURM_ARRAY_JOB_ID:-0}}-$i"
trap 'echo "metagrain task $i: SIGTERM received (time limit or pre-emption): the run released its jobs in flight" >&2' TERM
echo "metagrain task $i of $SHARDS on $HOSTNAME in $work: $("$MG" --version)"
rm -rf "$work" && mkdir -p "$work" || exit 1
cp "$SEEDS/shard-$i.sqlite" "$work/shard.sqlite" || exit 1
"$MG" run --db "$work/shard.sqlite" --shard "$i/$SHARDS" --workers "$WORKERS" --quiet
rc=$?
if "$MG" merge "$work/shard.sqlite" --into "$work/out.sqlite" >/dev/null \
   && cp "$work/out.sqlite" "$INBOX/.$name.partial" \
   && mv -f "$INBOX/.$name.partial" "$INBOX/$name"; then
  echo "metagrain task $i: delivered $INBOX/$name"
else
  echo "metagrain task $i: could not deliver the shard to $INBOX" >&2
  rc=1
fi
rm -rf "$work"
exit $rc
"#,
        mg = q(input.metagrain),
        seeds = q(&input.layout.submission.join("seeds")),
        inbox = q(&input.layout.inbox),
        shards = input.settings.shards,
        workers = input.settings.cpus_per_task,
        id = input.id,
    ));
    s
}

/// The merge script: merges every finished shard of the inbox (this
/// submission's and any earlier one's: merging is idempotent) into the store.
pub fn merge_script(input: &ScriptInput, array_job_id: &str) -> String {
    let q = |p: &Path| shell_quote(&p.to_string_lossy());
    let args = merge_sbatch_args(input, array_job_id);
    let mut s = header(input, "merge job (after the shard array)", &[shell_line(&args)]);
    let campaign = input
        .campaign
        .map(|c| format!(" --campaign {}", shell_quote(c)))
        .unwrap_or_default();
    s.push_str(&format!(
        r#"# Merges every finished shard in the inbox into the store (again for the
# shards merged before: that changes nothing), then prints its status.
# The only writer of the store while the submission runs.
set -uo pipefail
MG={mg}
DB={db}
INBOX={inbox}
shopt -s nullglob
shards=("$INBOX"/*.sqlite)
if [ "${{#shards[@]}}" -eq 0 ]; then
  echo "metagrain merge: no finished shard in $INBOX" >&2
  exit 1
fi
"$MG" merge "${{shards[@]}}" --into "$DB" || exit 1
"$MG" status --db "$DB"{campaign} --no-slurm
"#,
        mg = q(input.metagrain),
        db = q(input.db),
        inbox = q(&input.layout.inbox),
    ));
    s
}

/// Whether a Slurm client command is on the PATH.
pub fn have(cmd: &str) -> bool {
    std::env::var_os("PATH").is_some_and(|path| std::env::split_paths(&path).any(|d| d.join(cmd).is_file()))
}

/// How long `submit` waits for `scontrol ping`.
const PING_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(15);

/// Whether the Slurm controller answers (`scontrol ping`, where scontrol is
/// present): the error says what it printed.
pub fn controller_answers() -> Result<()> {
    if !have("scontrol") {
        return Ok(());
    }
    // At most PING_TIMEOUT: without a configuration file scontrol may look
    // for one in DNS for a minute.
    let mut child = Command::new("scontrol")
        .arg("ping")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .map_err(|e| Error::Slurm(format!("scontrol ping: {e}")))?;
    let t0 = std::time::Instant::now();
    while child
        .try_wait()
        .map_err(|e| Error::Slurm(format!("scontrol ping: {e}")))?
        .is_none()
    {
        if t0.elapsed() > PING_TIMEOUT {
            let _ = child.kill();
            let _ = child.wait();
            return Err(Error::Slurm(format!(
                "the controller does not answer (no reply to scontrol ping in {} s); run submit where sbatch \
                 reaches the cluster (a login node, SLURM_CONF set), or with --dry-run to write the scripts only",
                PING_TIMEOUT.as_secs()
            )));
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let out = child
        .wait_with_output()
        .map_err(|e| Error::Slurm(format!("scontrol ping: {e}")))?;
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    if out.status.success() && text.contains("UP") {
        Ok(())
    } else {
        Err(Error::Slurm(format!(
            "the controller does not answer (scontrol ping: {}); run submit where sbatch reaches the cluster \
             (a login node, SLURM_CONF set), or with --dry-run to write the scripts only",
            text.trim().lines().last().unwrap_or("no output")
        )))
    }
}

/// Runs `sbatch ARGS`; returns the job id it printed (`--parsable`).
pub fn sbatch(args: &[String]) -> Result<String> {
    let out = Command::new("sbatch")
        .args(args)
        .output()
        .map_err(|e| Error::Slurm(format!("sbatch: {e}")))?;
    if !out.status.success() {
        return Err(Error::Slurm(format!(
            "sbatch {} failed: {}",
            shell_line(args),
            String::from_utf8_lossy(&out.stderr).trim()
        )));
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let id = text.trim().split(';').next().unwrap_or("").trim().to_string();
    if id.is_empty() || !id.bytes().all(|b| b.is_ascii_digit()) {
        return Err(Error::Slurm(format!("sbatch printed no job id: {text:?}")));
    }
    Ok(id)
}

/// The states Slurm reports for every record of job `id` (array tasks
/// included): `Some(vec![])` when the controller no longer knows the job
/// (finished and purged), `None` when no Slurm client answers here.
pub fn job_states(id: &str) -> Option<Vec<String>> {
    if have("scontrol") {
        let out = Command::new("scontrol").args(["-o", "show", "job", id]).output().ok()?;
        let text = String::from_utf8_lossy(&out.stdout);
        if out.status.success() {
            return Some(
                text.lines()
                    .filter_map(|l| l.split_whitespace().find_map(|w| w.strip_prefix("JobState=")))
                    .map(str::to_string)
                    .collect(),
            );
        }
        let err = String::from_utf8_lossy(&out.stderr);
        if err.contains("Invalid job id") {
            return Some(Vec::new());
        }
        return None;
    }
    if have("squeue") {
        let out = Command::new("squeue")
            .args(["-h", "-r", "-j", id, "-o", "%T"])
            .output()
            .ok()?;
        if out.status.success() || String::from_utf8_lossy(&out.stderr).contains("Invalid job id") {
            return Some(
                String::from_utf8_lossy(&out.stdout)
                    .lines()
                    .map(|l| l.trim().to_string())
                    .collect(),
            );
        }
    }
    None
}

/// Slurm's final job states.
const FINAL: [&str; 10] = [
    "COMPLETED",
    "FAILED",
    "CANCELLED",
    "TIMEOUT",
    "NODE_FAIL",
    "OUT_OF_MEMORY",
    "PREEMPTED",
    "BOOT_FAIL",
    "DEADLINE",
    "SPECIAL_EXIT",
];

/// Whether some record is not in a final state.
pub fn any_active(states: &[String]) -> bool {
    states.iter().any(|s| !FINAL.contains(&s.as_str()))
}

/// `COMPLETED 3` or `RUNNING 2, PENDING 1`; "gone from the queue" when empty.
pub fn summarize(states: Option<&[String]>) -> String {
    match states {
        None => "no Slurm client answers here".into(),
        Some([]) => "no longer known to Slurm (finished)".into(),
        Some(v) => {
            let mut counts: Vec<(&str, usize)> = Vec::new();
            for s in v {
                match counts.iter_mut().find(|(n, _)| *n == s.as_str()) {
                    Some(c) => c.1 += 1,
                    None => counts.push((s.as_str(), 1)),
                }
            }
            counts
                .iter()
                .map(|(s, n)| format!("{s} {n}"))
                .collect::<Vec<_>>()
                .join(", ")
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn settings() -> SlurmSettings {
        SlurmSettings {
            shards: 5,
            max_parallel: Some(2),
            partition: Some("debug".into()),
            time: Some("01:30:00".into()),
            cpus_per_task: 2,
            hold: false,
        }
    }

    /// A store path with a space and a single quote, so quoting is exercised.
    fn paths() -> (PathBuf, PathBuf, Layout) {
        let db = PathBuf::from("/scratch/my runs/it's/paper.sqlite");
        let mg = PathBuf::from("/opt/meta grain/bin/metagrain");
        let layout = Layout::new(&db, Some(3));
        (db, mg, layout)
    }

    fn input<'a>(
        db: &'a Path,
        mg: &'a Path,
        layout: &'a Layout,
        s: &'a SlurmSettings,
        tasks: &'a [u32],
    ) -> ScriptInput<'a> {
        ScriptInput {
            metagrain: mg,
            db,
            campaign: Some("paper-uniform"),
            layout,
            id: 3,
            tasks,
            jobs: 42,
            settings: s,
            command_line: "metagrain submit campaigns/paper-uniform.json --shards 5",
        }
    }

    #[test]
    fn array_ranges_compress_consecutive_tasks() {
        assert_eq!(task_ranges(&[0, 1, 2]), "0-2");
        assert_eq!(task_ranges(&[1, 4, 5, 6, 9]), "1,4-6,9");
        assert_eq!(task_ranges(&[7]), "7");
    }

    #[test]
    fn quoting_survives_spaces_and_quotes() {
        assert_eq!(shell_quote("/a/b.sqlite"), "/a/b.sqlite");
        assert_eq!(shell_quote("/a b/c"), "'/a b/c'");
        assert_eq!(shell_quote("it's"), r"'it'\''s'");
        assert_eq!(shell_quote(""), "''");
        assert_eq!(shell_quote("$HOME"), "'$HOME'");
    }

    #[test]
    fn the_array_arguments_name_range_parallelism_resources_and_logs() {
        let (db, mg, layout) = paths();
        let s = settings();
        let a = array_sbatch_args(&input(&db, &mg, &layout, &s, &[0, 1, 2, 4]));
        assert!(a.contains(&"--array=0-2,4%2".to_string()), "{a:?}");
        assert!(a.contains(&"--cpus-per-task=2".to_string()));
        assert!(a.contains(&"--partition=debug".to_string()));
        assert!(a.contains(&"--time=01:30:00".to_string()));
        assert!(a.contains(&"--output=/scratch/my runs/it's/paper.sqlite.slurm/logs/shard-%A_%a.out".to_string()));
        assert_eq!(
            a.last().unwrap(),
            "/scratch/my runs/it's/paper.sqlite.slurm/sub-0003/array.sbatch"
        );
        assert!(!a.contains(&"--hold".to_string()));
        let m = merge_sbatch_args(&input(&db, &mg, &layout, &s, &[0]), "1234");
        assert!(m.contains(&"--dependency=afterany:1234".to_string()), "{m:?}");
        assert_eq!(
            m.last().unwrap(),
            "/scratch/my runs/it's/paper.sqlite.slurm/sub-0003/merge.sbatch"
        );
    }

    #[test]
    fn the_scripts_quote_paths_record_versions_and_pass_bash_syntax() {
        let (db, mg, layout) = paths();
        let s = settings();
        let inp = input(&db, &mg, &layout, &s, &[1, 3]);
        let a = array_script(&inp);
        assert!(a.contains("MG='/opt/meta grain/bin/metagrain'"), "{a}");
        assert!(
            a.contains(r"INBOX='/scratch/my runs/it'\''s/paper.sqlite.slurm/inbox'"),
            "{a}"
        );
        assert!(a.contains(&format!("written by metagrain {}", env!("CARGO_PKG_VERSION"))));
        assert!(a.contains("# Command line: metagrain submit campaigns/paper-uniform.json --shards 5"));
        assert!(a.contains("#   sbatch --parsable --partition=debug"));
        assert!(a.contains(r#""$MG" run --db "$work/shard.sqlite" --shard "$i/$SHARDS""#));
        assert!(a.contains("SHARDS=5\n") && a.contains("WORKERS=2\n"));
        assert!(a.contains("shards 1,3 of 5, 42 pending jobs"));
        let m = merge_script(&inp, "77");
        assert!(m.contains("--dependency=afterany:77"));
        assert!(m.contains(r"DB='/scratch/my runs/it'\''s/paper.sqlite'"), "{m}");
        assert!(m.contains("--campaign paper-uniform"));
        for (name, text) in [("array", &a), ("merge", &m)] {
            let out = Command::new("bash")
                .arg("-n")
                .arg("-c")
                .arg(text.as_str())
                .output()
                .unwrap();
            assert!(
                out.status.success(),
                "{name} script: {}",
                String::from_utf8_lossy(&out.stderr)
            );
        }
    }

    #[test]
    fn bad_options_are_named() {
        let mut s = settings();
        s.shards = 0;
        assert!(s.validate().unwrap_err().to_string().contains("--shards"));
        let mut s = settings();
        s.time = Some("90:00".into());
        let e = s.validate().unwrap_err().to_string();
        assert!(
            e.contains("--time") && e.contains("90:00") && e.contains("HH:MM:SS"),
            "{e}"
        );
        for ok in ["00:10:00", "1-00:00:00", "48:00:00"] {
            assert!(valid_time(ok), "{ok}");
        }
        for bad in ["00:60:00", "1-24:00:00", "ab:00:00", "00:00:00", "-1:00:00"] {
            assert!(!valid_time(bad), "{bad}");
        }
        let mut s = settings();
        s.partition = Some("a b".into());
        assert!(s.validate().unwrap_err().to_string().contains("--partition"));
        let mut s = settings();
        s.max_parallel = Some(0);
        assert!(s.validate().unwrap_err().to_string().contains("--max-parallel"));
        let mut s = settings();
        s.cpus_per_task = 0;
        assert!(s.validate().unwrap_err().to_string().contains("--cpus-per-task"));
        assert!(settings().validate().is_ok());
    }

    #[test]
    fn summaries_count_states() {
        let v: Vec<String> = ["COMPLETED", "COMPLETED", "RUNNING"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        assert_eq!(summarize(Some(&v)), "COMPLETED 2, RUNNING 1");
        assert!(any_active(&v));
        assert!(!any_active(&v[..2]));
        assert!(summarize(Some(&[])).contains("finished"));
    }
}
