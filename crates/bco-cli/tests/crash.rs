//! Crash consistency, proved as SQLite proves it: a run is killed (`SIGKILL`, through
//! `BCO_FAILPOINT=N`, see `bco_demos::failpoint`) at every write it makes in turn, each of its
//! files written aside, renamed, removed; the same command run again must end with files equal
//! in content to an uninterrupted run's. For a BCO* run, a GAIL run, an expert run and
//! `demos collect --force` over a good dataset; also Value-DICE and a PPO expert. A run per
//! kill point: `#[ignore]`d, run by CI.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The process's environment for one run: a normalization cache of the test's own (warmed by
/// the reference run, so that every run crosses the same points).
fn bco(args: &[String], cache: &Path, failpoint: Option<usize>) -> Output {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_bco"));
    cmd.args(args).env("BCO_CACHE_DIR", cache);
    match failpoint {
        Some(n) => cmd.env("BCO_FAILPOINT", n.to_string()),
        None => cmd.env_remove("BCO_FAILPOINT"),
    };
    cmd.output().expect("run bco")
}

fn ok(out: &Output, what: &str) {
    assert!(
        out.status.success(),
        "{what} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// What a file holds, read as its format says (safetensors headers and the JSON of state
/// files list their entries in any order; wall times differ from run to run).
#[derive(Debug, PartialEq)]
enum Content {
    Bytes(Vec<u8>),
    Json(serde_json::Value),
    Csv(Vec<Vec<String>>),
    Tensors(
        Option<BTreeMap<String, String>>,
        BTreeMap<String, (String, Vec<usize>, Vec<u8>)>,
    ),
    Dataset(String),
    Toml(toml::Table),
    /// A TensorBoard event file's scalars (step, tag, float32 bits): its wall times aside.
    Events(Vec<(i64, String, u32)>),
}

/// Keys that hold wall time.
const CLOCKS: [&str; 2] = ["seconds", "steps_per_second"];

/// TensorBoard's tags of those columns.
const CLOCK_TAGS: [&str; 3] = ["time/iteration_seconds", "time/time_elapsed", "time/fps"];

/// Keys that hold checksums of files, which differ with the files' bytes where their
/// content does not: wall times, and burn's records list their entries in any order.
const CHECKSUMS: [&str; 3] = ["bco_sha256", "files", "progress_sha256"];

fn without_clocks(mut v: serde_json::Value) -> serde_json::Value {
    match &mut v {
        serde_json::Value::Object(map) => {
            for k in CLOCKS.iter().chain(&CHECKSUMS) {
                map.remove(*k);
            }
            // The event file's name holds the time it was made.
            if let Some(serde_json::Value::Object(tb)) = map.get_mut("tensorboard") {
                tb.remove("file");
            }
            for value in map.values_mut() {
                *value = without_clocks(value.take());
            }
        }
        serde_json::Value::Array(items) => {
            for item in items.iter_mut() {
                *item = without_clocks(item.take());
            }
        }
        _ => {}
    }
    v
}

fn read(path: &Path) -> Content {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    if name.contains(".tfevents.") {
        let scalars = bco_run::tensorboard::read_scalars(path).expect("an event file");
        return Content::Events(
            scalars
                .into_iter()
                .filter(|(_, tag, _)| !CLOCK_TAGS.contains(&tag.as_str()))
                .map(|(step, tag, v)| (step, tag, v.to_bits()))
                .collect(),
        );
    }
    let bytes = std::fs::read(path).expect("read");
    if name.ends_with(".safetensors") {
        let (_, header) =
            safetensors::SafeTensors::read_metadata(&bytes).expect("safetensors header");
        let tensors = safetensors::SafeTensors::deserialize(&bytes).expect("safetensors");
        let mut all = BTreeMap::new();
        for (k, t) in tensors.tensors() {
            all.insert(
                k,
                (
                    format!("{:?}", t.dtype()),
                    t.shape().to_vec(),
                    t.data().to_vec(),
                ),
            );
        }
        let meta = header
            .metadata()
            .as_ref()
            .map(|m| m.iter().map(|(k, v)| (k.clone(), v.clone())).collect());
        return Content::Tensors(meta, all);
    }
    if name.ends_with(".json") {
        return Content::Json(without_clocks(
            serde_json::from_slice(&bytes).expect("json"),
        ));
    }
    if name.ends_with(".toml") {
        let text = String::from_utf8(bytes).expect("utf-8 config");
        return Content::Toml(text.parse().expect("toml"));
    }
    if name.ends_with(".csv") {
        let mut reader = csv::Reader::from_reader(bytes.as_slice());
        let header: Vec<String> = reader
            .headers()
            .expect("header")
            .iter()
            .map(String::from)
            .collect();
        let keep: Vec<usize> = (0..header.len())
            .filter(|&i| !CLOCKS.contains(&header[i].as_str()))
            .collect();
        let mut rows = vec![keep.iter().map(|&i| header[i].clone()).collect()];
        for r in reader.records() {
            let r = r.expect("csv row");
            rows.push(
                keep.iter()
                    .map(|&i| r.get(i).unwrap_or("").to_string())
                    .collect(),
            );
        }
        return Content::Csv(rows);
    }
    Content::Bytes(bytes)
}

/// Every file of a run directory by its path inside it, read by content. A Minari dataset
/// folder is one entry: the dataset it loads as.
fn snapshot(root: &Path) -> BTreeMap<String, Content> {
    fn walk(root: &Path, dir: &Path, out: &mut BTreeMap<String, Content>) {
        if dir.join("data").join("main_data.hdf5").exists() {
            let d = bco_demos::minari::load(dir).expect("dataset");
            let rel = dir.strip_prefix(root).unwrap_or(dir).display().to_string();
            out.insert(rel, Content::Dataset(format!("{:?}", (d.episodes, d.info))));
            return;
        }
        let mut entries: Vec<PathBuf> = std::fs::read_dir(dir)
            .expect("read_dir")
            .flatten()
            .map(|e| e.path())
            .collect();
        entries.sort();
        for p in entries {
            let name = p
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default();
            if name == ".lock" {
                continue;
            }
            if p.is_dir() {
                walk(root, &p, out);
            } else {
                let mut rel = p.strip_prefix(root).unwrap_or(&p).display().to_string();
                // One event file a run, named by the time it was made.
                if name.contains(".tfevents.") {
                    rel = "tb/events".to_string();
                }
                out.insert(rel, read(&p));
            }
        }
    }
    let mut out = BTreeMap::new();
    walk(root, root, &mut out);
    out
}

/// `args` with its `OUT` replaced by `out`.
fn with_out(args: &[&str], out: &Path) -> Vec<String> {
    args.iter()
        .map(|a| {
            if *a == "OUT" {
                out.display().to_string()
            } else {
                a.to_string()
            }
        })
        .collect()
}

/// Kill `args` (whose `--out` is `OUT`) at each of its write points in turn; each time, run
/// it again to the end and compare the run directory with the uninterrupted one. `before`
/// prepares a fresh `OUT` (for `demos collect --force`: a good dataset to replace).
fn crash_at_every_point(name: &str, args: &[&str], before: &dyn Fn(&Path, &Path)) {
    let tmp = tempfile::tempdir().expect("tempdir");
    let cache = tmp.path().join("cache");
    let args_for = |out: &Path| with_out(args, out);
    // Warm the cache, then count the points of a whole run and keep it as the reference.
    let warm = tmp.path().join("warm");
    before(&warm, &cache);
    ok(&bco(&args_for(&warm), &cache, None), "warm-up");
    let reference = tmp.path().join("reference");
    before(&reference, &cache);
    let counted = bco(&args_for(&reference), &cache, Some(0));
    ok(&counted, "reference run");
    let points = String::from_utf8_lossy(&counted.stderr)
        .lines()
        .filter(|l| l.starts_with("bco failpoint "))
        .count();
    assert!(points >= 6, "{name}: only {points} write points");
    let want = snapshot(&reference);
    for n in 1..=points {
        let out = tmp.path().join(format!("killed-{n}"));
        before(&out, &cache);
        let killed = bco(&args_for(&out), &cache, Some(n));
        assert!(
            !killed.status.success(),
            "{name}: point {n} of {points} did not stop the run"
        );
        let again = bco(&args_for(&out), &cache, None);
        ok(
            &again,
            &format!("{name}: the rerun after a kill at point {n}"),
        );
        let got = snapshot(&out);
        let keys = |m: &BTreeMap<String, Content>| m.keys().cloned().collect::<Vec<_>>();
        assert_eq!(
            keys(&got),
            keys(&want),
            "{name}: files after a kill at point {n}"
        );
        for (file, content) in &want {
            assert!(
                got[file] == *content,
                "{name}: {file} differs after a kill at point {n} of {points}"
            );
        }
        std::fs::remove_dir_all(&out).ok();
    }
    eprintln!("{name}: {points} kill points, every rerun equal to the uninterrupted run");
}

fn nothing(_: &Path, _: &Path) {}

/// A copy of folder `from` at `to`.
fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).expect("mkdir");
    for entry in std::fs::read_dir(from).expect("read_dir").flatten() {
        let p = entry.path();
        let target = to.join(entry.file_name());
        if p.is_dir() {
            copy_dir(&p, &target);
        } else {
            std::fs::copy(&p, &target).expect("copy");
        }
    }
}

