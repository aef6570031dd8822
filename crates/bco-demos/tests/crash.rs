//! Crash consistency of Minari datasets: a save killed at any step leaves the old dataset or the
//! new one, never a broken one, and the next open removes what the killed save left behind.
//!
//! The kills are real: the test binary runs itself as a child (the `crash_child` test, which
//! does nothing unless its environment asks for a job) with `BCO_FAILPOINT=N`, which sends
//! it `SIGKILL` at the `N`-th step of the save (see `bco_demos::failpoint`), for every `N` the
//! save passes; the parent then inspects the folder as the next `bco` process would.

use std::path::{Path, PathBuf};
use std::process::Command;

use bco_demos::{
    DataError, Dataset, DatasetInfo, RandomPolicy, RolloutConfig, collect_episodes, failpoint,
    minari,
};

mod common;

/// What the child does: `save` (the new dataset) or `load`.
const JOB: &str = "BCO_DEMOS_CRASH_JOB";
/// The dataset directory the child works on.
const DIR: &str = "BCO_DEMOS_CRASH_DIR";

fn cartpole(episodes: usize, seed: u64, dataset_id: &str) -> Dataset {
    let spec = bco_envs::spec("CartPole-v1").unwrap();
    let env = spec.make().unwrap();
    let policy = RandomPolicy::new(env.action_space().clone());
    let config = RolloutConfig::new(episodes, seed);
    let episodes = bco_demos::threads::install(Some(1), || {
        collect_episodes(|| spec.make(), &policy, &config, &|_| {})
    })
    .unwrap();
    Dataset {
        env_id: spec.id.to_string(),
        observation_space: env.observation_space().clone(),
        action_space: env.action_space().clone(),
        episodes,
        info: DatasetInfo {
            dataset_id: dataset_id.to_string(),
            algorithm_name: Some("random".into()),
            author: None,
            description: None,
        },
    }
}

/// The dataset that is there before the save.
fn old() -> Dataset {
    cartpole(5, 1, "cartpole/old-v0")
}

/// The dataset the killed save writes: more episodes than the old one, so that the old
/// metadata with the new file, or the new metadata with the old file, cannot pass for either.
fn new() -> Dataset {
    cartpole(7, 2, "cartpole/new-v0")
}

/// Not a test of its own: the child process of the crash tests.
#[test]
fn crash_child() {
    let Ok(job) = std::env::var(JOB) else {
        return;
    };
    let dir = PathBuf::from(std::env::var_os(DIR).unwrap());
    match job.as_str() {
        "save" => minari::save(&new(), &dir).unwrap(),
        "load" => drop(minari::load(&dir)),
        other => panic!("unknown job {other}"),
    }
}

/// A child's run: the kill points it passed, and whether the last one killed it.
struct Run {
    points: Vec<String>,
    killed: bool,
}

/// Run `job` on `dir` in a child killed at its `kill_at`-th kill point (0: none).
fn child(job: &str, dir: &Path, kill_at: usize) -> Run {
    let mut cmd = Command::new(std::env::current_exe().unwrap());
    cmd.args([
        "--exact",
        "crash_child",
        "--nocapture",
        "--test-threads",
        "1",
    ])
    .env(JOB, job)
    .env(DIR, dir)
    .env(failpoint::ENV, kill_at.to_string());
    common::no_inherited_files(&mut cmd);
    let out = cmd.output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    let points: Vec<String> = stderr
        .lines()
        .filter_map(|l| l.strip_prefix("bco failpoint "))
        .map(|l| l.split_once(": ").unwrap().1.to_string())
        .collect();
    #[cfg(unix)]
    let killed = {
        use std::os::unix::process::ExitStatusExt;
        out.status.signal() == Some(9)
    };
    #[cfg(not(unix))]
    let killed = !out.status.success();
    assert!(
        killed || out.status.success(),
        "{job} child failed ({}):\n{stderr}",
        out.status
    );
    assert_eq!(killed, kill_at > 0 && kill_at <= points.len(), "{stderr}");
    Run { points, killed }
}

