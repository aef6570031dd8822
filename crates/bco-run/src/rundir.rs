//! The run-directory core that a learner's run and an expert's run both stand on: create a
//! folder for one config or reopen it to resume, refuse a folder that holds another config or
//! that another process is using, and write its files atomically.
//!
//! What a run keeps in the folder, and in which order it commits it, is the caller's
//! (`bco::run`, `bco_rl::run`); the core guarantees that `config.toml` is the config the
//! files were made with and that only one process writes them.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, Weak};

use crate::Error;

/// The config file of every run directory.
pub const CONFIG: &str = "config.toml";
/// The checkpoint folder of every run directory, a learner's or an expert's.
pub const CHECKPOINTS: &str = "checkpoints";
/// The commit record ([`crate::commit`]) in the checkpoint folder: what a resume starts from.
pub const STATE: &str = "state.json";
/// The lock file: held exclusively while a process has the run open.
const LOCK: &str = ".lock";

/// An error about `path`, saying why.
pub fn run_error(path: &Path, why: impl std::fmt::Display) -> Error {
    Error::Run {
        path: path.to_path_buf(),
        why: why.to_string(),
    }
}

/// What the caller decides on reopening a run directory, given the config it holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Reopen {
    /// The same run: resume it.
    Same,
    /// The same run with a budget that may grow (more iterations, more steps): resume it and
    /// record the new config from now on.
    Grown,
}

/// What [`RunCore::open`] found.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Opened {
    /// A new run: `config.toml` was just written.
    Fresh,
    /// An earlier run of the same config, to resume.
    Existing,
}

/// An open run directory, locked against other processes until it is dropped.
#[derive(Debug)]
pub struct RunCore {
    pub path: PathBuf,
    _lock: Arc<File>,
}

/// The run directories this process holds, each by its one locked file: a second handle in
/// the same process shares it (the lock keeps other processes out; within one process the
/// callers' own order rules), and the lock goes when the last handle is dropped.
static HELD: Mutex<BTreeMap<PathBuf, Weak<File>>> = Mutex::new(BTreeMap::new());

impl RunCore {
    /// Open `path` for the run whose resolved config is `config_toml`. A folder without
    /// `config.toml` must be empty (bco's own lock and temporary files aside): the run starts
    /// there. A folder with one is handed to `compare` (its text): [`Reopen`] resumes it, an
    /// error refuses it. `kind` names the run in messages ("run", "expert run").
    pub fn open(
        path: &Path,
        config_toml: &str,
        kind: &str,
        compare: impl FnOnce(&str) -> Result<Reopen, Error>,
    ) -> Result<(Self, Opened), Error> {
        std::fs::create_dir_all(path).map_err(|e| run_error(path, e))?;
        let lock = hold(path)?;
        let core = Self {
            path: path.to_path_buf(),
            _lock: lock,
        };
        // Under the lock, nothing of ours is being written: what a killed process left aside
        // will never be renamed into place.
        remove_temporaries(path);
        let config_path = core.file(CONFIG);
        match std::fs::read_to_string(&config_path) {
            Ok(text) => {
                if compare(&text)? == Reopen::Grown {
                    core.write(CONFIG, config_toml.as_bytes())?;
                }
                Ok((core, Opened::Existing))
            }
            Err(_) => {
                if let Some(foreign) = foreign_entry(path)? {
                    return Err(run_error(
                        path,
                        format!(
                            "exists and is not a bco {kind} directory (no config.toml, but it holds {foreign}); choose another --out"
                        ),
                    ));
                }
                core.write(CONFIG, config_toml.as_bytes())?;
                Ok((core, Opened::Fresh))
            }
        }
    }

    /// The path of `name` inside the run directory.
    pub fn file(&self, name: &str) -> PathBuf {
        self.path.join(name)
    }

    /// Write `bytes` to the run directory's `name` atomically (beside it, then renamed).
    pub fn write(&self, name: &str, bytes: &[u8]) -> Result<(), Error> {
        Ok(bco_demos::atomic::write_bytes(&self.file(name), bytes)?)
    }
}

/// This process's handle on `dir`'s lock: the one it holds already, or a new one.
fn hold(dir: &Path) -> Result<Arc<File>, Error> {
    let key = std::fs::canonicalize(dir).map_err(|e| run_error(dir, e))?;
    let mut held = HELD.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    if let Some(file) = held.get(&key).and_then(Weak::upgrade) {
        return Ok(file);
    }
    let file = Arc::new(lock(dir)?);
    held.retain(|_, f| f.strong_count() > 0);
    held.insert(key, Arc::downgrade(&file));
    Ok(file)
}