/// Every file under `dir` (bco's lock aside), by its path inside it.
fn files(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir(dir).expect("read_dir").flatten() {
        let p = entry.path();
        if p.is_dir() {
            out.extend(
                files(&p)
                    .into_iter()
                    .map(|f| Path::new(&entry.file_name()).join(f)),
            );
        } else if entry.file_name() != ".lock" {
            out.push(PathBuf::from(entry.file_name()));
        }
    }
    out.sort();
    out
}

/// Kill `args` (whose `--out` is `OUT`) right after its first commit (the first write point
/// named `commit`), then damage one byte of one file of what it left (`per_file` places in
/// each file: its first and last bytes and others drawn from a seeded generator) and run it
/// again. Each rerun must refuse with an error (not a panic), or end with files equal in
/// content to the uninterrupted run's: a damaged file never changes a result.
fn damage_every_file_after_a_commit(name: &str, args: &[&str], commit: &str, per_file: usize) {
    use rand::{Rng, SeedableRng};
    let tmp = tempfile::tempdir().expect("tempdir");
    let cache = tmp.path().join("cache");
    let args_for = |out: &Path| with_out(args, out);
    let warm = tmp.path().join("warm");
    ok(&bco(&args_for(&warm), &cache, None), "warm-up");
    let reference = tmp.path().join("reference");
    let counted = bco(&args_for(&reference), &cache, Some(0));
    ok(&counted, "reference run");
    let want = snapshot(&reference);
    let stderr = String::from_utf8_lossy(&counted.stderr).into_owned();
    let point = stderr
        .lines()
        .filter_map(|l| l.strip_prefix("bco failpoint "))
        .position(|l| l.ends_with(commit))
        .unwrap_or_else(|| panic!("{name}: no write point {commit:?}"))
        + 1;
    let committed = tmp.path().join("committed");
    assert!(
        !bco(&args_for(&committed), &cache, Some(point))
            .status
            .success()
    );
    // Undamaged, it resumes to the uninterrupted run's files.
    let control = tmp.path().join("control");
    copy_dir(&committed, &control);
    ok(
        &bco(&args_for(&control), &cache, None),
        "the undamaged resume",
    );
    let got = snapshot(&control);
    assert_eq!(
        got.keys().collect::<Vec<_>>(),
        want.keys().collect::<Vec<_>>(),
        "{name}"
    );
    for (f, content) in &want {
        assert!(
            got[f] == *content,
            "{name}: the undamaged resume differs in {f}"
        );
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let (mut refused, mut same) = (0, 0);
    for file in files(&committed) {
        let len = std::fs::metadata(committed.join(&file))
            .expect("stat")
            .len() as usize;
        let mut places = vec![0, len.saturating_sub(1)];
        places.extend((2..per_file).map(|_| rng.random_range(0..len.max(1))));
        for at in places.into_iter().take(per_file.min(len)) {
            let case = tmp.path().join("case");
            std::fs::remove_dir_all(&case).ok();
            copy_dir(&committed, &case);
            let path = case.join(&file);
            let mut bytes = std::fs::read(&path).expect("read");
            bytes[at] ^= 0x5a;
            std::fs::write(&path, &bytes).expect("write");
            let what = format!("{name}: {} damaged at byte {at} of {len}", file.display());
            let out = bco(&args_for(&case), &cache, None);
            let err = String::from_utf8_lossy(&out.stderr);
            assert!(!err.contains("panicked"), "{what}: a panic:\n{err}");
            if !out.status.success() {
                assert!(
                    err.contains("error"),
                    "{what}: failed without an error:\n{err}"
                );
                if std::env::var_os("BCO_SHOW_REFUSALS").is_some() {
                    eprintln!("{what}: {}", err.trim());
                }
                refused += 1;
                continue;
            }
            let got = std::panic::catch_unwind(|| snapshot(&case))
                .unwrap_or_else(|_| panic!("{what}: the rerun succeeded and left a damaged file"));
            assert_eq!(
                got.keys().collect::<Vec<_>>(),
                want.keys().collect::<Vec<_>>(),
                "{what}"
            );
            for (f, content) in &want {
                assert!(
                    got[f] == *content,
                    "{what}: the rerun succeeded with {f} changed"
                );
            }
            same += 1;
        }
    }
    eprintln!(
        "{name}: {} damaged files after a commit: {refused} refused with an error, {same} resumed to the uninterrupted run's files",
        refused + same
    );
}

fn write(dir: &Path, name: &str, text: &str) -> String {
    std::fs::create_dir_all(dir).expect("mkdir");
    let p = dir.join(name);
    std::fs::write(&p, text).expect("write");
    p.display().to_string()
}

fn demos(dir: &Path, env: &str, expert: &str, episodes: &str) -> String {
    let out = dir.join(format!("demos-{env}"));
    if !out.exists() {
        let cache = dir.join("cache");
        let mut args = vec![
            "--threads",
            "1",
            "demos",
            "collect",
            "--env",
            env,
            "--expert",
            expert,
        ];
        // The discrete epsilon-expert; MountainCarContinuous's scripted expert takes no noise.
        if expert == "scripted" && env == "MountainCar-v0" {
            args.extend(["--epsilon", "0.01"]);
        }
        let o = out.display().to_string();
        args.extend(["--episodes", episodes, "--seed", "0", "--out", &o]);
        let args: Vec<String> = args.iter().map(|s| s.to_string()).collect();
        ok(&bco(&args, &cache, None), "demos");
    }
    out.display().to_string()
}

/// The arguments of a short learner run of config `file` (a `bco run` file).
fn run_args(config: &str) -> [&str; 6] {
    ["--threads", "1", "run", config, "--out", "OUT"]
}

/// The arguments of a short expert run of config `file`.
fn expert_args(config: &str) -> [&str; 8] {
    [
        "--threads",
        "1",
        "expert",
        "train",
        "--config",
        config,
        "--out",
        "OUT",
    ]
}

/// A BCO* run's config in `dir`: 3 iterations on MountainCar, small nets.
fn bco_star_config(dir: &Path) -> String {
    let d = demos(dir, "MountainCar-v0", "scripted", "6");
    write(
        dir,
        "star.toml",
        &format!(
            "algo = \"bco-star\"\nenv = \"MountainCar-v0\"\ndemos = \"{d}\"\nlabeled = 1\nseed = 0\n\n\
             [normalization]\nexpert = \"scripted\"\nepsilon = 0.01\nepisodes = 20\n\n\
             [bco_star]\nmax_iterations = 2\nrollouts_per_iteration = 3\neval_episodes = 3\n\
             [bco_star.policy_net]\nhidden = [16]\nmax_epochs = 4\n\
             [bco_star.inverse_net]\nhidden = [16]\nmax_epochs = 4\n"
        ),
    )
}

/// A GAIL run's config in `dir`: 2 iterations on CartPole from the published expert.
fn gail_config(dir: &Path) -> String {
    let expert = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../experts/cartpole-v1-ppo/policy.safetensors"
    );
    let d = demos(dir, "CartPole-v1", expert, "2");
    write(
        dir,
        "gail.toml",
        &format!(
            "algo = \"gail\"\nenv = \"CartPole-v1\"\ndemos = \"{d}\"\nlabeled = 2\nseed = 0\n\n\
             [normalization]\nepisodes = 20\n\n\
             [gail]\ntotal_steps = 256\nrounds_per_iteration = 1\ndemo_batch_size = 32\neval_episodes = 2\n\
             [gail.ppo]\nn_envs = 2\nn_steps = 64\nbatch_size = 64\nn_epochs = 1\nhidden = [16, 16]\n"
        ),
    )
}

