//! The `bco` binary as a user runs it: outputs, files, and errors on bad input.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn bco(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_bco"))
        .args(args)
        .output()
        .expect("the bco binary runs")
}

fn ok(args: &[&str]) -> String {
    let out = bco(args);
    assert!(
        out.status.success(),
        "bco {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).expect("utf-8 output")
}

/// Run, expect failure with exit code 2 and a message containing every `needle`.
fn fails(args: &[&str], needles: &[&str]) {
    fails_with(args, &[], needles);
}

/// [`fails`] with environment variables set.
fn fails_with(args: &[&str], vars: &[(&str, &str)], needles: &[&str]) {
    let out = Command::new(env!("CARGO_BIN_EXE_bco"))
        .args(args)
        .envs(vars.iter().copied())
        .output()
        .expect("the bco binary runs");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(
        out.status.code(),
        Some(2),
        "bco {args:?} should fail; stderr: {err}"
    );
    for n in needles {
        assert!(
            err.contains(n),
            "bco {args:?}: error `{err}` does not mention `{n}`"
        );
    }
    assert!(!err.contains("panicked"), "bco {args:?} panicked: {err}");
}

fn fixture(env: &str) -> serde_json::Value {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../bco-envs/tests/fixtures")
        .join(format!("{env}.json"));
    serde_json::from_str(&std::fs::read_to_string(path).expect("fixture exists"))
        .expect("fixture JSON")
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).expect("write test input");
    p
}

#[test]
fn envs_lists_every_id_with_its_time_limit() {
    let out = ok(&["envs"]);
    for (id, limit) in [
        ("CartPole-v1", "500"),
        ("MountainCar-v0", "200"),
        ("MountainCarContinuous-v0", "999"),
        ("Pendulum-v1", "200"),
        ("Acrobot-v1", "500"),
    ] {
        let line = out
            .lines()
            .find(|l| l.starts_with(id))
            .unwrap_or_else(|| panic!("{id} missing"));
        assert!(line.trim_end().ends_with(limit), "{line}");
        // Long bounds are cut, never the dtype: both spaces' descriptions end whole.
        assert!(
            line.contains("float32)") || line.contains("float64)"),
            "{line}"
        );
    }
    let json = ok(&["envs", "--json"]);
    let first: serde_json::Value = serde_json::from_str(json.lines().next().unwrap()).unwrap();
    assert_eq!(first["max_episode_steps"], 500);
}

/// `bco replay` reproduces Gymnasium's recorded episodes bit for bit, through the CLI.
#[test]
fn replay_matches_gymnasium_fixtures() {
    let dir = tempfile::tempdir().unwrap();
    for env in ["MountainCar-v0", "Pendulum-v1", "CartPole-v1", "Acrobot-v1"] {
        let fx = fixture(env);
        for ep in fx["episodes"].as_array().unwrap() {
            let state = ep["state"].clone();
            let actions = ep["actions"].clone();
            let s = write(
                dir.path(),
                "s.json",
                &serde_json::json!({ "state": state }).to_string(),
            );
            let lines: Vec<String> = actions
                .as_array()
                .unwrap()
                .iter()
                .map(|a| a.to_string())
                .collect();
            let obs = ep["observations"].clone();
            let rewards = ep["rewards"].clone();
            let term = ep["terminated"].clone();
            let trunc = ep["truncated"].clone();
            let last = obs.as_array().unwrap().len();
            // Replay stops at the first terminated or truncated step; actions after it are an
            // error naming the first of them (Gymnasium steps on, bco does not).
            let stop = (0..last)
                .find(|&t| term[t] == true || trunc[t] == true)
                .map_or(last, |t| t + 1);
            let a = write(dir.path(), "a.jsonl", &lines.join("\n"));
            if stop < lines.len() {
                fails(
                    &[
                        "replay",
                        "--env",
                        env,
                        "--state",
                        s.to_str().unwrap(),
                        "--actions",
                        a.to_str().unwrap(),
                    ],
                    &[&format!("line {}", stop + 1), "episode ended"],
                );
            }
            let a = write(dir.path(), "a.jsonl", &lines[..stop].join("\n"));
            let out = ok(&[
                "replay",
                "--env",
                env,
                "--state",
                s.to_str().unwrap(),
                "--actions",
                a.to_str().unwrap(),
            ]);
            let got: Vec<serde_json::Value> = out
                .lines()
                .map(|l| serde_json::from_str(l).unwrap())
                .collect();
            assert_eq!(got.len(), stop, "{env} {}: number of steps", ep["name"]);
            for (t, g) in got.iter().enumerate() {
                let want: Vec<u32> = obs[t]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|x| (x.as_f64().unwrap() as f32).to_bits())
                    .collect();
                let have: Vec<u32> = g["obs"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|x| (x.as_f64().unwrap() as f32).to_bits())
                    .collect();
                assert_eq!(have, want, "{env} {} step {t}: obs", ep["name"]);
                assert_eq!(
                    g["reward"].as_f64().unwrap().to_bits(),
                    rewards[t].as_f64().unwrap().to_bits(),
                    "{env} {} step {t}: reward",
                    ep["name"]
                );
                assert_eq!(g["terminated"], term[t]);
                assert_eq!(g["truncated"], trunc[t]);
            }
        }
    }
}

