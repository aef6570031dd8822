//! Dataset files: Minari's HDF5 layout and Stable-Baselines' expert npz.
//!
//! Round trips, clear errors for broken files, and interop with Python's `minari` both ways
//! (through `tools/minari_interop.py`). The Python tests print a skip message and pass where
//! `python3` lacks the packages of `tools/requirements-interop.txt`, unless
//! `BCO_REQUIRE_INTEROP=1`, which makes that a failure.

use std::ffi::OsStr;
use std::path::{Path, PathBuf};
use std::process::Command;

use bco_demos::{
    Actions, DataError, Dataset, DatasetInfo, Episode, ObservationDtype, StoredDataset, minari, npz,
};
use serde_json::{Value, json};

mod common;

// ------------------------------------------------------------------------------------------
// Hand-made datasets
// ------------------------------------------------------------------------------------------

/// A deterministic value in `[lo, hi]` from a counter.
fn wiggle(k: usize, lo: f32, hi: f32) -> f32 {
    let u = ((k as f32 * 0.618_034).fract() + (k as f32 * 0.1).sin().abs()) / 2.0;
    lo + (hi - lo) * u
}

fn dataset(env_id: &str, lengths: &[usize], labeled: &[bool], dataset_id: &str) -> Dataset {
    let env = bco_envs::make(env_id).unwrap();
    let obs_space = env.observation_space().clone();
    let act_space = env.action_space().clone();
    let (low, high) = match &obs_space {
        bco_envs::Space::Box { low, high, .. } => (low.clone(), high.clone()),
        _ => unreachable!(),
    };
    let d = obs_space.flat_dim();
    let mut k = 0;
    let episodes = lengths
        .iter()
        .zip(labeled)
        .enumerate()
        .map(|(e, (&t, &has_actions))| {
            let mut observations = Vec::new();
            for _ in 0..=t {
                for j in 0..d {
                    k += 1;
                    observations.push(wiggle(k, low[j], high[j]));
                }
            }
            let actions = match &act_space {
                bco_envs::Space::Discrete { n } => {
                    Actions::Discrete((0..t).map(|s| (s * 7 + e) % n).collect())
                }
                bco_envs::Space::Box { .. } => Actions::Continuous {
                    dim: act_space.flat_dim(),
                    values: (0..t * act_space.flat_dim())
                        .map(|s| wiggle(s + 1000 * e, -2.0, 2.0))
                        .collect(),
                },
            };
            let rewards = (0..t)
                .map(|s| -1.0 - (s as f64) * 0.125 - e as f64 / 3.0)
                .collect();
            let terminations = (0..t).map(|s| e == 0 && s + 1 == t).collect();
            let truncations = (0..t).map(|s| e != 0 && s + 1 == t).collect();
            Episode {
                seed: if e == 1 { None } else { Some(40 + e as u64) },
                observations,
                actions: has_actions.then_some(actions),
                rewards,
                terminations,
                truncations,
            }
        })
        .collect();
    let ds = Dataset {
        env_id: env_id.to_string(),
        observation_space: obs_space,
        action_space: act_space,
        episodes,
        info: DatasetInfo {
            dataset_id: dataset_id.to_string(),
            algorithm_name: Some("scripted epsilon-expert (epsilon 0.01)".into()),
            author: Some("bco tests".into()),
            description: Some("hand-made episodes".into()),
        },
    };
    ds.validate().unwrap();
    ds
}

fn mountain_car(labeled: bool) -> Dataset {
    dataset(
        "MountainCar-v0",
        &[5, 1, 7],
        &[labeled; 3],
        "mountaincar/handmade-v0",
    )
}

fn pendulum(labeled: bool) -> Dataset {
    dataset(
        "Pendulum-v1",
        &[4, 6],
        &[labeled; 2],
        "pendulum/handmade-v1",
    )
}

fn tmp() -> tempfile::TempDir {
    tempfile::tempdir().unwrap()
}

fn message(e: &DataError) -> String {
    e.to_string()
}

// ------------------------------------------------------------------------------------------
// Minari: round trips
// ------------------------------------------------------------------------------------------

#[test]
fn minari_round_trips_discrete_and_continuous() {
    for ds in [mountain_car(true), pendulum(true)] {
        let dir = tmp();
        minari::save(&ds, dir.path()).unwrap();
        assert!(dir.path().join("data/main_data.hdf5").is_file());
        assert!(dir.path().join("data/metadata.json").is_file());
        let back = minari::load(dir.path()).unwrap();
        assert_eq!(back, ds, "{}", ds.env_id);
        // The data folder itself, as Minari's own paths name it.
        assert_eq!(minari::load(&dir.path().join("data")).unwrap(), ds);
    }
}

#[test]
fn minari_round_trips_observation_only_and_mixed_episodes() {
    for ds in [mountain_car(false), pendulum(false)] {
        let dir = tmp();
        minari::save(&ds, dir.path()).unwrap();
        let back = minari::load(dir.path()).unwrap();
        assert!(back.episodes.iter().all(|e| e.actions.is_none()));
        assert_eq!(back, ds);
    }
    let mixed = dataset(
        "MountainCar-v0",
        &[3, 2, 4],
        &[true, false, true],
        "mountaincar/mixed-v0",
    );
    let dir = tmp();
    minari::save(&mixed, dir.path()).unwrap();
    assert_eq!(minari::load(dir.path()).unwrap(), mixed);
}

