//! `bco sweep`: sweep files checked (unknown keys, empty axes), the local executor (a failure
//! does not stop the others, finished runs are skipped), and a real Slurm
//! (`tools/slurm-local.sh start`): a sweep submitted as a job array ends equal, number for
//! number, to the same sweep run locally, and a task killed with `scancel` mid-run resumes when
//! resubmitted with `submit --failed`.
//!
//! The repository's sweep files plan, and their committed records of finished runs are done.
//!
//! The Slurm tests skip with a message where no cluster answers, unless CI=true or
//! BCO_REQUIRE_SLURM=1 (then they fail).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

fn bco() -> Command {
    Command::new(env!("CARGO_BIN_EXE_bco"))
}

fn run_in(dir: &Path, args: &[&str]) -> Output {
    bco()
        .current_dir(dir)
        .env("BCO_CACHE_DIR", dir.join("cache"))
        .args(args)
        .output()
        .expect("run bco")
}

fn ok(dir: &Path, args: &[&str]) -> String {
    let out = run_in(dir, args);
    assert!(
        out.status.success(),
        "bco {args:?} failed:\n{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn refused(dir: &Path, args: &[&str]) -> String {
    let out = run_in(dir, args);
    assert!(!out.status.success(), "bco {args:?} should fail");
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// A short BCO* config on MountainCar-v0 (BC runs take it with `algo = "bc"`).
const BASE: &str = r#"
algo = "bco-star"
env = "MountainCar-v0"
demos = "unused"
demonstrations = 10
labeled = 1
seed = 0

[normalization]
expert = "scripted"
epsilon = 0.01
episodes = 20
seed = 1

[bco_star]
rollouts_per_iteration = 5
max_iterations = 1
eval_episodes = 5

[bco_star.policy_net]
max_epochs = 20
patience = 5

[bco_star.inverse_net]
max_epochs = 20
patience = 5
"#;

/// A small sweep: BC and BCO* with K = 1, 2, seeds 0-1, under `root`.
fn small_sweep(dir: &Path, root: &str) -> PathBuf {
    std::fs::write(dir.join("base.toml"), BASE).expect("write base");
    let text = format!(
        r#"
root = "{root}"

[[input]]
name = "demos"
collect = {{ env = "MountainCar-v0", expert = "scripted", epsilon = 0.01, episodes = 10, seed = 0 }}

[axes]
labeled = [1, 2]
seed = [0, 1]

[[experiment]]
name = "bco-star"
config = "base.toml"
demos = "demos"

[[experiment]]
name = "bc"
config = "base.toml"
demos = "demos"
set = {{ algo = "bc", "bc.eval_episodes" = 5, "bc.policy_net.max_epochs" = 20 }}
"#
    );
    let path = dir.join(format!("{root}.toml"));
    std::fs::write(&path, text).expect("write sweep");
    path
}

#[test]
fn a_sweep_file_with_an_unknown_key_or_an_empty_axis_is_refused_naming_it() {
    let dir = tempfile::tempdir().expect("tempdir");
    let d = dir.path();
    std::fs::write(d.join("base.toml"), BASE).expect("write base");
    let good = std::fs::read_to_string(small_sweep(d, "good")).expect("read");
    let plan = ok(d, &["sweep", "plan", "good.toml"]);
    assert!(plan.contains("8 runs"), "{plan}");
    assert!(plan.contains("bco-star/bco-star-k2-seed1"), "{plan}");
    assert!(plan.contains("bc/bc-k1-seed0"), "{plan}");
    let cases: &[(&str, String, &str)] = &[
        (
            "top-level key",
            good.replace("[axes]", "colour = \"red\"\n[axes]"),
            "colour",
        ),
        (
            "experiment key",
            good.replace("name = \"bc\"", "name = \"bc\"\nlabelled = 3"),
            "labelled",
        ),
        (
            "config key",
            good.replace("\"bc.eval_episodes\"", "\"bc.eval_episode\""),
            "eval_episode",
        ),
        (
            "another learner's key",
            good.replace("\"bc.eval_episodes\"", "\"bco_star.eval_episodes\""),
            "bco_star.eval_episodes",
        ),
        (
            "empty axis",
            good.replace("seed = [0, 1]", "seed = []"),
            "axis `seed` is empty",
        ),
        (
            "axis not a list",
            good.replace("seed = [0, 1]", "seed = 0"),
            "axis `seed`",
        ),
        (
            "unknown input",
            good.replace("demos = \"demos\"\nset", "demos = \"demo\"\nset"),
            "demo",
        ),
        (
            "two runs in one folder",
            good.replace(
                "root = \"good\"",
                "root = \"good\"\nrun = \"{algo}-seed{seed}\"",
            ),
            "both go to",
        ),
        (
            "a value out of range",
            good.replace("labeled = [1, 2]", "labeled = [1, 0]"),
            "labeled",
        ),
    ];
    for (what, text, named) in cases {
        std::fs::write(d.join("bad.toml"), text).expect("write");
        let err = refused(d, &["sweep", "plan", "bad.toml"]);
        assert!(
            err.contains(named) && err.contains("bad.toml"),
            "{what}: the error should name `{named}` and the file:\n{err}"
        );
    }
}

#[test]
fn a_failed_run_does_not_stop_the_others_and_finished_runs_are_skipped() {
    let dir = tempfile::tempdir().expect("tempdir");
    let d = dir.path();
    std::fs::write(d.join("base.toml"), BASE).expect("write base");
    // BC on K = 1, 2 and 20: the dataset holds 10 demonstrations, so K = 20 fails when run.
    std::fs::write(
        d.join("bc.toml"),
        r#"
root = "bc"
[[input]]
name = "demos"
collect = { env = "MountainCar-v0", expert = "scripted", epsilon = 0.01, episodes = 10 }
[[experiment]]
name = "bc"
config = "base.toml"
demos = "demos"
run = "bc-k{labeled}"
set = { algo = "bc", demonstrations = 10, "bc.eval_episodes" = 5, "bc.policy_net.max_epochs" = 10 }
axes = { labeled = [1, 20, 2] }
"#,
    )
    .expect("write sweep");
    let out = run_in(d, &["sweep", "run", "bc.toml", "--jobs", "2"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "a failed run fails the sweep");
    assert!(
        stderr.contains("1 of 3 runs failed") && stderr.contains("bc-k20"),
        "{stderr}"
    );
    for k in [1, 2] {
        assert!(
            d.join(format!("bc/bc-k{k}/summary.json")).exists(),
            "K={k} ran"
        );
    }
    let status = ok(d, &["sweep", "status", "bc.toml"]);
    assert!(
        status.contains("2 done") && status.contains("1 failed"),
        "{status}"
    );
    assert!(status.contains("failed   bc-k20"), "{status}");
    // A process holding a run's folder (as `bco run` or another `bco sweep run` does, by the
    // folder's lock) makes that run "running", whatever it did before.
    let held = d.join("bc/bc-k20");
    std::fs::create_dir_all(&held).expect("mkdir");
    let lock = std::fs::File::create(held.join(".lock")).expect("lock file");
    lock.lock().expect("hold the run's lock");
    let status = ok(d, &["sweep", "status", "bc.toml"]);
    assert!(
        status.contains("running  bc-k20") && status.contains("2 done, 1 running"),
        "{status}"
    );
    drop(lock);
    let status = ok(d, &["sweep", "status", "bc.toml"]);
    assert!(status.contains("failed   bc-k20"), "{status}");
    // Again: the finished runs are skipped, the failed one fails again.
    let out = run_in(d, &["sweep", "run", "bc.toml", "--only", "0,2"]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}");
    assert!(stdout.contains("0 run now, 2 already done"), "{stdout}");
    let out = run_in(d, &["sweep", "report", "bc.toml"]);
    let (report, notes) = (
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr),
    );
    assert!(out.status.success(), "{report}\n{notes}");
    assert!(
        report.contains("bc K=1") && report.contains("bc K=2"),
        "{report}"
    );
    // The failed run never wrote its config: one line names the runs not begun.
    assert!(
        notes.contains("note: 1 of 3 runs not begun, left out: bc-k20")
            && !notes.contains("not a run directory"),
        "{notes}"
    );
    assert!(d.join("bc/results.csv").exists());
    // A begun, unfinished run (no summary.json yet) is in the means by default and left out,
    // by name, with --finished.
    let summary = d.join("bc/bc-k2/summary.json");
    std::fs::rename(&summary, d.join("summary.json.kept")).expect("hide the summary");
    let out = run_in(d, &["sweep", "report", "bc.toml", "--finished"]);
    let (report, notes) = (
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr),
    );
    assert!(out.status.success(), "{report}\n{notes}");
    assert!(
        report.contains("bc K=1") && !report.contains("bc K=2"),
        "{report}"
    );
    assert!(
        notes.contains("note: 1 of 3 runs unfinished, left out (--finished): bc-k2"),
        "{notes}"
    );
    let all = ok(d, &["sweep", "report", "bc.toml"]);
    assert!(all.contains("bc K=2"), "{all}");
    // `status` and `plan` say how far it is, from its progress.csv; a finished run says nothing.
    let status = ok(d, &["sweep", "status", "bc.toml"]);
    let line = |name: &str| {
        let found = status
            .lines()
            .find(|l| l.split_whitespace().nth(2) == Some(name));
        found.unwrap_or_default().to_string()
    };
    let k2 = line("bc-k2");
    assert!(
        k2.contains("pending")
            && k2.contains("  (1 iteration committed, ")
            && k2.ends_with(" so far)"),
        "{status}"
    );
    let k1 = line("bc-k1");
    assert!(k1.contains("done") && k1.ends_with("bc-k1"), "{status}");
    let plan = ok(d, &["sweep", "plan", "bc.toml"]);
    assert!(plan.contains("begun (1 row) bc-k2 "), "{plan}");
}

/// The repository's own sweep files (`sweeps/`, the figures of docs/results) stay valid as
/// the configs change, and the records of finished runs committed under their roots stay
/// finished: a fresh clone's `bco sweep run` skips them instead of refusing them as runs of
/// another config.
#[test]
fn every_sweep_file_plans_and_its_committed_records_are_done() {
    let repo = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let mut files: Vec<PathBuf> = std::fs::read_dir(repo.join("sweeps"))
        .expect("sweeps/")
        .map(|e| e.expect("entry").path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    files.sort();
    assert!(files.len() >= 5, "the figures' sweep files: {files:?}");
    let tracked = Command::new("git")
        .current_dir(&repo)
        .args(["ls-files", "*/summary.json"])
        .output()
        .expect("git ls-files");
    let tracked = String::from_utf8_lossy(&tracked.stdout).into_owned();
    let mut records = 0;
    for file in &files {
        let rel = format!(
            "sweeps/{}",
            file.file_name().expect("name").to_string_lossy()
        );
        let plan = ok(&repo, &["sweep", "plan", &rel]);
        let root = plan
            .lines()
            .find_map(|l| {
                l.split_once(" runs under ")
                    .map(|(_, r)| r.trim().to_string())
            })
            .unwrap_or_else(|| panic!("{rel}: no root in\n{plan}"));
        let status = ok(&repo, &["sweep", "status", &rel]);
        for line in status.lines() {
            let words: Vec<&str> = line.split_whitespace().collect();
            let [_, state, name, ..] = words[..] else {
                continue;
            };
            if tracked
                .lines()
                .any(|t| t == format!("{root}/{name}/summary.json"))
            {
                records += 1;
                assert_eq!(
                    state, "done",
                    "{rel}: the record {root}/{name} is not done:\n{status}"
                );
            }
        }
    }
    assert!(
        records > 0,
        "the comparison's records (docs/results/comparison/runs):\n{tracked}"
    );
}

// ---- Slurm ----

/// Whether a Slurm cluster answers here; panics where one is required (CI=true,
/// BCO_REQUIRE_SLURM=1).
fn slurm_available() -> bool {
    let answers = Command::new("sinfo")
        .args(["-h", "-o", "%T"])
        .output()
        .map(|o| o.status.success() && !o.stdout.is_empty())
        .unwrap_or(false);
    if answers {
        return true;
    }
    let required = std::env::var("CI").as_deref() == Ok("true")
        || std::env::var("BCO_REQUIRE_SLURM").as_deref() == Ok("1");
    assert!(
        !required,
        "no Slurm cluster answers (sinfo) and CI=true or BCO_REQUIRE_SLURM=1: start one with \
         `tools/slurm-local.sh start` (as root)"
    );
    eprintln!(
        "skipped: no Slurm cluster answers (sinfo); `tools/slurm-local.sh start` (as root) \
         starts one on this machine"
    );
    false
}

/// `bco sweep status`'s totals line, until nothing is running or pending.
fn wait_for_slurm(dir: &Path, file: &str, limit: Duration) -> String {
    let start = Instant::now();
    loop {
        let status = ok(dir, &["sweep", "status", file]);
        let last = status.lines().last().unwrap_or("").to_string();
        if last.contains(" 0 running, 0 pending") {
            return status;
        }
        assert!(
            start.elapsed() < limit,
            "the sweep did not end in time:\n{status}"
        );
        std::thread::sleep(Duration::from_millis(500));
    }
}

/// A CSV's rows without its wall-time column.
fn rows_without_seconds(path: &Path) -> Vec<Vec<String>> {
    let mut reader = csv::Reader::from_path(path).unwrap_or_else(|e| panic!("{path:?}: {e}"));
    let headers = reader.headers().expect("headers").clone();
    let keep: Vec<usize> = (0..headers.len())
        .filter(|&i| &headers[i] != "seconds")
        .collect();
    let mut rows = vec![keep.iter().map(|&i| headers[i].to_string()).collect()];
    for record in reader.records() {
        let record = record.expect("row");
        rows.push(keep.iter().map(|&i| record[i].to_string()).collect());
    }
    rows
}

/// summary.json without wall times.
fn summary_without_seconds(path: &Path) -> serde_json::Value {
    fn strip(v: &mut serde_json::Value) {
        match v {
            serde_json::Value::Object(map) => {
                map.remove("seconds");
                map.values_mut().for_each(strip);
            }
            serde_json::Value::Array(a) => a.iter_mut().for_each(strip),
            _ => {}
        }
    }
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{path:?}: {e}"));
    let mut v: serde_json::Value = serde_json::from_str(&text).expect("json");
    strip(&mut v);
    v
}

/// Two roots' run folders equal: progress and summary, wall times aside.
fn assert_runs_equal(dir: &Path, a: &str, b: &str, runs: &[&str]) {
    for run in runs {
        let (x, y) = (dir.join(a).join(run), dir.join(b).join(run));
        assert_eq!(
            rows_without_seconds(&x.join("progress.csv")),
            rows_without_seconds(&y.join("progress.csv")),
            "{run}: progress.csv"
        );
        assert_eq!(
            summary_without_seconds(&x.join("summary.json")),
            summary_without_seconds(&y.join("summary.json")),
            "{run}: summary.json"
        );
    }
}

const SMALL_RUNS: &[&str] = &[
    "bco-star/bco-star-k1-seed0",
    "bco-star/bco-star-k1-seed1",
    "bco-star/bco-star-k2-seed0",
    "bco-star/bco-star-k2-seed1",
    "bc/bc-k1-seed0",
    "bc/bc-k1-seed1",
    "bc/bc-k2-seed0",
    "bc/bc-k2-seed1",
];

#[test]
#[ignore = "a real Slurm (tools/slurm-local.sh start) and 16 short runs: about a minute"]
fn a_sweep_on_slurm_equals_the_same_sweep_run_locally() {
    if !slurm_available() {
        return;
    }
    let dir = tempfile::tempdir().expect("tempdir");
    let d = dir.path();
    small_sweep(d, "local");
    small_sweep(d, "slurm");
    ok(d, &["sweep", "run", "local.toml", "--jobs", "2"]);
    let again = ok(d, &["sweep", "run", "local.toml", "--jobs", "2"]);
    assert!(again.contains("0 run now, 8 already done"), "{again}");

    let submitted = ok(
        d,
        &[
            "sweep",
            "submit",
            "slurm.toml",
            "--partition",
            "debug",
            "--time",
            "00:10:00",
            "--cpus",
            "1",
            "--throttle",
            "2",
        ],
    );
    assert!(submitted.contains("inputs: job"), "{submitted}");
    let script = std::fs::read_to_string(d.join("slurm/sweep/array.sbatch")).expect("script");
    assert!(script.contains("#SBATCH --array=0-7%2"), "{script}");
    let status = wait_for_slurm(d, "slurm.toml", Duration::from_secs(300));
    assert!(status.contains("8 done"), "{status}");
    let jobs = std::fs::read_to_string(d.join("slurm/sweep/jobs.json")).expect("jobs.json");
    assert!(jobs.contains("\"array\""), "{jobs}");

    assert_runs_equal(d, "local", "slurm", SMALL_RUNS);
    ok(d, &["sweep", "report", "local.toml"]);
    ok(d, &["sweep", "report", "slurm.toml"]);
    assert_eq!(
        std::fs::read_to_string(d.join("local/results.csv")).expect("local csv"),
        std::fs::read_to_string(d.join("slurm/results.csv")).expect("slurm csv"),
        "the reports"
    );
    // Everything done: nothing to submit.
    let err = refused(d, &["sweep", "submit", "slurm.toml", "--cpus", "1"]);
    assert!(err.contains("nothing to submit"), "{err}");
}

#[test]
#[ignore = "a real Slurm (tools/slurm-local.sh start): a run cancelled mid-way and resubmitted, half a minute"]
fn a_task_cancelled_mid_run_resumes_with_submit_failed_and_ends_equal() {
    if !slurm_available() {
        return;
    }
    let dir = tempfile::tempdir().expect("tempdir");
    let d = dir.path();
    std::fs::write(d.join("base.toml"), BASE).expect("write base");
    for root in ["local", "slurm"] {
        std::fs::write(
            d.join(format!("{root}.toml")),
            format!(
                r#"
root = "{root}"
[[input]]
name = "demos"
collect = {{ env = "MountainCar-v0", expert = "scripted", epsilon = 0.01, episodes = 10 }}
[[experiment]]
name = "bco-star"
config = "base.toml"
demos = "demos"
run = "{{algo}}-k{{labeled}}-seed{{seed}}"
set = {{ "bco_star.max_iterations" = 4 }}
"#
            ),
        )
        .expect("write sweep");
    }
    ok(d, &["sweep", "run", "local.toml"]);
    let submitted = ok(
        d,
        &[
            "sweep",
            "submit",
            "slurm.toml",
            "--time",
            "00:10:00",
            "--cpus",
            "2",
        ],
    );
    let array = submitted
        .split("array job ")
        .nth(1)
        .and_then(|s| s.split_whitespace().next())
        .expect("the array job id")
        .to_string();
    // Cancel the task once its first iteration is committed, before the run ends.
    let run = d.join("slurm/bco-star-k1-seed0");
    let start = Instant::now();
    loop {
        let rows = std::fs::read_to_string(run.join("progress.csv"))
            .map(|t| t.lines().count())
            .unwrap_or(0);
        if rows >= 2 {
            break;
        }
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "the task did not start"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(
        !run.join("summary.json").exists(),
        "the run ended before it could be cancelled: give it more iterations"
    );
    let cancel = Command::new("scancel")
        .arg(format!("{array}_0"))
        .status()
        .expect("scancel");
    assert!(cancel.success());
    let status = wait_for_slurm(d, "slurm.toml", Duration::from_secs(60));
    assert!(status.contains("1 failed"), "cancelled: {status}");
    assert!(!run.join("summary.json").exists(), "cancelled mid-run");
    let committed = std::fs::read_to_string(run.join("progress.csv"))
        .expect("progress")
        .lines()
        .count();

    let resubmitted = ok(
        d,
        &[
            "sweep",
            "submit",
            "slurm.toml",
            "--failed",
            "--time",
            "00:10:00",
            "--cpus",
            "2",
        ],
    );
    assert!(resubmitted.contains("1 tasks: 0"), "{resubmitted}");
    let status = wait_for_slurm(d, "slurm.toml", Duration::from_secs(120));
    assert!(status.contains("1 done"), "{status}");
    // It resumed: the second task's log commits only the iterations after those the first
    // one had committed.
    let again = resubmitted
        .split("array job ")
        .nth(1)
        .and_then(|s| s.split_whitespace().next())
        .expect("the second array job id");
    let log = std::fs::read_to_string(d.join(format!("slurm/sweep/logs/{again}_0.out")))
        .expect("the second task's log");
    let redone = log.matches("normalized reward").count();
    assert_eq!(
        redone,
        5 - (committed - 1),
        "iterations committed again:\n{log}"
    );
    assert_runs_equal(d, "local", "slurm", &["bco-star-k1-seed0"]);
}