/// A Value-DICE run's config in `dir`: 100 steps an iteration in 999-step episodes, so every
/// commit lands mid-episode and a resume puts the env back in its saved state (and the
/// replay buffer, the optimizers').
fn value_dice_config(dir: &Path) -> String {
    let d = demos(dir, "MountainCarContinuous-v0", "scripted", "2");
    write(
        dir,
        "vd.toml",
        &format!(
            "algo = \"value-dice\"\nenv = \"MountainCarContinuous-v0\"\ndemos = \"{d}\"\nlabeled = 2\nseed = 0\n\n\
             [normalization]\nepisodes = 5\n\n\
             [value_dice]\nhidden = [16, 16]\nbatch_size = 32\nupdates_per_step = 1\ntotal_steps = 300\n\
             random_steps = 100\nstart_training_steps = 50\nsteps_per_iteration = 100\neval_episodes = 1\n"
        ),
    )
}

/// A DQN expert's config in `dir`: 3 checkpoints on CartPole.
fn dqn_config(dir: &Path) -> String {
    write(
        dir,
        "dqn.toml",
        "algo = \"dqn\"\nenv = \"CartPole-v1\"\ntotal_steps = 900\neval_freq = 300\neval_episodes = 2\n\
         checkpoint_freq = 300\nlog_interval = 150\n\n[dqn]\nhidden = [16, 16]\nlearning_starts = 100\n\
         batch_size = 16\ntarget_update_interval = 100\n",
    )
}