#[test]
fn replay_rejects_bad_input_with_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let d = |n: &str, t: &str| write(dir.path(), n, t).to_str().unwrap().to_string();
    let good_state = d("good.json", r#"{"state": [-0.5, 0.0]}"#);
    let short_state = d("short.json", r#"{"state": [-0.5]}"#);
    let wrong_key = d("key.json", r#"{"stat": [-0.5, 0.0]}"#);
    let mujoco_state = d("mj.json", r#"{"qpos": [0.0], "qvel": [0.0]}"#);
    let actions = d("a.jsonl", "0\n1\n");
    let out_of_range = d("oor.jsonl", "0\n3\n");
    let garbage = d("bad.jsonl", "0\nleft\n");
    let continuous = d("cont.jsonl", "[0.5]\n");
    fails(
        &[
            "replay",
            "--env",
            "Nope-v9",
            "--state",
            &good_state,
            "--actions",
            &actions,
        ],
        &["Nope-v9", "MountainCar-v0", "CartPole-v1"],
    );
    fails(
        &[
            "replay",
            "--env",
            "MountainCar-v0",
            "--state",
            &short_state,
            "--actions",
            &actions,
        ],
        &["2 values", "got 1"],
    );
    fails(
        &[
            "replay",
            "--env",
            "MountainCar-v0",
            "--state",
            &wrong_key,
            "--actions",
            &actions,
        ],
        &["unknown key `stat`"],
    );
    fails(
        &[
            "replay",
            "--env",
            "MountainCar-v0",
            "--state",
            &mujoco_state,
            "--actions",
            &actions,
        ],
        &["{\"state\": [...]}"],
    );
    fails(
        &[
            "replay",
            "--env",
            "MountainCar-v0",
            "--state",
            &good_state,
            "--actions",
            &out_of_range,
        ],
        &["line 2", "Discrete(3)"],
    );
    fails(
        &[
            "replay",
            "--env",
            "MountainCar-v0",
            "--state",
            &good_state,
            "--actions",
            &garbage,
        ],
        &["line 2", "not valid JSON"],
    );
    fails(
        &[
            "replay",
            "--env",
            "MountainCar-v0",
            "--state",
            &good_state,
            "--actions",
            &continuous,
        ],
        &["line 1", "discrete"],
    );
    fails(
        &[
            "replay",
            "--env",
            "MountainCar-v0",
            "--state",
            "/nonexistent/s.json",
            "--actions",
            &actions,
        ],
        &["/nonexistent/s.json"],
    );
    // A good call prints one line per action.
    let out = ok(&[
        "replay",
        "--env",
        "MountainCar-v0",
        "--state",
        &good_state,
        "--actions",
        &actions,
    ]);
    assert_eq!(out.lines().count(), 2);
    // Actions after the step that ends the episode are not dropped in silence, even an
    // invalid one: the pole at 0.25 rad falls on the first step.
    let falling = d("fall.json", r#"{"state": [0.0, 0.0, 0.25, 0.0]}"#);
    for rest in ["1\n", "left\n", "\n1\n"] {
        let after = d("after.jsonl", &format!("0\n{rest}"));
        let line = if rest.starts_with('\n') {
            "line 3"
        } else {
            "line 2"
        };
        fails(
            &[
                "replay",
                "--env",
                "CartPole-v1",
                "--state",
                &falling,
                "--actions",
                &after,
            ],
            &[line, "episode ended (terminated) at the action on line 1"],
        );
    }
    let out = bco(&[
        "replay",
        "--env",
        "CartPole-v1",
        "--state",
        &falling,
        "--actions",
        &d("after.jsonl", "0\n1\n"),
    ]);
    let printed = String::from_utf8_lossy(&out.stdout);
    assert_eq!(
        printed.lines().count(),
        1,
        "the replayed step is printed: {printed}"
    );
    assert!(printed.contains("\"terminated\":true"), "{printed}");
}

#[test]
fn demos_collect_info_convert_round_trip() {
    let dir = tempfile::tempdir().unwrap();
    let demos = dir.path().join("demos");
    let demos_s = demos.to_str().unwrap();
    let out = ok(&[
        "demos",
        "collect",
        "--env",
        "MountainCar-v0",
        "--expert",
        "scripted",
        "--epsilon",
        "0.01",
        "--episodes",
        "6",
        "--seed",
        "3",
        "--out",
        demos_s,
    ]);
    assert!(out.contains("wrote 6 episodes"), "{out}");
    assert!(
        demos.join("data/main_data.hdf5").exists() && demos.join("data/metadata.json").exists()
    );
    let info: serde_json::Value =
        serde_json::from_str(&ok(&["demos", "info", demos_s, "--json"])).unwrap();
    assert_eq!(info["episodes"], 6);
    assert_eq!(info["labeled_episodes"], 6);
    assert_eq!(info["env_id"], "MountainCar-v0");
    let mean = info["return"]["mean"].as_f64().unwrap();
    assert!((-160.0..-90.0).contains(&mean), "expert return {mean}");

    // The same seed gives the same dataset; an existing dataset is not overwritten by accident.
    fails(
        &[
            "demos",
            "collect",
            "--env",
            "MountainCar-v0",
            "--expert",
            "scripted",
            "--episodes",
            "2",
            "--out",
            demos_s,
        ],
        &["already holds a dataset", "--force"],
    );
    let info_again: serde_json::Value =
        serde_json::from_str(&ok(&["demos", "info", demos_s, "--json"])).unwrap();
    assert_eq!(info_again, info);
    // A save killed between its two renames left the dataset in `.data.old`: still refused.
    let parked = dir.path().join("parked");
    std::fs::create_dir_all(&parked).unwrap();
    let parked_s = parked.to_str().unwrap();
    std::fs::rename(demos.join("data"), parked.join(".data.old")).unwrap();
    fails(
        &[
            "demos",
            "collect",
            "--env",
            "MountainCar-v0",
            "--expert",
            "scripted",
            "--episodes",
            "2",
            "--out",
            parked_s,
        ],
        &["already holds a dataset", "--force"],
    );
    std::fs::rename(parked.join(".data.old"), demos.join("data")).unwrap();

    // To the Stable-Baselines format and back.
    let npz = dir.path().join("demos.npz");
    let npz_s = npz.to_str().unwrap();
    ok(&["demos", "convert", demos_s, npz_s]);
    fails(&["demos", "info", npz_s], &["--env"]);
    let npz_info: serde_json::Value = serde_json::from_str(&ok(&[
        "demos",
        "info",
        npz_s,
        "--env",
        "MountainCar-v0",
        "--json",
    ]))
    .unwrap();
    assert_eq!(npz_info["episodes"], 6);
    assert_eq!(npz_info["steps"], info["steps"]);
    assert_eq!(npz_info["return"], info["return"]);
    fails(
        &["demos", "info", npz_s, "--env", "CartPole-v1"],
        &["CartPole-v1"],
    );
}

#[test]
fn demos_errors_name_the_problem() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("nothing");
    fails(
        &["demos", "info", missing.to_str().unwrap()],
        &["nothing", "bco demos collect"],
    );
    let corrupt = dir.path().join("corrupt");
    std::fs::create_dir_all(corrupt.join("data")).unwrap();
    std::fs::write(corrupt.join("data/main_data.hdf5"), b"not hdf5 at all").unwrap();
    std::fs::write(corrupt.join("data/metadata.json"), b"{}").unwrap();
    fails(&["demos", "info", corrupt.to_str().unwrap()], &["corrupt"]);
    fails(
        &[
            "demos",
            "collect",
            "--env",
            "CartPole-v1",
            "--expert",
            "scripted",
            "--episodes",
            "2",
            "--out",
            dir.path().join("x").to_str().unwrap(),
        ],
        &["no scripted expert for CartPole-v1"],
    );
    fails(
        &[
            "demos",
            "collect",
            "--env",
            "MountainCar-v0",
            "--expert",
            "scripted",
            "--epsilon",
            "2",
            "--episodes",
            "2",
            "--out",
            dir.path().join("y").to_str().unwrap(),
        ],
        &["epsilon must lie in [0, 1]"],
    );
}

#[test]
fn eval_prints_the_normalization_constants() {
    let out = ok(&[
        "eval",
        "--env",
        "MountainCar-v0",
        "--policy",
        "random",
        "--episodes",
        "20",
        "--seed",
        "1",
    ]);
    assert!(
        out.contains("return -200.00 ± 0.00 over 20 episodes"),
        "{out}"
    );
    let json: serde_json::Value = serde_json::from_str(&ok(&[
        "eval",
        "--env",
        "MountainCar-v0",
        "--policy",
        "scripted",
        "--episodes",
        "50",
        "--seed",
        "1",
        "--json",
    ]))
    .unwrap();
    let mean = json["return"]["mean"].as_f64().unwrap();
    assert!((-130.0..-105.0).contains(&mean), "{mean}");
    // Thread count does not change results.
    let one = ok(&[
        "--threads",
        "1",
        "eval",
        "--env",
        "CartPole-v1",
        "--policy",
        "random",
        "--episodes",
        "40",
        "--seed",
        "9",
    ]);
    let two = ok(&[
        "eval",
        "--env",
        "CartPole-v1",
        "--policy",
        "random",
        "--episodes",
        "40",
        "--seed",
        "9",
        "--threads",
        "2",
    ]);
    assert_eq!(one, two);
}

#[test]
fn every_verb_has_help() {
    for verb in [
        &["envs"][..],
        &["replay"],
        &["demos", "collect"],
        &["demos", "info"],
        &["demos", "convert"],
        &["eval"],
        &["expert", "train"],
        &["bench"],
    ] {
        let mut args = verb.to_vec();
        args.push("--help");
        let out = ok(&args);
        assert!(out.contains("Usage:"), "{verb:?}");
    }
}

/// The documentation site's CLI reference: every verb with its own section, every flag listed,
/// and the hidden verb itself left out.
#[test]
fn markdown_help_lists_every_verb_and_flag() {
    let page = ok(&["markdown-help"]);
    for verb in [
        "bco envs",
        "bco replay",
        "bco demos collect",
        "bco demos info",
        "bco demos convert",
        "bco expert train",
        "bco eval",
        "bco train",
        "bco run",
        "bco report",
        "bco bench",
        "bco sweep plan",
        "bco sweep run",
        "bco sweep submit",
        "bco sweep task",
        "bco sweep status",
        "bco sweep report",
    ] {
        assert!(
            page.contains(&format!("## `{verb}`")),
            "no section for {verb}"
        );
    }
    for flag in [
        "--no-tensorboard",
        "--labeled",
        "--throttle",
        "--threads",
        "--seeds",
    ] {
        assert!(page.contains(&format!("`{flag}")), "no {flag}");
    }
    assert!(!page.contains("markdown-help"), "the hidden verb is listed");
}

#[test]
fn train_report_and_eval_a_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let cache = dir.path().join("cache");
    let run = |args: &[&str]| {
        let out = Command::new(env!("CARGO_BIN_EXE_bco"))
            .args(args)
            .env("BCO_CACHE_DIR", &cache)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "bco {args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8(out.stdout).unwrap()
    };
    let demos = dir.path().join("demos");
    let demos_s = demos.to_str().unwrap();
    run(&[
        "demos",
        "collect",
        "--env",
        "MountainCar-v0",
        "--expert",
        "scripted",
        "--episodes",
        "5",
        "--out",
        demos_s,
    ]);
    let bc = dir.path().join("bc");
    let bc_s = bc.to_str().unwrap();
    let out = run(&[
        "train",
        "--algo",
        "bc",
        "--env",
        "MountainCar-v0",
        "--demos",
        demos_s,
        "--labeled",
        "5",
        "--out",
        bc_s,
        "--eval-episodes",
        "10",
    ]);
    assert!(out.contains("normalized"), "{out}");
    let csv = std::fs::read_to_string(bc.join("progress.csv")).unwrap();
    assert!(csv.starts_with("iteration,env_steps,return_mean"), "{csv}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(bc.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["algo"], "bc");
    // All 5 demonstrations were given (5 of them labeled): the count, not a cap of 0.
    assert_eq!(summary["demonstrations"], 5, "{summary}");
    assert_eq!(summary["labeled"], 5, "{summary}");
    // The same command again resumes a finished run: nothing is retrained, the files stay.
    let before = std::fs::read(bc.join("policy.safetensors")).unwrap();
    run(&[
        "train",
        "--algo",
        "bc",
        "--env",
        "MountainCar-v0",
        "--demos",
        demos_s,
        "--labeled",
        "5",
        "--out",
        bc_s,
        "--eval-episodes",
        "10",
    ]);
    assert_eq!(
        std::fs::read(bc.join("policy.safetensors")).unwrap(),
        before
    );
    // Another experiment in the same directory is refused.
    fails(
        &[
            "train",
            "--algo",
            "bc",
            "--env",
            "MountainCar-v0",
            "--demos",
            demos_s,
            "--labeled",
            "4",
            "--out",
            bc_s,
        ],
        &["different config"],
    );
    let report = run(&["report", bc_s]);
    assert!(report.contains("bc K=5 (seed 0)"), "{report}");
    // Seeds of one config side by side, then their mean ± std, a CSV and a plot.
    let config = write(
        dir.path(),
        "bc.toml",
        &format!(
            "algo = \"bc\"\nenv = \"MountainCar-v0\"\ndemos = {demos_s:?}\nlabeled = 3\nseed = 0\n\
             [bc]\neval_episodes = 10\n"
        ),
    );
    let base = dir.path().join("sweep/bc");
    let out = run(&[
        "run",
        config.to_str().unwrap(),
        "--seeds",
        "0-2",
        "--out",
        base.to_str().unwrap(),
    ]);
    assert!(
        out.contains("bc K=3 (3 seeds)") && out.contains(" ± "),
        "{out}"
    );
    let seed_dirs: Vec<String> = (0..3)
        .map(|s| {
            dir.path()
                .join(format!("sweep/bc-seed{s}"))
                .display()
                .to_string()
        })
        .collect();
    for d in &seed_dirs {
        assert!(Path::new(d).join("progress.csv").exists(), "{d}");
    }
    let (csv_path, svg_path) = (dir.path().join("r.csv"), dir.path().join("r.svg"));
    let mut args: Vec<&str> = vec!["report"];
    args.extend(seed_dirs.iter().map(String::as_str));
    args.extend([
        bc_s,
        "--csv",
        csv_path.to_str().unwrap(),
        "--plot",
        svg_path.to_str().unwrap(),
    ]);
    let report = run(&args);
    assert!(
        report.contains("bc K=3 (3 seeds)") && report.contains("bc K=5 (seed 0)"),
        "{report}"
    );
    assert_eq!(
        std::fs::read_to_string(&csv_path).unwrap().lines().count(),
        3
    );
    assert!(
        std::fs::read_to_string(&svg_path)
            .unwrap()
            .contains("bc K=3 (3 seeds)")
    );
    fails(
        &["run", config.to_str().unwrap(), "--seeds", "3-1"],
        &["invalid seeds", "0-4"],
    );
    fails(&["report", demos_s], &["not a run directory", "bco run"]);
    fails(
        &["report", bc_s, "--plot", "x.svg", "--x", "epochs"],
        &["iteration", "env-steps"],
    );
    let checkpoint = bc.join("policy.safetensors");
    let eval = run(&[
        "eval",
        "--env",
        "MountainCar-v0",
        "--policy",
        checkpoint.to_str().unwrap(),
        "--episodes",
        "10",
        "--json",
    ]);
    let v: serde_json::Value = serde_json::from_str(&eval).unwrap();
    assert!(v["return"]["mean"].as_f64().unwrap() > -200.0);
    fails(
        &[
            "train",
            "--algo",
            "gail9",
            "--env",
            "MountainCar-v0",
            "--demos",
            demos_s,
            "--out",
            "x",
        ],
        &[
            "unknown algorithm",
            "bco-star",
            "gail",
            "gaifo",
            "value-dice",
        ],
    );
    // GAIL and GAIfO resolve their sections (imitation's defaults, PPO's).
    for algo in ["gail", "gaifo"] {
        let toml = ok(&[
            "train",
            "--algo",
            algo,
            "--env",
            "MountainCar-v0",
            "--demos",
            demos_s,
            "--labeled",
            "1",
            "--out",
            "x",
            "--dry-run",
        ]);
        for key in [
            format!("[{algo}]"),
            format!("[{algo}.ppo]"),
            "demo_batch_size = 1024".to_string(),
            "n_disc_updates_per_round = 2".to_string(),
        ] {
            assert!(toml.contains(&key), "{algo}: no {key} in\n{toml}");
        }
    }
    // Value-DICE resolves its section with the authors' defaults.
    let toml = ok(&[
        "train",
        "--algo",
        "value-dice",
        "--env",
        "MountainCar-v0",
        "--demos",
        demos_s,
        "--eval-episodes",
        "7",
        "--out",
        "x",
        "--dry-run",
    ]);
    for key in [
        "[value_dice]",
        "actor_learning_rate = 0.00001",
        "replay_regularization = 0.1",
        "eval_episodes = 7",
    ] {
        assert!(toml.contains(key), "value-dice: no {key} in\n{toml}");
    }
    fails(
        &[
            "train",
            "--algo",
            "bc",
            "--env",
            "MountainCar-v0",
            "--demos",
            demos_s,
            "--labeled",
            "9",
            "--out",
            dir.path().join("k").to_str().unwrap(),
        ],
        &["only 5", "--labeled 5"],
    );
    let bad_toml = dir.path().join("bad.toml");
    std::fs::write(
        &bad_toml,
        "algo = \"bc\"\nenv = \"MountainCar-v0\"\nlabeled = 1\nseed = 0\n",
    )
    .unwrap();
    fails(&["run", bad_toml.to_str().unwrap()], &["bad.toml", "demos"]);
}

/// The MuJoCo envs (the CLI's default `mujoco` feature): listed, replayed bit for bit through
/// the binary, collected from and evaluated.
#[cfg(feature = "mujoco")]
mod mujoco {
    use super::*;

    #[test]
    fn envs_lists_the_mujoco_envs() {
        let out = ok(&["envs"]);
        for id in ["HalfCheetah-v5", "Ant-v5", "Hopper-v5", "Walker2d-v5"] {
            let line = out
                .lines()
                .find(|l| l.starts_with(id))
                .unwrap_or_else(|| panic!("{id} missing"));
            assert!(line.trim_end().ends_with("1000"), "{line}");
        }
    }

    /// The first HalfCheetah-v5 fixture episode (1000 steps, truncated) from its `qpos`/`qvel`.
    #[test]
    fn replay_matches_the_half_cheetah_fixture() {
        let dir = tempfile::tempdir().unwrap();
        let fx = fixture("HalfCheetah-v5");
        let ep = &fx["episodes"][0];
        let s = write(
            dir.path(),
            "s.json",
            &serde_json::json!({ "qpos": ep["qpos"], "qvel": ep["qvel"] }).to_string(),
        );
        let lines: Vec<String> = ep["actions"]
            .as_array()
            .unwrap()
            .iter()
            .map(|a| a.to_string())
            .collect();
        let a = write(dir.path(), "a.jsonl", &lines.join("\n"));
        let out = ok(&[
            "replay",
            "--env",
            "HalfCheetah-v5",
            "--state",
            s.to_str().unwrap(),
            "--actions",
            a.to_str().unwrap(),
        ]);
        let got: Vec<serde_json::Value> = out
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        let bits32 = |v: &serde_json::Value| -> Vec<u32> {
            v.as_array()
                .unwrap()
                .iter()
                .map(|x| (x.as_f64().unwrap() as f32).to_bits())
                .collect()
        };
        assert_eq!(got.len(), lines.len(), "number of steps");
        for (t, g) in got.iter().enumerate() {
            assert_eq!(
                bits32(&g["obs"]),
                bits32(&ep["observations"][t]),
                "step {t}: obs"
            );
            assert_eq!(
                g["reward"].as_f64().unwrap().to_bits(),
                ep["rewards"][t].as_f64().unwrap().to_bits(),
                "step {t}: reward"
            );
            assert_eq!(g["terminated"], ep["terminated"][t], "step {t}");
            assert_eq!(g["truncated"], ep["truncated"][t], "step {t}");
        }
        assert_eq!(got.last().unwrap()["truncated"], true);
    }

    #[test]
    fn collect_and_eval_random_policies() {
        let dir = tempfile::tempdir().unwrap();
        let demos = dir.path().join("ant");
        let out = ok(&[
            "demos",
            "collect",
            "--env",
            "Ant-v5",
            "--expert",
            "random",
            "--noise-variance",
            "0.04",
            "--episodes",
            "2",
            "--seed",
            "1",
            "--out",
            demos.to_str().unwrap(),
        ]);
        assert!(out.contains("wrote 2 episodes"), "{out}");
        let info: serde_json::Value =
            serde_json::from_str(&ok(&["demos", "info", demos.to_str().unwrap(), "--json"]))
                .unwrap();
        assert_eq!(info["episodes"], 2);
        assert_eq!(info["env_id"], "Ant-v5");
        let json: serde_json::Value = serde_json::from_str(&ok(&[
            "eval",
            "--env",
            "HalfCheetah-v5",
            "--policy",
            "random",
            "--episodes",
            "3",
            "--seed",
            "1",
            "--json",
        ]))
        .unwrap();
        let mean = json["return"]["mean"].as_f64().unwrap();
        // Random torques: about -0.1 × ‖a‖² ≈ -0.2 a step in control cost, little progress.
        assert!((-600.0..100.0).contains(&mean), "{mean}");
    }
}

#[test]
fn expert_train_then_eval_and_collect_with_the_expert() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let config = write(
        tmp.path(),
        "sac.toml",
        "env = \"Pendulum-v1\"\ntotal_steps = 400\neval_freq = 200\neval_episodes = 1\nlog_interval = 200\n\n[sac]\nhidden = [16, 16]\nbatch_size = 16\nlearning_starts = 100\n",
    );
    let out = tmp.path().join("expert");
    let (config, out_s) = (config.to_str().unwrap(), out.to_str().unwrap());
    let printed = ok(&[
        "--threads",
        "1",
        "expert",
        "train",
        "--config",
        config,
        "--out",
        out_s,
    ]);
    assert!(printed.contains("400 steps"), "{printed}");
    for f in [
        "config.toml",
        "progress.csv",
        "policy.safetensors",
        "policy_best.safetensors",
        "summary.json",
        "checkpoints/state.json",
    ] {
        assert!(out.join(f).exists(), "no {f}");
    }
    assert_eq!(
        std::fs::read_to_string(out.join("progress.csv"))
            .unwrap()
            .lines()
            .count(),
        3
    );
    let policy = out.join("policy.safetensors");
    let policy = policy.to_str().unwrap();
    let eval = ok(&[
        "eval",
        "--env",
        "Pendulum-v1",
        "--policy",
        policy,
        "--episodes",
        "2",
        "--json",
    ]);
    let eval: serde_json::Value = serde_json::from_str(eval.trim()).expect("json");
    assert_eq!(eval["return"]["episodes"], 2);
    // The noisy expert, as the paper's demonstrations.
    let demos = tmp.path().join("demos");
    ok(&[
        "demos",
        "collect",
        "--env",
        "Pendulum-v1",
        "--expert",
        policy,
        "--noise-variance",
        "0.04",
        "--episodes",
        "2",
        "--out",
        demos.to_str().unwrap(),
    ]);
    let info = ok(&["demos", "info", demos.to_str().unwrap(), "--json"]);
    assert!(info.contains("pendulum/expert-v0"), "{info}");
    // Running the finished command again changes nothing; another env is refused.
    ok(&[
        "--threads",
        "1",
        "expert",
        "train",
        "--config",
        config,
        "--out",
        out_s,
    ]);
    fails(
        &[
            "expert",
            "train",
            "--config",
            config,
            "--env",
            "MountainCarContinuous-v0",
            "--out",
            out_s,
        ],
        &["different config"],
    );
    fails(
        &[
            "eval",
            "--env",
            "MountainCarContinuous-v0",
            "--policy",
            policy,
        ],
        &["trained on `Pendulum-v1`"],
    );
}

#[test]
fn expert_train_errors_name_the_problem() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let out = tmp.path().join("x");
    let out = out.to_str().unwrap();
    fails(
        &[
            "expert",
            "train",
            "--env",
            "CartPole-v1",
            "--steps",
            "10",
            "--out",
            out,
        ],
        &["continuous", "CartPole-v1"],
    );
    fails(
        &["expert", "train", "--env", "Nope-v0", "--out", out],
        &["Nope-v0"],
    );
    fails(&["expert", "train", "--out", out], &["--env"]);
    fails(
        &[
            "expert",
            "train",
            "--algo",
            "a2c",
            "--env",
            "Pendulum-v1",
            "--out",
            out,
        ],
        &["unknown expert algorithm"],
    );
    let bad = write(
        tmp.path(),
        "bad.toml",
        "env = \"Pendulum-v1\"\nlearning_rat = 3\n",
    );
    fails(
        &[
            "expert",
            "train",
            "--config",
            bad.to_str().unwrap(),
            "--out",
            out,
        ],
        &["learning_rat"],
    );
}

/// `bco envs | head -1`: the closed pipe ends bco quietly, without a panic.
#[cfg(unix)]
#[test]
fn a_closed_pipe_is_not_a_panic() {
    use std::io::Read;
    use std::process::Stdio;
    let mut child = Command::new(env!("CARGO_BIN_EXE_bco"))
        .arg("envs")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn");
    drop(child.stdout.take());
    let mut err = String::new();
    child
        .stderr
        .take()
        .expect("stderr")
        .read_to_string(&mut err)
        .expect("read");
    child.wait().expect("wait");
    assert!(!err.contains("panicked"), "{err}");
}

/// Counts and sizes are bounded: past a bound, an error naming it (and how to go past it
/// where a user may need more), never a panic, a hang or memory without end.
#[test]
fn counts_and_sizes_are_bounded() {
    fails(
        &["--threads", "100000", "envs"],
        &["100000", "from 1 to 1024"],
    );
    fails(&["envs", "--threads", "0"], &["from 1 to 1024"]);
    // A seed a config cannot record, and more seeds than one machine runs, before any work.
    fails(
        &[
            "run",
            "configs/mountaincar-demo.toml",
            "--seed",
            "18446744073709551615",
        ],
        &["largest integer a TOML config holds"],
    );
    fails(
        &[
            "run",
            "configs/mountaincar-demo.toml",
            "--seeds",
            "0-18446744073709551615",
        ],
        &["at most 1000 run at once"],
    );
    assert!(ok(&["--threads", "1024", "envs"]).contains("CartPole-v1"));

    let dir = tempfile::tempdir().unwrap();
    let demos = dir.path().join("demos");
    let demos_s = demos.to_str().unwrap();
    fn collect<'a>(episodes: &'a str, out: &'a str) -> Vec<&'a str> {
        vec![
            "demos",
            "collect",
            "--env",
            "MountainCar-v0",
            "--expert",
            "scripted",
            "--episodes",
            episodes,
            "--out",
            out,
        ]
    }
    // `demos collect` holds every episode: above the limit it stops before the first one.
    let other = dir.path().join("big");
    let other_s = other.to_str().unwrap();
    fails(
        &collect("100001", other_s),
        &["limit of 100000 episodes", "BCO_MAX_EPISODES"],
    );
    fails_with(
        &collect("4", other_s),
        &[("BCO_MAX_EPISODES", "3")],
        &["limit of 3 episodes", "(4 asked for)", "BCO_MAX_EPISODES"],
    );
    fails_with(
        &collect("4", other_s),
        &[("BCO_MAX_EPISODES", "lots")],
        &["BCO_MAX_EPISODES=\"lots\""],
    );
    assert!(!other.exists(), "a refused collection wrote {other_s}");
    ok(&collect("2", demos_s));

    // Hidden widths that would overflow an allocation are a config error naming the key.
    let config = |section: &str, key: &str, widths: &str| {
        let text = format!(
            "algo = \"{algo}\"\nenv = \"MountainCar-v0\"\ndemos = {demos_s:?}\nlabeled = 1\n\
             seed = 0\n[{section}]\n{key} = {widths}\n",
            algo = section.split('.').next().unwrap().replace('_', "-"),
        );
        write(dir.path(), "c.toml", &text)
    };
    let run_dir = dir.path().join("run");
    let run_dir = run_dir.to_str().unwrap();
    for (section, key, widths, needles) in [
        (
            "bc.policy_net",
            "hidden",
            "[18446744073709551615]",
            &["hidden[0] = 18446744073709551615", "65536"][..],
        ),
        (
            "bc.policy_net",
            "hidden",
            "[9223372036854775807]",
            &["hidden[0] = 9223372036854775807", "65536"][..],
        ),
        (
            "bco_star.inverse_net",
            "hidden",
            "[300, 65537]",
            &["hidden[1] = 65537", "65536"][..],
        ),
        (
            "bc.policy_net",
            "hidden",
            "[60000, 60000]",
            &["3600000000 weights", "narrower"][..],
        ),
        (
            "gail",
            "disc_hidden",
            "[18446744073709551615]",
            &["gail/gaifo: disc_hidden[0] = 18446744073709551615"][..],
        ),
        (
            "gail.ppo",
            "hidden",
            "[64, 18446744073709551615]",
            &["ppo.hidden[1] = 18446744073709551615"][..],
        ),
        (
            "ppo.ppo",
            "n_steps",
            "18446744073709551615",
            &["ppo: a round of ppo.n_steps * ppo.n_envs"][..],
        ),
        // An evaluation keeps each episode's return: bounded, refused before any training.
        (
            "bco_star",
            "eval_episodes",
            "1000000000000000",
            &[
                "bco-star: eval_episodes (--eval-episodes)",
                "limit of 100000000",
            ][..],
        ),
        (
            "bco_star.policy_net",
            "batch_size",
            "0",
            &["[bco_star.policy_net] batch_size = 0 is outside 1 ..= 1048576"][..],
        ),
        // Once an allocation of 8 TB that aborted the process.
        (
            "bco_star.policy_net",
            "batch_size",
            "1099511627776",
            &["batch_size = 1099511627776 is outside 1 ..= 1048576"][..],
        ),
    ] {
        let c = config(section, key, widths);
        fails(&["run", c.to_str().unwrap(), "--out", run_dir], needles);
    }
    fails(
        &[
            "eval",
            "--env",
            "CartPole-v1",
            "--policy",
            "random",
            "--episodes",
            "1000000000000000",
        ],
        &["1000000000000000 evaluation episodes", "limit of 100000000"],
    );
}

/// Input that used to give nonsense in silence: an error, or a note on stderr.
#[test]
fn nonsense_is_refused_or_said() {
    fails(
        &[
            "eval",
            "--env",
            "MountainCar-v0",
            "--policy",
            "random",
            "--episodes",
            "0",
        ],
        &["--episodes must be at least 1"],
    );

    // PPO, GAIL and GAIfO take whole iterations of rollouts: a budget that is rounded up is
    // said, with the steps that will be taken.
    let dry = |algo: &str, steps: &str| {
        let out = bco(&[
            "train",
            "--algo",
            algo,
            "--env",
            "CartPole-v1",
            "--demos",
            "unused",
            "--steps",
            steps,
            "--out",
            "unused",
            "--dry-run",
        ]);
        assert!(out.status.success(), "{algo}: {out:?}");
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    for algo in ["ppo", "gail", "gaifo"] {
        let note = dry(algo, "8192");
        assert!(
            note.contains(&format!("note: {algo} runs whole iterations"))
                && note.contains("8192 steps are rounded up to 20480"),
            "{algo}: {note}"
        );
        assert_eq!(
            dry(algo, "40960"),
            "",
            "{algo}: a whole number of iterations"
        );
    }

    // Demonstrations worse than the random policy: three random CartPole episodes (mean
    // 16.7) against the random policy's 500 (mean 23.1) make normalized reward upside down.
    let dir = tempfile::tempdir().unwrap();
    let cache = dir.path().join("cache");
    let run = |args: &[&str]| {
        let out = Command::new(env!("CARGO_BIN_EXE_bco"))
            .args(args)
            .env("BCO_CACHE_DIR", &cache)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr).into_owned();
        assert!(out.status.success(), "bco {args:?}: {err}");
        (String::from_utf8(out.stdout).unwrap(), err)
    };
    let demos = dir.path().join("demos");
    let demos_s = demos.to_str().unwrap();
    run(&[
        "demos",
        "collect",
        "--env",
        "CartPole-v1",
        "--expert",
        "random",
        "--episodes",
        "3",
        "--seed",
        "0",
        "--out",
        demos_s,
    ]);
    let bc = dir.path().join("bc");
    let bc_s = bc.to_str().unwrap();
    let (_, err) = run(&[
        "train",
        "--algo",
        "bc",
        "--env",
        "CartPole-v1",
        "--demos",
        demos_s,
        "--labeled",
        "3",
        "--eval-episodes",
        "2",
        "--out",
        bc_s,
    ]);
    assert!(
        err.contains("WARN")
            && err.contains("the expert's mean return (16.66")
            && err.contains("is not above the random policy's (23.1"),
        "{err}"
    );

    // One run named twice (or by another path) is one seed, not two.
    let again = dir.path().join("demos/../bc/");
    let (out, err) = run(&["report", bc_s, bc_s, again.to_str().unwrap()]);
    assert!(
        out.contains("bc K=3 (seed 0)") && !out.contains("seeds"),
        "{out}"
    );
    assert_eq!(err.matches("counted once").count(), 2, "{err}");
    // A copy of a run is another folder, but the same seed: said.
    let copy = dir.path().join("copy");
    std::fs::create_dir(&copy).unwrap();
    for f in ["config.toml", "progress.csv"] {
        std::fs::copy(bc.join(f), copy.join(f)).unwrap();
    }
    let (out, err) = run(&["report", bc_s, copy.to_str().unwrap()]);
    assert!(out.contains("(2 seeds)"), "{out}");
    assert!(err.contains("seed 0 comes 2 times"), "{err}");
}