/// Every name in `dir` and in `dir/data`, sorted (`data/NAME` for the latter).
fn listing(dir: &Path) -> Vec<String> {
    let mut names = Vec::new();
    for e in std::fs::read_dir(dir).unwrap() {
        let name = e.unwrap().file_name().to_string_lossy().into_owned();
        if name == "data" {
            for f in std::fs::read_dir(dir.join("data")).unwrap() {
                names.push(format!("data/{}", f.unwrap().file_name().to_string_lossy()));
            }
        }
        names.push(name);
    }
    names.sort();
    names
}

const CLEAN: [&str; 3] = ["data", "data/main_data.hdf5", "data/metadata.json"];

/// Copy a dataset directory (two levels of plain files and folders).
fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &to.join(e.file_name()));
        } else {
            std::fs::copy(e.path(), to.join(e.file_name())).unwrap();
        }
    }
}

/// What a load of `dir` finds, as the dataset's name (`None`: no dataset), after checking that
/// it is exactly one of the two and that the load left the folder clean.
fn found(dir: &Path, old: &Dataset, new: &Dataset, context: &str) -> Option<&'static str> {
    let which = match minari::load(dir) {
        Ok(d) if d == *old => Some("old"),
        Ok(d) if d == *new => Some("new"),
        Ok(d) => panic!(
            "{context}: the load found neither dataset: {}",
            d.info.dataset_id
        ),
        Err(DataError::NotFound { .. }) => None,
        Err(e) => panic!("{context}: the load failed: {e}"),
    };
    let names = listing(dir);
    let want: &[&str] = if which.is_some() { &CLEAN } else { &[] };
    assert_eq!(names, want, "{context}: the load left this behind");
    which
}

/// Kill a save of `new()` into a directory holding `before` at each of its steps in turn, and
/// also the first load after it at each step of its repair; every load after that finds the
/// old or the new dataset in full (the new one exactly once the save has renamed it into place),
/// and leaves nothing else behind.
fn kill_a_save_at_every_step(before: Option<&Dataset>) {
    let new = new();
    let old = before.cloned().unwrap_or_else(old);
    let fresh = || {
        let dir = tempfile::tempdir().unwrap();
        if let Some(before) = before {
            minari::save(before, dir.path()).unwrap();
        }
        dir
    };
    let whole = {
        let dir = fresh();
        child("save", dir.path(), 0).points
    };
    assert!(
        whole.len() >= if before.is_some() { 6 } else { 4 },
        "too few kill points: {whole:?}"
    );
    let committed = whole
        .iter()
        .position(|p| p.contains("new data in place"))
        .expect("a kill point once the new data is in place");
    let before_name = before.map(|_| "old");
    let mut repairs = 0;
    for n in 1..=whole.len() {
        let point = &whole[n - 1];
        let dir = fresh();
        let run = child("save", dir.path(), n);
        assert!(
            run.killed,
            "kill point {n} was not reached: {:?}",
            run.points
        );
        assert_eq!(
            run.points.last(),
            Some(point),
            "kill points differ from run to run"
        );
        let want = if n > committed {
            Some("new")
        } else {
            before_name
        };

        // The next load repairs what the kill left: killed at each step of that repair too,
        // the load after it still finds the same.
        let scratch = tempfile::tempdir().unwrap();
        let listed = scratch.path().join("listed");
        copy_dir(dir.path(), &listed);
        let repair = child("load", &listed, 0).points;
        for m in 1..=repair.len() {
            let copy = scratch.path().join(format!("killed-{m}"));
            copy_dir(dir.path(), &copy);
            assert!(child("load", &copy, m).killed);
            let context = format!(
                "save killed after `{point}`, its repair after `{}`",
                repair[m - 1]
            );
            assert_eq!(found(&copy, &old, &new, &context), want, "{context}");
            repairs += 1;
        }
        let context = format!("save killed after `{point}`");
        assert_eq!(found(dir.path(), &old, &new, &context), want, "{context}");
        // And a save over what is left works.
        minari::save(&old, dir.path()).unwrap();
        assert_eq!(found(dir.path(), &old, &new, &context), Some("old"));
    }
    eprintln!(
        "{} kill points in the save, {repairs} in the repairs after them: {whole:?}",
        whole.len()
    );
}