/// A PPO expert's config in `dir`: checkpoints between rollouts, so the vector env's
/// episodes are cut mid-way at each.
fn ppo_config(dir: &Path) -> String {
    write(
        dir,
        "ppo.toml",
        "algo = \"ppo\"\nenv = \"CartPole-v1\"\ntotal_steps = 768\neval_freq = 256\neval_episodes = 2\n\
         checkpoint_freq = 256\nlog_interval = 128\n\n[ppo]\nn_envs = 2\nn_steps = 64\nbatch_size = 64\n\
         n_epochs = 1\nhidden = [16, 16]\n",
    )
}

/// The write point of a learner run's commit, and of an expert run's.
const RUN_COMMIT: &str = "atomic write: state.json renamed into place";
const EXPERT_COMMIT: &str = "expert checkpoint: new in place";

/// The two proofs for one kind of run: killed at every write in turn, and damaged (a byte of
/// one file) after a commit; `$config` writes its config in a folder, `$args` makes the
/// command line, `$commit` names its commit's write point.
macro_rules! resume_proofs {
    ($killed:ident, $damaged:ident, $name:literal, $config:ident, $args:ident, $commit:ident) => {
        #[test]
        #[ignore = "seconds to a minute: every kill point is a run; run by CI (tools/test.sh --ignored)"]
        fn $killed() {
            let tmp = tempfile::tempdir().expect("tempdir");
            crash_at_every_point($name, &$args(&$config(tmp.path())), &nothing);
        }

        #[test]
        #[ignore = "seconds to a minute: every damaged file is a run; run by CI (tools/test.sh --ignored)"]
        fn $damaged() {
            let tmp = tempfile::tempdir().expect("tempdir");
            let config = $config(tmp.path());
            damage_every_file_after_a_commit($name, &$args(&config), $commit, 16);
        }
    };
}