/// How long a run waits for its directory's lock before it says another process has it: long
/// enough for [`in_use`]'s probe (`bco sweep status`), which holds the lock for microseconds,
/// never to make a starting run fail.
const LOCK_PATIENCE: std::time::Duration = std::time::Duration::from_millis(250);

/// Take the run directory's lock, or say which process holds it.
fn lock(dir: &Path) -> Result<File, Error> {
    let path = dir.join(LOCK);
    let mut file = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(&path)
        .map_err(|e| run_error(&path, e))?;
    let start = std::time::Instant::now();
    loop {
        match file.try_lock() {
            Ok(()) => break,
            Err(std::fs::TryLockError::WouldBlock) if start.elapsed() < LOCK_PATIENCE => {
                std::thread::sleep(std::time::Duration::from_millis(10));
            }
            Err(std::fs::TryLockError::WouldBlock) => {
                let who = match holder(&path) {
                    Some(pid) => format!("another bco process (pid {pid})"),
                    None => "another process".to_string(),
                };
                return Err(run_error(
                    dir,
                    format!(
                        "is in use by {who}; wait for it to finish (or stop it), or choose another --out"
                    ),
                ));
            }
            Err(std::fs::TryLockError::Error(e)) => return Err(run_error(&path, e)),
        }
    }
    // Who holds it, for the message a second process gets.
    file.set_len(0).map_err(|e| run_error(&path, e))?;
    write!(file, "{}", std::process::id()).map_err(|e| run_error(&path, e))?;
    Ok(file)
}

/// The pid a lock file names, if any.
fn holder(lock_path: &Path) -> Option<String> {
    let text = std::fs::read_to_string(lock_path).ok()?;
    Some(text.trim().to_string()).filter(|pid| !pid.is_empty())
}

/// Whether another process has the run directory `dir` open now, and if so the pid its lock
/// file names ("" where it names none). For `bco sweep status`: nothing is created, and the
/// lock is held only for the probe (a run starting meanwhile waits [`LOCK_PATIENCE`] for it).
/// A directory whose lock cannot be probed (no lock file, a file system without `flock`)
/// counts as not in use.
pub fn in_use(dir: &Path) -> Option<String> {
    let path = dir.join(LOCK);
    let file = std::fs::OpenOptions::new().read(true).open(&path).ok()?;
    match file.try_lock() {
        Err(std::fs::TryLockError::WouldBlock) => Some(holder(&path).unwrap_or_default()),
        // Taken (released when `file` drops) or not lockable here: nobody is running it.
        Ok(()) | Err(std::fs::TryLockError::Error(_)) => None,
    }
}

/// Whether `name` is one of bco's temporary files (`.NAME.*.tmp`, beside what it replaces).
fn is_temporary(name: &str) -> bool {
    name.starts_with('.') && name.ends_with(".tmp") && name.len() > ".tmp".len() + 1
}

/// Remove bco's temporary files from `dir` and the folders below it (a dataset's own aside
/// folders are its reader's to clean, see `bco_demos::minari`).
fn remove_temporaries(dir: &Path) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten() {
        let name = entry.file_name().to_string_lossy().into_owned();
        let Ok(kind) = entry.file_type() else {
            continue;
        };
        if kind.is_dir() {
            remove_temporaries(&entry.path());
        } else if kind.is_file() && is_temporary(&name) {
            let _ = std::fs::remove_file(entry.path());
        }
    }
}