#[test]
fn a_save_over_a_dataset_killed_at_any_step_leaves_the_old_or_the_new_one() {
    kill_a_save_at_every_step(Some(&old()));
}

#[test]
fn a_first_save_killed_at_any_step_leaves_no_dataset_or_the_new_one() {
    kill_a_save_at_every_step(None);
}

/// What a killed save leaves, by hand: bco's temporaries of this version (`.data.*.tmp`
/// folders) and of the one before (`.main_data.hdf5.*.tmp`, `.metadata.json.*.tmp` in `data`).
fn litter(dir: &Path) {
    let aside = dir.join(".data.k3Jx9a.tmp");
    std::fs::create_dir_all(&aside).unwrap();
    std::fs::write(aside.join("main_data.hdf5"), vec![0u8; 4096]).unwrap();
    std::fs::write(dir.join(".data.half.tmp"), b"a file, not a folder").unwrap();
    std::fs::write(dir.join("data/.main_data.hdf5.Ab12Cd.tmp"), vec![1u8; 4096]).unwrap();
    std::fs::write(dir.join("data/.metadata.json.Ef34Gh.tmp"), b"{").unwrap();
}

#[test]
fn stale_temporaries_do_not_survive_the_next_save_or_load() {
    let (old, new) = (old(), new());
    let dir = tempfile::tempdir().unwrap();
    minari::save(&old, dir.path()).unwrap();
    // Not bco's: left alone.
    std::fs::write(dir.path().join("notes.txt"), b"mine").unwrap();
    std::fs::write(dir.path().join(".hidden.tmp"), b"mine too").unwrap();
    let mut clean: Vec<String> = [".hidden.tmp", "notes.txt"]
        .iter()
        .chain(&CLEAN)
        .map(|s| s.to_string())
        .collect();
    clean.sort();

    litter(dir.path());
    minari::save(&new, dir.path()).unwrap();
    assert_eq!(listing(dir.path()), clean, "after a save");
    assert_eq!(minari::load(dir.path()).unwrap(), new);

    litter(dir.path());
    assert_eq!(minari::load(dir.path()).unwrap(), new);
    assert_eq!(listing(dir.path()), clean, "after a load");

    // Loading the `data` folder itself cleans its dataset directory alike.
    litter(dir.path());
    assert_eq!(minari::load(&dir.path().join("data")).unwrap(), new);
    assert_eq!(listing(dir.path()), clean, "after a load of data/");
}

#[test]
fn loads_beside_saves_find_the_old_or_the_new_dataset() {
    let (old, new) = (old(), new());
    let dir = tempfile::tempdir().unwrap();
    minari::save(&old, dir.path()).unwrap();
    let done = std::sync::atomic::AtomicBool::new(false);
    let mut loads = 0;
    std::thread::scope(|s| {
        s.spawn(|| {
            for i in 0..40 {
                minari::save(if i % 2 == 0 { &new } else { &old }, dir.path()).unwrap();
            }
            done.store(true, std::sync::atomic::Ordering::SeqCst);
        });
        while !done.load(std::sync::atomic::Ordering::SeqCst) {
            let got = minari::load(dir.path()).unwrap();
            assert!(got == old || got == new, "{}", got.info.dataset_id);
            loads += 1;
        }
    });
    assert!(loads > 0);
    assert_eq!(listing(dir.path()), CLEAN);
}