resume_proofs!(
    a_bco_star_run_killed_at_any_write_resumes_to_the_same_files,
    a_damaged_bco_star_run_is_refused_or_resumes_to_the_same_files,
    "bco-star",
    bco_star_config,
    run_args,
    RUN_COMMIT
);
resume_proofs!(
    a_gail_run_killed_at_any_write_resumes_to_the_same_files,
    a_damaged_gail_run_is_refused_or_resumes_to_the_same_files,
    "gail",
    gail_config,
    run_args,
    RUN_COMMIT
);
resume_proofs!(
    a_value_dice_run_killed_at_any_write_resumes_to_the_same_files,
    a_damaged_value_dice_run_is_refused_or_resumes_to_the_same_files,
    "value-dice",
    value_dice_config,
    run_args,
    RUN_COMMIT
);
resume_proofs!(
    an_expert_run_killed_at_any_write_resumes_to_the_same_files,
    a_damaged_dqn_expert_run_is_refused_or_resumes_to_the_same_files,
    "dqn expert",
    dqn_config,
    expert_args,
    EXPERT_COMMIT
);
resume_proofs!(
    a_ppo_expert_run_killed_at_any_write_resumes_to_the_same_files,
    a_damaged_ppo_expert_run_is_refused_or_resumes_to_the_same_files,
    "ppo expert",
    ppo_config,
    expert_args,
    EXPERT_COMMIT
);

#[test]
#[ignore = "seconds: every kill point is a run; run by CI (tools/test.sh --ignored)"]
fn demos_collect_force_killed_at_any_write_leaves_a_dataset_and_redoes_it() {
    let good = |out: &Path, cache: &Path| {
        let o = out.display().to_string();
        let args: Vec<String> = [
            "--threads",
            "1",
            "demos",
            "collect",
            "--env",
            "MountainCar-v0",
            "--expert",
            "scripted",
            "--epsilon",
            "0.01",
            "--episodes",
            "3",
            "--seed",
            "7",
            "--out",
            &o,
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        ok(&bco(&args, cache, None), "the dataset to replace");
    };
    crash_at_every_point(
        "demos collect --force",
        &[
            "--threads",
            "1",
            "demos",
            "collect",
            "--env",
            "MountainCar-v0",
            "--expert",
            "scripted",
            "--epsilon",
            "0.01",
            "--episodes",
            "4",
            "--seed",
            "0",
            "--force",
            "--out",
            "OUT",
        ],
        &good,
    );
}