#[test]
fn minari_save_overwrites_and_leaves_no_temporary_files() {
    let dir = tmp();
    minari::save(&mountain_car(true), dir.path()).unwrap();
    let smaller = dataset("MountainCar-v0", &[2], &[true], "mountaincar/small-v0");
    minari::save(&smaller, dir.path()).unwrap();
    assert_eq!(minari::load(dir.path()).unwrap(), smaller);
    let names: Vec<String> = std::fs::read_dir(dir.path().join("data"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    let mut sorted = names.clone();
    sorted.sort();
    assert_eq!(sorted, ["main_data.hdf5", "metadata.json"], "{names:?}");
    // Nor beside `data` (where a save writes its new folder before swapping it in).
    let names: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(names, ["data"]);
}

#[test]
fn minari_metadata_has_what_minari_writes() {
    let dir = tmp();
    let ds = pendulum(true);
    minari::save(&ds, dir.path()).unwrap();
    let text = std::fs::read_to_string(dir.path().join("data/metadata.json")).unwrap();
    let md: Value = serde_json::from_str(&text).unwrap();
    assert_eq!(md["total_episodes"], 2);
    assert_eq!(md["total_steps"], 10);
    assert_eq!(md["data_format"], "hdf5");
    assert_eq!(md["dataset_id"], "pendulum/handmade-v1");
    assert_eq!(md["minari_version"], "0.5.4");
    assert_eq!(md["author"], json!(["bco tests"]));
    assert!(md["dataset_size"].is_f64());
    assert_eq!(
        md["action_space"],
        r#"{"type": "Box", "dtype": "float32", "shape": [1], "low": [-2.0], "high": [2.0]}"#
    );
    // As Gymnasium 1.4's `gym.spec("Pendulum-v1").to_json()`.
    assert_eq!(
        md["env_spec"],
        r#"{"id": "Pendulum-v1", "entry_point": "gymnasium.envs.classic_control.pendulum:PendulumEnv", "reward_threshold": null, "nondeterministic": false, "max_episode_steps": 200, "order_enforce": true, "disable_env_checker": false, "kwargs": {}, "additional_wrappers": [], "vector_entry_point": null}"#
    );
}

#[test]
fn minari_empty_dataset_id_gets_a_default_and_a_bad_one_is_refused() {
    let mut ds = mountain_car(true);
    ds.info.dataset_id.clear();
    let dir = tmp();
    minari::save(&ds, dir.path()).unwrap();
    assert_eq!(
        minari::load(dir.path()).unwrap().info.dataset_id,
        "bco/mountaincar-v0"
    );
    ds.info.dataset_id = "no version".into();
    let err = minari::save(&ds, &dir.path().join("other")).unwrap_err();
    assert!(matches!(err, DataError::Write { .. }), "{err}");
    assert!(message(&err).contains("(namespace/)name-vN"), "{err}");
}

#[test]
fn minari_reads_python_infinity_tokens() {
    // CartPole's observation box has infinite bounds, which Python writes as `Infinity`.
    let env = bco_envs::make("CartPole-v1").unwrap();
    let ds = Dataset {
        env_id: "CartPole-v1".into(),
        observation_space: env.observation_space().clone(),
        action_space: env.action_space().clone(),
        episodes: vec![Episode {
            seed: Some(3),
            observations: vec![0.01, -0.02, 0.03, 0.04, 0.02, 0.17, 0.03, -0.25],
            actions: Some(Actions::Discrete(vec![1])),
            rewards: vec![1.0],
            terminations: vec![false],
            truncations: vec![false],
        }],
        info: DatasetInfo {
            dataset_id: "cartpole/one-step-v0".into(),
            ..Default::default()
        },
    };
    let dir = tmp();
    minari::save(&ds, dir.path()).unwrap();
    let text = std::fs::read_to_string(dir.path().join("data/metadata.json")).unwrap();
    if ds.observation_space.describe().contains("inf") {
        assert!(text.contains("Infinity"), "{text}");
    }
    assert_eq!(minari::load(dir.path()).unwrap(), ds);
}

// ------------------------------------------------------------------------------------------
// Minari: broken files
// ------------------------------------------------------------------------------------------

#[test]
fn minari_missing_directory_or_files_are_not_found() {
    let dir = tmp();
    let missing = dir.path().join("nothing-here");
    let err = minari::load(&missing).unwrap_err();
    assert!(matches!(err, DataError::NotFound { .. }), "{err}");
    assert!(message(&err).contains("nothing-here"), "{err}");

    let err = minari::load(dir.path()).unwrap_err();
    assert!(matches!(err, DataError::NotFound { .. }), "{err}");
    assert!(message(&err).contains("metadata.json"), "{err}");

    minari::save(&mountain_car(true), dir.path()).unwrap();
    std::fs::remove_file(dir.path().join("data/main_data.hdf5")).unwrap();
    let err = minari::load(dir.path()).unwrap_err();
    assert!(matches!(err, DataError::NotFound { .. }), "{err}");
    assert!(message(&err).contains("main_data.hdf5"), "{err}");
}

#[test]
fn minari_truncated_or_garbage_hdf5_is_corrupt() {
    let dir = tmp();
    minari::save(&pendulum(true), dir.path()).unwrap();
    let h5 = dir.path().join("data/main_data.hdf5");
    let bytes = std::fs::read(&h5).unwrap();
    for cut in [bytes.len() / 2, bytes.len() - 100, 700, 8, 0] {
        std::fs::write(&h5, &bytes[..cut]).unwrap();
        let err = minari::load(dir.path()).unwrap_err();
        assert!(
            matches!(err, DataError::Corrupt { .. }),
            "cut at {cut}: {err}"
        );
        assert!(message(&err).contains("main_data.hdf5"), "{err}");
    }
    std::fs::write(&h5, b"this is not an HDF5 file at all").unwrap();
    let err = minari::load(dir.path()).unwrap_err();
    assert!(matches!(err, DataError::Corrupt { .. }), "{err}");
}

/// Edit the metadata as another program would: without bco's checksum, which would refuse
/// the edited file before the checks these tests are about.
fn edit_metadata(dir: &Path, edit: impl FnOnce(&mut serde_json::Map<String, Value>)) {
    let path = dir.join("data/metadata.json");
    let mut md: Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    md.as_object_mut().unwrap().remove(minari::CHECKSUM_KEY);
    edit(md.as_object_mut().unwrap());
    std::fs::write(&path, serde_json::to_string(&md).unwrap()).unwrap();
}

#[test]
fn minari_metadata_with_wrong_dims_or_env_is_refused() {
    let dir = tmp();
    minari::save(&mountain_car(true), dir.path()).unwrap();

    // An observation space of another shape than MountainCar's.
    edit_metadata(dir.path(), |md| {
        md.insert(
            "observation_space".into(),
            json!(r#"{"type": "Box", "dtype": "float32", "shape": [3], "low": [-1.0, -1.0, -8.0], "high": [1.0, 1.0, 8.0]}"#),
        );
    });
    let err = minari::load(dir.path()).unwrap_err();
    assert!(matches!(err, DataError::EnvMismatch { .. }), "{err}");
    assert!(message(&err).contains("MountainCar-v0"), "{err}");
    assert!(message(&err).contains("(3,)"), "{err}");

    // An env this process does not know (a user's own, recorded elsewhere): its recorded
    // spaces stand; without them the dataset cannot be read.
    minari::save(&mountain_car(true), dir.path()).unwrap();
    edit_metadata(dir.path(), |md| {
        let spec = md["env_spec"]
            .as_str()
            .unwrap()
            .replace("MountainCar-v0", "Nope-v9");
        md.insert("env_spec".into(), json!(spec));
    });
    let read = minari::load(dir.path()).expect("an unknown env with recorded spaces loads");
    assert_eq!(read.env_id, "Nope-v9");
    assert_eq!(read.observation_space, mountain_car(true).observation_space);
    edit_metadata(dir.path(), |md| {
        md.remove("observation_space");
    });
    let err = minari::load(dir.path()).unwrap_err();
    assert!(matches!(err, DataError::Corrupt { .. }), "{err}");
    assert!(message(&err).contains("Nope-v9"), "{err}");
    assert!(message(&err).contains("records no spaces"), "{err}");
    assert!(message(&err).contains("metadata.json"), "{err}");

    // Counts that do not match the file.
    minari::save(&mountain_car(true), dir.path()).unwrap();
    edit_metadata(dir.path(), |md| {
        md.insert("total_steps".into(), json!(99));
    });
    let err = minari::load(dir.path()).unwrap_err();
    assert!(matches!(err, DataError::Corrupt { .. }), "{err}");
    assert!(message(&err).contains("total_steps"), "{err}");
    minari::save(&mountain_car(true), dir.path()).unwrap();
    edit_metadata(dir.path(), |md| {
        md.insert("total_episodes".into(), json!(4));
    });
    let err = minari::load(dir.path()).unwrap_err();
    assert!(message(&err).contains("episode_3"), "{err}");

    // Not JSON at all, and a missing field.
    std::fs::write(
        dir.path().join("data/metadata.json"),
        "{\"total_episodes\": 3,",
    )
    .unwrap();
    let err = minari::load(dir.path()).unwrap_err();
    assert!(matches!(err, DataError::Corrupt { .. }), "{err}");
    minari::save(&mountain_car(true), dir.path()).unwrap();
    edit_metadata(dir.path(), |md| {
        md.remove("env_spec");
    });
    let err = minari::load(dir.path()).unwrap_err();
    assert!(message(&err).contains("env_spec"), "{err}");
}

#[test]
fn minari_data_of_other_dims_than_metadata_is_corrupt() {
    // Pendulum data (3-dim observations) under MountainCar metadata (2-dim).
    let mc = dataset("MountainCar-v0", &[3, 2], &[true, true], "mc/x-v0");
    let pe = dataset("Pendulum-v1", &[3, 2], &[true, true], "pe/x-v0");
    let (a, b) = (tmp(), tmp());
    minari::save(&mc, a.path()).unwrap();
    minari::save(&pe, b.path()).unwrap();
    std::fs::copy(
        a.path().join("data/metadata.json"),
        b.path().join("data/metadata.json"),
    )
    .unwrap();
    // bco's checksum of the other file refuses it before it is read...
    let err = minari::load(b.path()).unwrap_err();
    assert!(matches!(err, DataError::Corrupt { .. }), "{err}");
    assert!(message(&err).contains("SHA-256"), "{err}");
    assert!(message(&err).contains("main_data.hdf5"), "{err}");
    // ... and without it (another writer's metadata), the shapes do.
    edit_metadata(b.path(), |_| {});
    let err = minari::load(b.path()).unwrap_err();
    assert!(matches!(err, DataError::Corrupt { .. }), "{err}");
    assert!(message(&err).contains("episode_0/observations"), "{err}");
    assert!(message(&err).contains("main_data.hdf5"), "{err}");
}

#[test]
fn minari_save_refuses_a_dataset_that_does_not_fit_its_env() {
    let mut ds = mountain_car(true);
    ds.env_id = "Pendulum-v1".into();
    let err = minari::save(&ds, tmp().path()).unwrap_err();
    assert!(matches!(err, DataError::EnvMismatch { .. }), "{err}");
    // An env this process cannot make: the dataset's own spaces stand, and its id is kept.
    ds.env_id = "py:my_robot:MyRobot-v0".into();
    let dir = tmp();
    minari::save(&ds, dir.path()).expect("a user's env's dataset saves");
    let md = std::fs::read_to_string(dir.path().join("data").join("metadata.json")).unwrap();
    assert!(md.contains(r#"\"id\": \"my_robot:MyRobot-v0\""#), "{md}");
    assert_eq!(
        minari::load(dir.path()).unwrap().env_id,
        "my_robot:MyRobot-v0"
    );
}

// ------------------------------------------------------------------------------------------
// npz
// ------------------------------------------------------------------------------------------

#[test]
fn npz_round_trips_discrete_and_continuous_labeled_or_not() {
    for ds in [
        mountain_car(true),
        pendulum(true),
        mountain_car(false),
        pendulum(false),
    ] {
        let dir = tmp();
        let path = dir.path().join("expert.npz");
        npz::save(&ds, &path).unwrap();
        let back = npz::load(&path, &ds.env_id).unwrap();
        assert_eq!(back, ds, "{} labeled={}", ds.env_id, ds.is_labeled());
    }
}

#[test]
fn npz_refuses_what_it_cannot_store() {
    let dir = tmp();
    let path = dir.path().join("x.npz");
    let mixed = dataset("MountainCar-v0", &[3, 2], &[true, false], "m/x-v0");
    let err = npz::save(&mixed, &path).unwrap_err();
    assert!(matches!(err, DataError::Write { .. }), "{err}");
    assert!(message(&err).contains("without_actions"), "{err}");
    let empty = dataset("MountainCar-v0", &[3, 0], &[true, true], "m/x-v0");
    let err = npz::save(&empty, &path).unwrap_err();
    assert!(message(&err).contains("episode 1 has no steps"), "{err}");
    assert!(!path.exists());
}

/// An npz with only Stable-Baselines' five arrays, as `generate_expert_traj` writes it.
fn write_sb_npz(
    path: &Path,
    obs: &[f32],
    obs_dim: u64,
    actions: &[i64],
    rewards: &[f64],
    starts: &[bool],
    returns: &[f64],
) {
    use npyz::WriterBuilder;
    let n = rewards.len() as u64;
    let mut npz = npyz::npz::NpzWriter::create(path).unwrap();
    fn put<T: npyz::AutoSerialize + Copy, W: std::io::Write + std::io::Seek>(
        npz: &mut npyz::npz::NpzWriter<W>,
        name: &str,
        shape: &[u64],
        values: &[T],
    ) {
        let mut w = npz
            .array::<T>(name, Default::default())
            .unwrap()
            .default_dtype()
            .shape(shape)
            .begin_nd()
            .unwrap();
        w.extend(values.iter().copied()).unwrap();
        w.finish().unwrap();
    }
    put(&mut npz, "actions", &[n, 1], actions);
    put(&mut npz, "obs", &[n, obs_dim], obs);
    put(&mut npz, "rewards", &[n], rewards);
    put(
        &mut npz,
        "episode_returns",
        &[returns.len() as u64],
        returns,
    );
    put(&mut npz, "episode_starts", &[n], starts);
    npz.zip_writer().finish().unwrap();
}

#[test]
fn npz_from_stable_baselines_drops_each_episodes_last_row() {
    let dir = tmp();
    let path = dir.path().join("expert_mountaincar.npz");
    // Two episodes of 3 and 2 rows.
    let obs = [
        -0.5, 0.0, -0.49, 0.001, -0.48, 0.002, -0.4, 0.0, -0.41, -0.001,
    ];
    let actions = [2, 2, 0, 1, 0];
    let rewards = [-1.0, -1.0, -1.0, -1.0, -1.0];
    let starts = [true, false, false, true, false];
    write_sb_npz(&path, &obs, 2, &actions, &rewards, &starts, &[-3.0, -2.0]);
    let ds = npz::load(&path, "MountainCar-v0").unwrap();
    assert_eq!(ds.episodes.len(), 2);
    let e0 = &ds.episodes[0];
    assert_eq!(e0.len(), 2);
    assert_eq!(e0.observations, obs[..6].to_vec());
    assert_eq!(e0.actions, Some(Actions::Discrete(vec![2, 2])));
    assert_eq!(e0.rewards, vec![-1.0, -1.0]);
    assert_eq!(e0.terminations, vec![false, false]);
    assert_eq!(e0.truncations, vec![false, true]);
    assert_eq!(e0.seed, None);
    let e1 = &ds.episodes[1];
    assert_eq!(e1.len(), 1);
    assert_eq!(e1.observations, obs[6..].to_vec());
    assert_eq!(e1.actions, Some(Actions::Discrete(vec![1])));
    assert_eq!(ds.info, DatasetInfo::default());

    // Saving it again and loading gives the same dataset: nothing more is lost.
    let again = dir.path().join("again.npz");
    npz::save(&ds, &again).unwrap();
    assert_eq!(npz::load(&again, "MountainCar-v0").unwrap(), ds);

    // As the wrong env: the observation width does not fit.
    let err = npz::load(&path, "Pendulum-v1").unwrap_err();
    assert!(matches!(err, DataError::EnvMismatch { .. }), "{err}");
    assert!(message(&err).contains("Pendulum-v1"), "{err}");

    // Inconsistent arrays.
    write_sb_npz(
        &path,
        &obs,
        2,
        &actions,
        &rewards,
        &[false, false, false, true, false],
        &[-3.0, -2.0],
    );
    let err = npz::load(&path, "MountainCar-v0").unwrap_err();
    assert!(message(&err).contains("episode_starts"), "{err}");
    write_sb_npz(&path, &obs, 2, &actions, &rewards, &starts, &[-5.0]);
    let err = npz::load(&path, "MountainCar-v0").unwrap_err();
    assert!(message(&err).contains("episode_returns"), "{err}");
    write_sb_npz(
        &path,
        &obs,
        2,
        &[2, 2, 0, 7, 0],
        &rewards,
        &starts,
        &[-3.0, -2.0],
    );
    let err = npz::load(&path, "MountainCar-v0").unwrap_err();
    assert!(message(&err).contains("Discrete(3)"), "{err}");
}

#[test]
fn npz_broken_files_give_clear_errors() {
    let dir = tmp();
    let path = dir.path().join("expert.npz");
    let err = npz::load(&path, "MountainCar-v0").unwrap_err();
    assert!(matches!(err, DataError::NotFound { .. }), "{err}");

    npz::save(&pendulum(true), &path).unwrap();
    let err = npz::load(&path, "MountainCar-v0").unwrap_err();
    assert!(matches!(err, DataError::EnvMismatch { .. }), "{err}");
    assert!(message(&err).contains("Pendulum-v1"), "{err}");
    let err = npz::load(&path, "Nope-v0").unwrap_err();
    assert!(message(&err).contains("Nope-v0"), "{err}");

    let bytes = std::fs::read(&path).unwrap();
    for cut in [bytes.len() / 2, bytes.len() - 10, 10, 0] {
        std::fs::write(&path, &bytes[..cut]).unwrap();
        let err = npz::load(&path, "Pendulum-v1").unwrap_err();
        assert!(
            matches!(err, DataError::Corrupt { .. }),
            "cut at {cut}: {err}"
        );
        assert!(message(&err).contains("expert.npz"), "{err}");
    }
}

// ------------------------------------------------------------------------------------------
// Python interop
// ------------------------------------------------------------------------------------------

fn tool() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tools/minari_interop.py")
}

fn python() -> String {
    std::env::var("BCO_PYTHON").unwrap_or_else(|_| "python3".into())
}

/// Run `tools/minari_interop.py ARGS`: `true` when it passed, `false` (after printing why)
/// when Python or its packages are missing (the tool's exit status 3), a panic when it failed.
///
/// The tests run in parallel, and HDF5 files stay locked while any process has them open: the
/// child inherits none of this process's open files ([`common::no_inherited_files`]: else a
/// Python child holds the lock of a file another test's thread had open when it was spawned,
/// and that test's Python cannot open it), and its h5py takes no locks
/// (`HDF5_USE_FILE_LOCKING=FALSE`: nothing writes a file of these tests while Python reads it).
fn run_tool(test: &str, args: &[&OsStr], env: &[(&str, &Path)]) -> bool {
    let mut cmd = Command::new(python());
    cmd.arg(tool()).args(args);
    cmd.env("HDF5_USE_FILE_LOCKING", "FALSE");
    common::no_inherited_files(&mut cmd);
    for (k, v) in env {
        cmd.env(k, v);
    }
    let skip = |why: String| {
        let msg = format!(
            "{test}: SKIPPED: {} lacks what this test needs ({why}); install it with `pip install -r tools/requirements-interop.txt`",
            python()
        );
        if std::env::var("BCO_REQUIRE_INTEROP").is_ok_and(|v| v == "1") {
            panic!("{msg} (BCO_REQUIRE_INTEROP=1)");
        }
        eprintln!("{msg}");
        false
    };
    let out = match cmd.output() {
        Ok(out) => out,
        Err(e) => return skip(format!("cannot run {}: {e}", python())),
    };
    let stdout = String::from_utf8_lossy(&out.stdout);
    if out.status.code() == Some(3) {
        return skip(stdout.trim().to_string());
    }
    assert!(
        out.status.success(),
        "minari_interop.py {args:?} failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    true
}

fn f32s(v: &[f32]) -> Value {
    json!(v.iter().map(|&x| f64::from(x)).collect::<Vec<f64>>())
}

fn floats(v: &Value) -> Vec<f32> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap() as f32)
        .collect()
}

fn expected_json(ds: &Dataset) -> Value {
    let episodes: Vec<Value> = ds
        .episodes
        .iter()
        .map(|e| {
            let actions = match &e.actions {
                None => Value::Null,
                Some(Actions::Discrete(a)) => json!(a),
                Some(Actions::Continuous { values, .. }) => f32s(values),
            };
            json!({
                "observations": f32s(&e.observations),
                "actions": actions,
                "rewards": e.rewards,
                "terminations": e.terminations,
                "truncations": e.truncations,
                "seed": e.seed,
            })
        })
        .collect();
    json!({
        "env_id": ds.env_id,
        "dataset_id": ds.info.dataset_id,
        "algorithm_name": ds.info.algorithm_name,
        "author": ds.info.author,
        "description": ds.info.description,
        "episodes": episodes,
    })
}

/// Save each dataset as Minari under `root/<dataset_id>` with its expected JSON beside it,
/// and return the tool's `check` arguments.
fn minari_check_args(root: &Path, datasets: &[Dataset]) -> Vec<std::ffi::OsString> {
    let mut args = vec!["check".into()];
    for (i, ds) in datasets.iter().enumerate() {
        let dir = root.join(&ds.info.dataset_id);
        minari::save(ds, &dir).unwrap();
        let expected = root.join(format!("expected-{i}.json"));
        std::fs::write(&expected, expected_json(ds).to_string()).unwrap();
        args.push(dir.into_os_string());
        args.push(expected.into_os_string());
    }
    args
}

fn os(args: &[std::ffi::OsString]) -> Vec<&OsStr> {
    args.iter().map(|a| a.as_os_str()).collect()
}

#[test]
fn python_minari_reads_what_rust_writes() {
    let root = tmp();
    let datasets = [
        mountain_car(true),
        pendulum(true),
        dataset(
            "MountainCar-v0",
            &[3, 2, 4],
            &[true, false, true],
            "mountaincar/mixed-v0",
        ),
        dataset(
            "Pendulum-v1",
            &[4, 6],
            &[false, false],
            "pendulum/observations-only-v1",
        ),
    ];
    // Each under `root/<dataset_id>`, where `minari.load_dataset(dataset_id)` looks with
    // MINARI_DATASETS_PATH = root.
    let args = minari_check_args(root.path(), &datasets);
    let test = "python_minari_reads_what_rust_writes";
    if !run_tool(test, &os(&args), &[("MINARI_DATASETS_PATH", root.path())]) {
        return;
    }

    // Minari's own `combine_datasets` of two of them reads back in Rust: the episodes
    // concatenated, placeholder actions still observation-only (Minari drops the marker
    // attribute and the seeds when it copies episodes).
    let combined = "mountaincar/combined-v0";
    let args: Vec<std::ffi::OsString> = vec![
        "combine".into(),
        root.path().into(),
        combined.into(),
        "mountaincar/mixed-v0".into(),
        "mountaincar/handmade-v0".into(),
    ];
    run_tool(test, &os(&args), &[]);
    let back = minari::load(&root.path().join(combined)).unwrap();
    assert_eq!(back.info.dataset_id, combined);
    let mut want: Vec<Episode> = datasets[2]
        .episodes
        .iter()
        .chain(&datasets[0].episodes)
        .cloned()
        .collect();
    for e in &mut want {
        e.seed = None;
    }
    assert_eq!(back.episodes, want);
    assert!(back.episodes[1].actions.is_none());
}

#[test]
fn rust_reads_what_python_minari_collects() {
    let test = "rust_reads_what_python_minari_collects";
    let root = tmp();
    let report_path = root.path().join("report.json");
    let envs = [
        ("MountainCar-v0", "interop/mountaincar-random-v0"),
        ("Pendulum-v1", "interop/pendulum-random-v0"),
    ];
    let mut args: Vec<std::ffi::OsString> = vec![
        "create".into(),
        root.path().into(),
        "3".into(),
        "7".into(),
        report_path.clone().into(),
    ];
    args.extend(envs.iter().map(|(e, d)| format!("{e}={d}").into()));
    if !run_tool(test, &os(&args), &[]) {
        return;
    }
    let reports: Value =
        serde_json::from_str(&std::fs::read_to_string(&report_path).unwrap()).unwrap();
    let mut loaded = Vec::new();
    for ((env_id, dataset_id), report) in envs.iter().zip(reports.as_array().unwrap()) {
        let dir = PathBuf::from(report["path"].as_str().unwrap());
        let ds = minari::load(&dir).unwrap();
        assert_eq!(ds.env_id, *env_id);
        assert_eq!(ds.info.dataset_id, *dataset_id);
        assert_eq!(ds.info.algorithm_name.as_deref(), Some("random"));
        assert_eq!(ds.info.author.as_deref(), Some("minari_interop.py"));
        assert_eq!(
            ds.episodes.len() as u64,
            report["total_episodes"].as_u64().unwrap()
        );
        assert_eq!(
            ds.total_steps() as u64,
            report["total_steps"].as_u64().unwrap()
        );
        let env = bco_envs::make(env_id).unwrap();
        ds.check_env(env.as_ref()).unwrap();
        let d = ds.obs_dim();
        for (e, r) in ds
            .episodes
            .iter()
            .zip(report["episodes"].as_array().unwrap())
        {
            assert_eq!(e.len() as u64, r["steps"].as_u64().unwrap());
            assert_eq!(e.episode_return(), r["return"].as_f64().unwrap());
            assert_eq!(e.seed, r["seed"].as_u64());
            assert!(e.seed.is_some());
            assert_eq!(
                e.observation(0, d),
                floats(&r["first_observation"]).as_slice()
            );
            assert_eq!(
                e.observation(e.len(), d),
                floats(&r["last_observation"]).as_slice()
            );
            match e.actions.as_ref().unwrap() {
                Actions::Discrete(a) => {
                    assert_eq!(a[0] as u64, r["first_action"][0].as_u64().unwrap())
                }
                Actions::Continuous { values, dim } => {
                    assert_eq!(&values[..*dim], floats(&r["first_action"]).as_slice())
                }
            }
            assert_eq!(e.terminations.last().copied(), r["terminated"].as_bool());
            assert_eq!(e.truncations.last().copied(), r["truncated"].as_bool());
        }
        loaded.push(ds);
    }
    // And back: what Rust writes of them, Python reads as the same data.
    let again = root.path().join("again");
    let args = minari_check_args(&again, &loaded);
    run_tool(test, &os(&args), &[]);
}

#[test]
fn numpy_reads_the_stable_baselines_arrays_rust_writes() {
    let dir = tmp();
    let mut args: Vec<std::ffi::OsString> = vec!["npz-check".into()];
    for (i, ds) in [mountain_car(true), pendulum(true), pendulum(false)]
        .iter()
        .enumerate()
    {
        let path = dir.path().join(format!("expert-{i}.npz"));
        npz::save(ds, &path).unwrap();
        let d = ds.obs_dim();
        let mut obs = Vec::new();
        let mut actions: Vec<Value> = Vec::new();
        let mut rewards = Vec::new();
        let mut starts = Vec::new();
        for e in &ds.episodes {
            obs.extend_from_slice(&e.observations[..e.len() * d]);
            rewards.extend_from_slice(&e.rewards);
            starts.extend((0..e.len()).map(|k| k == 0));
            match &e.actions {
                Some(Actions::Discrete(a)) => actions.extend(a.iter().map(|&x| json!(x))),
                Some(Actions::Continuous { values, .. }) => {
                    actions.extend(values.iter().map(|&x| json!(f64::from(x))))
                }
                None => {}
            }
        }
        let expected = json!({
            "env_id": ds.env_id,
            "rows": rewards.len(),
            "obs_dim": d,
            "act_dim": ds.action_space.flat_dim(),
            "discrete": ds.action_space.is_discrete(),
            "obs": f32s(&obs),
            "actions": if ds.is_labeled() { json!(actions) } else { Value::Null },
            "rewards": rewards,
            "episode_starts": starts,
            "episode_returns": ds.returns(),
        });
        let expected_path = dir.path().join(format!("expected-{i}.json"));
        std::fs::write(&expected_path, expected.to_string()).unwrap();
        args.push(path.into());
        args.push(expected_path.into());
    }
    run_tool(
        "numpy_reads_the_stable_baselines_arrays_rust_writes",
        &os(&args),
        &[],
    );
}

#[test]
fn rust_reads_stable_baselines_npz_made_by_numpy() {
    let dir = tmp();
    let report_path = dir.path().join("report.json");
    let args: Vec<std::ffi::OsString> = vec![
        "npz-create".into(),
        dir.path().into(),
        "2".into(),
        "11".into(),
        report_path.clone().into(),
        "MountainCar-v0".into(),
        "Pendulum-v1".into(),
    ];
    if !run_tool(
        "rust_reads_stable_baselines_npz_made_by_numpy",
        &os(&args),
        &[],
    ) {
        return;
    }
    let reports: Value =
        serde_json::from_str(&std::fs::read_to_string(&report_path).unwrap()).unwrap();
    for report in reports.as_array().unwrap() {
        let env_id = report["env_id"].as_str().unwrap();
        let ds = npz::load(Path::new(report["path"].as_str().unwrap()), env_id).unwrap();
        assert_eq!(report["dtypes"]["obs"], "float32");
        assert_eq!(report["dtypes"]["episode_starts"], "bool");
        let d = ds.obs_dim();
        let episodes = report["episodes"].as_array().unwrap();
        assert_eq!(ds.episodes.len(), episodes.len());
        for (e, r) in ds.episodes.iter().zip(episodes) {
            assert_eq!(e.len() as u64 + 1, r["rows"].as_u64().unwrap());
            assert_eq!(
                e.observation(0, d),
                floats(&r["first_observation"]).as_slice()
            );
            assert_eq!(
                e.observation(e.len(), d),
                floats(&r["last_observation"]).as_slice()
            );
            assert_eq!(
                e.episode_return(),
                r["return_without_last_row"].as_f64().unwrap()
            );
            assert_eq!(e.truncations.last(), Some(&true));
            assert!(e.terminations.iter().all(|&x| !x));
            match e.actions.as_ref().unwrap() {
                Actions::Discrete(a) => {
                    assert_eq!(a[0] as u64, r["first_action"][0].as_u64().unwrap())
                }
                Actions::Continuous { values, dim } => {
                    assert_eq!(&values[..*dim], floats(&r["first_action"]).as_slice())
                }
            }
        }
    }
}

/// Datasets Minari's `DataCollector` records of Gymnasium's own MuJoCo envs (float64
/// observations; Reacher-v5 and InvertedPendulum-v5, which bco has no env of) load with their
/// float64 observations exactly, cast to float32 for learners, and save back as float64 with
/// the source's env spec: Minari reads them as Gymnasium's env gives them, and
/// `recover_environment()` makes the env.
#[test]
fn float64_datasets_minari_collects_of_mujoco_envs_load_and_save_back() {
    let test = "float64_datasets_minari_collects_of_mujoco_envs_load_and_save_back";
    let root = tmp();
    let report_path = root.path().join("report.json");
    let envs = [
        ("Reacher-v5", "interop/reacher-random-v0"),
        ("InvertedPendulum-v5", "interop/invertedpendulum-random-v0"),
    ];
    let mut args: Vec<std::ffi::OsString> = vec![
        "create".into(),
        root.path().into(),
        "2".into(),
        "5".into(),
        report_path.clone().into(),
    ];
    args.extend(envs.iter().map(|(e, d)| format!("{e}={d}").into()));
    if !run_tool(test, &os(&args), &[]) {
        return;
    }
    let reports: Value =
        serde_json::from_str(&std::fs::read_to_string(&report_path).unwrap()).unwrap();
    let again = root.path().join("again");
    let mut check: Vec<std::ffi::OsString> = vec!["check".into()];
    for (k, ((env_id, dataset_id), report)) in
        envs.iter().zip(reports.as_array().unwrap()).enumerate()
    {
        let dir = PathBuf::from(report["path"].as_str().unwrap());
        let stored = minari::read(&dir).unwrap();
        assert_eq!(stored.observation_dtype(), ObservationDtype::Float64);
        let ds = &stored.dataset;
        assert_eq!(ds.env_id, *env_id);
        assert_eq!(ds.info.dataset_id, *dataset_id);
        assert_eq!(
            ds.total_steps() as u64,
            report["total_steps"].as_u64().unwrap()
        );
        // What learners take is the same dataset, cast: `load` agrees with `read`.
        assert_eq!(&minari::load(&dir).unwrap(), ds);
        let d = ds.obs_dim();
        let all = stored.float64_observations.as_ref().unwrap();
        for ((e, obs), r) in ds
            .episodes
            .iter()
            .zip(all)
            .zip(report["episodes"].as_array().unwrap())
        {
            let float64s = |v: &Value| -> Vec<f64> {
                v.as_array()
                    .unwrap()
                    .iter()
                    .map(|x| x.as_f64().unwrap())
                    .collect()
            };
            assert_eq!(e.len() as u64, r["steps"].as_u64().unwrap());
            assert_eq!(e.episode_return(), r["return"].as_f64().unwrap());
            assert_eq!(obs[..d], float64s(&r["first_observation"])[..]);
            assert_eq!(obs[obs.len() - d..], float64s(&r["last_observation"])[..]);
            let cast: Vec<f32> = obs.iter().map(|&x| x as f32).collect();
            assert_eq!(e.observations, cast);
            assert!(e.actions.is_some());
        }
        // Saved back under a new id: float64, every value as read.
        let mut out = stored.clone();
        out.dataset.info.dataset_id = format!("interop/{}-copy-v0", k);
        let to = again.join(&out.dataset.info.dataset_id);
        minari::save(&out, &to).unwrap();
        assert_eq!(minari::read(&to).unwrap(), out);
        let mut expected = expected_json(&out.dataset);
        for (e, obs) in expected["episodes"]
            .as_array_mut()
            .unwrap()
            .iter_mut()
            .zip(all)
        {
            e["observations"] = json!(obs);
        }
        let path = again.join(format!("expected-{k}.json"));
        std::fs::write(&path, expected.to_string()).unwrap();
        check.push(to.into_os_string());
        check.push(path.into_os_string());
    }
    run_tool(test, &os(&check), &[]);
}

/// A float32 dataset stays float32, and float64 observations too large for float32 are
/// refused by name rather than handed to a learner as infinity.
#[test]
fn stored_datasets_keep_their_dtype_and_refuse_what_float32_cannot_hold() {
    let ds = mountain_car(true);
    let dir = tmp();
    minari::save(&ds, dir.path()).unwrap();
    let stored = minari::read(dir.path()).unwrap();
    assert_eq!(stored.observation_dtype(), ObservationDtype::Float32);
    assert_eq!(stored.dataset, ds);

    let obs: Vec<Vec<f64>> = ds
        .episodes
        .iter()
        .map(|e| {
            e.observations
                .iter()
                .map(|&x| f64::from(x) + 1e-9)
                .collect()
        })
        .collect();
    let stored = StoredDataset::with_float64_observations(ds.clone(), obs.clone()).unwrap();
    minari::save(&stored, dir.path()).unwrap();
    let md = std::fs::read_to_string(dir.path().join("data/metadata.json")).unwrap();
    assert!(md.contains(r#"\"dtype\": \"float64\""#), "{md}");
    let back = minari::read(dir.path()).unwrap();
    assert_eq!(back.float64_observations.as_ref(), Some(&obs));
    assert_eq!(back.dataset, stored.dataset);
    assert_eq!(back.head(1).unwrap().float64_observations.unwrap().len(), 1);

    let mut huge = obs;
    huge[1][3] = 1e300;
    let err = StoredDataset::with_float64_observations(ds, huge)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("episode 1") && err.contains("float32"),
        "{err}"
    );
}