/// The first entry of `dir` that bco did not put there itself (its lock, its temporary
/// files `.NAME.*.tmp`), if any.
fn foreign_entry(dir: &Path) -> Result<Option<String>, Error> {
    let entries = std::fs::read_dir(dir).map_err(|e| run_error(dir, e))?;
    for entry in entries.flatten() {
        let name = entry.file_name().to_string_lossy().into_owned();
        let ours = name == LOCK || is_temporary(&name);
        if !ours {
            return Ok(Some(name));
        }
    }
    Ok(None)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_run_locked_by_another_holder_is_refused_naming_it() {
        let dir = tempfile::tempdir().expect("tempdir");
        let run = dir.path().join("run");
        let (first, opened) =
            RunCore::open(&run, "a = 1\n", "run", |_| Ok(Reopen::Same)).expect("first open");
        assert_eq!(opened, Opened::Fresh);
        // A second handle in this process shares the lock.
        let (second, _) =
            RunCore::open(&run, "a = 1\n", "run", |_| Ok(Reopen::Same)).expect("same process");
        drop((first, second));
        // Another process's lock: a lock taken outside this process's registry (flock locks
        // belong to open files, so this conflicts as another process's would).
        let other = lock(&run).expect("the other holder");
        let err = RunCore::open(&run, "a = 1\n", "run", |_| Ok(Reopen::Same))
            .expect_err("refused while the other holds the lock");
        let text = err.to_string();
        assert!(text.contains("in use by another bco process"), "{text}");
        assert!(text.contains(&std::process::id().to_string()), "{text}");
        assert_eq!(in_use(&run), Some(std::process::id().to_string()));
        drop(other);
        assert_eq!(in_use(&run), None, "no holder: not in use");
        assert_eq!(in_use(&dir.path().join("never-made")), None);
        let (_, opened) =
            RunCore::open(&run, "a = 1\n", "run", |_| Ok(Reopen::Same)).expect("reopen");
        assert_eq!(opened, Opened::Existing);
    }

    #[test]
    fn a_status_probe_never_makes_a_starting_run_fail() {
        let dir = tempfile::tempdir().expect("tempdir");
        let run = dir.path().join("run");
        drop(RunCore::open(&run, "a = 1\n", "run", |_| Ok(Reopen::Same)).expect("make"));
        // A probe holding the lock as a run starts (in_use's hold, stretched to 50 ms): the run
        // waits for it instead of being refused.
        let probe = lock(&run).expect("probe");
        let release = std::thread::spawn(move || {
            std::thread::sleep(std::time::Duration::from_millis(50));
            drop(probe);
        });
        let (_, opened) = RunCore::open(&run, "a = 1\n", "run", |_| Ok(Reopen::Same))
            .expect("the run waits out the probe");
        assert_eq!(opened, Opened::Existing);
        release.join().expect("release");
    }

    #[test]
    fn a_folder_of_only_bcos_temporaries_is_an_empty_run_and_other_files_are_refused() {
        let dir = tempfile::tempdir().expect("tempdir");
        let run = dir.path().join("run");
        std::fs::create_dir_all(&run).expect("mkdir");
        std::fs::write(run.join(".config.toml.abc123.tmp"), "half").expect("write");
        let (core, opened) =
            RunCore::open(&run, "a = 1\n", "run", |_| Ok(Reopen::Same)).expect("open");
        assert_eq!(opened, Opened::Fresh);
        drop(core);
        let other = dir.path().join("other");
        std::fs::create_dir_all(&other).expect("mkdir");
        std::fs::write(other.join("notes.txt"), "mine").expect("write");
        let err = RunCore::open(&other, "a = 1\n", "run", |_| Ok(Reopen::Same))
            .expect_err("a folder of someone else's files");
        assert!(err.to_string().contains("notes.txt"), "{err}");
    }

    #[test]
    fn a_killed_writers_temporaries_are_removed_when_the_run_is_opened() {
        let dir = tempfile::tempdir().expect("tempdir");
        let run = dir.path().join("run");
        drop(RunCore::open(&run, "a = 1\n", "run", |_| Ok(Reopen::Same)).expect("open"));
        let deep = run.join("checkpoints");
        std::fs::create_dir_all(&deep).expect("mkdir");
        std::fs::write(deep.join(".policy.safetensors.x1y2.tmp"), "half").expect("write");
        std::fs::write(run.join(".progress.csv.abc.tmp"), "half").expect("write");
        std::fs::write(run.join("notes.tmp"), "mine").expect("write");
        drop(RunCore::open(&run, "a = 1\n", "run", |_| Ok(Reopen::Same)).expect("reopen"));
        assert!(!deep.join(".policy.safetensors.x1y2.tmp").exists());
        assert!(!run.join(".progress.csv.abc.tmp").exists());
        assert!(run.join("notes.tmp").exists(), "not one of bco's");
    }

    #[test]
    fn a_grown_config_is_recorded_and_a_refusal_keeps_the_old_one() {
        let dir = tempfile::tempdir().expect("tempdir");
        let run = dir.path().join("run");
        drop(RunCore::open(&run, "a = 1\n", "run", |_| Ok(Reopen::Same)).expect("open"));
        drop(
            RunCore::open(&run, "a = 2\n", "run", |old| {
                assert_eq!(old, "a = 1\n");
                Ok(Reopen::Grown)
            })
            .expect("grow"),
        );
        assert_eq!(
            std::fs::read_to_string(run.join(CONFIG)).expect("read"),
            "a = 2\n"
        );
        let refused = RunCore::open(&run, "b = 1\n", "run", |_| {
            Err(run_error(&run, "holds a run with a different config"))
        });
        assert!(refused.is_err());
        assert_eq!(
            std::fs::read_to_string(run.join(CONFIG)).expect("read"),
            "a = 2\n"
        );
    }
}
