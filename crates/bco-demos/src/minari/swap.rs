//! Replacing a dataset directory's `data` folder in one atomic step, and repairing what a
//! killed replacement left.
//!
//! A dataset is two files, and no rename replaces two files at once; so a save writes a whole
//! new `data` folder aside and swaps folders. In a dataset directory `DIR`:
//!
//! - `DIR/data` (`D`): the dataset; a save only ever makes it by renaming a complete folder;
//! - `DIR/.data.<random>.tmp` (`T`): a new `data` folder being written;
//! - `DIR/.data.old` (`O`): the replaced `data` folder, between the two renames of a save and
//!   until it is removed.
//!
//! # A save ([`replace`])
//!
//! Under an exclusive lock on `DIR` (an `flock` on the directory itself, which a killed
//! process drops with its descriptors):
//!
//! 1. [`repair`] (below), so that `O` and every `T` are gone and `D` is the current dataset or
//!    absent;
//! 2. create `T`, write `T/main_data.hdf5` and `T/metadata.json`, `fsync` both and `T`;
//! 3. if `D` exists, rename `D` to `O`; `fsync(DIR)`;
//! 4. rename `T` to `D`; `fsync(DIR)`: the new dataset is in place;
//! 5. remove `O`, file by file, then the folder.
//!
//! # Every point a kill can fall
//!
//! - In 1: see [`repair`]'s own argument; each of its steps is a rename or a removal of garbage.
//! - In 2: `D` (the old dataset, or none) is untouched; `T` is garbage.
//! - Between 3 and 4: `D` is absent, `O` is the old dataset, complete (it is the old `D`
//!   renamed), and `T` is the new one. The repair renames `O` back to `D`: the old dataset.
//! - In or after 5: `D` is the new dataset; `O` is garbage, possibly half removed.
//!
//! So the state on disk is always one of: `D` alone; `D` with `O` (garbage: the swap
//! finished); `O` without `D` (`O` is the dataset: the swap stopped between its renames); none
//! (no dataset); each with any number of garbage `T`s. `O` is only ever created from a complete
//! `D` (step 3), only while no `O` exists (step 1 made sure), and only removed once a `D` exists
//! again (step 5, or the repair). So whenever `D` is absent, `O` is complete.
//!
//! # A load ([`open`])
//!
//! Under a shared lock (so no save runs meanwhile), a load reads `D`. Where the folder is not
//! clean (an `O`, a `T`, or the previous version's temporaries `data/.main_data.hdf5.*.tmp` and
//! `data/.metadata.json.*.tmp`), it first takes the exclusive lock and [`repair`]s. The repair
//! is best-effort: in a folder it cannot write, the load reads `O` where `D` is absent and
//! leaves the rest.
//!
//! Locking is best-effort too: where the file system refuses `flock` (some network file
//! systems), saves and loads go on unlocked, safe against kills but not against a concurrent
//! save.

use std::fs::File;
use std::io;
use std::path::{Path, PathBuf};

use super::{DATA_DIR, MAIN_FILE, METADATA_FILE};
use crate::{DataError, failpoint};

/// The replaced `data` folder between the two renames of a save.
pub const OLD_DIR: &str = ".data.old";
/// A new `data` folder being written is `DIR/{TEMP_PREFIX}<random>{TEMP_SUFFIX}`.
const TEMP_PREFIX: &str = ".data.";
const TEMP_SUFFIX: &str = ".tmp";

/// A lock on a dataset directory, released when dropped (no file where locking failed).
pub struct Lock {
    _file: Option<File>,
}

fn lock(root: &Path, exclusive: bool) -> Lock {
    let Ok(file) = File::open(root) else {
        return Lock { _file: None };
    };
    let locked = if exclusive {
        file.lock()
    } else {
        file.lock_shared()
    };
    Lock {
        _file: locked.ok().map(|()| file),
    }
}

/// The entry at `path` exists (a link counts, whatever it points to).
fn exists(path: &Path) -> bool {
    path.symlink_metadata().is_ok()
}

/// `dir` holds both files of a dataset.
fn complete(dir: &Path) -> bool {
    dir.join(METADATA_FILE).is_file() && dir.join(MAIN_FILE).is_file()
}

/// A name of one of this module's temporary folders.
fn is_temp(name: &str) -> bool {
    name.len() > TEMP_PREFIX.len() + TEMP_SUFFIX.len()
        && name.starts_with(TEMP_PREFIX)
        && name.ends_with(TEMP_SUFFIX)
}

/// A name of the temporary files the previous version of `save` wrote inside `data`
/// (`atomic::write_with`'s `.<file>.<random>.tmp`).
fn is_legacy_temp(name: &str) -> bool {
    [MAIN_FILE, METADATA_FILE].iter().any(|file| {
        name.strip_prefix('.')
            .and_then(|n| n.strip_prefix(file))
            .and_then(|n| n.strip_prefix('.'))
            .is_some_and(|n| n.len() > TEMP_SUFFIX.len() && n.ends_with(TEMP_SUFFIX))
    })
}

/// The entries of `dir` whose names pass `keep` (none where `dir` cannot be read).
fn entries(dir: &Path, keep: fn(&str) -> bool) -> Vec<PathBuf> {
    let Ok(read) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    read.filter_map(Result::ok)
        .filter(|e| e.file_name().to_str().is_some_and(keep))
        .map(|e| e.path())
        .collect()
}

/// Anything [`repair`] would change.
fn needs_repair(root: &Path) -> bool {
    exists(&root.join(OLD_DIR))
        || !entries(root, is_temp).is_empty()
        || !entries(&root.join(DATA_DIR), is_legacy_temp).is_empty()
}

/// `fsync` a directory, so that the renames in it are on disk.
fn sync_dir(dir: &Path) -> io::Result<()> {
    #[cfg(unix)]
    {
        File::open(dir)?.sync_all()
    }
    #[cfg(not(unix))]
    {
        let _ = dir;
        Ok(())
    }
}

/// Remove `path` (a file, a link, or a folder: its entries one by one, then itself), with a
/// kill point after each removal.
fn remove(path: &Path, what: &str) -> io::Result<()> {
    let meta = match path.symlink_metadata() {
        Ok(m) => m,
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(e),
    };
    if meta.is_dir() {
        for entry in std::fs::read_dir(path)? {
            let entry = entry?;
            if entry.file_type()?.is_dir() {
                std::fs::remove_dir_all(entry.path())?;
            } else {
                std::fs::remove_file(entry.path())?;
            }
            failpoint::hit(&format!("{what}: a file removed"));
        }
        std::fs::remove_dir(path)?;
    } else {
        std::fs::remove_file(path)?;
    }
    failpoint::hit(&format!("{what}: removed"));
    Ok(())
}

/// Bring `root` back to a clean state: `D` the dataset (or absent), no `O`, no temporaries.
/// Run under the exclusive lock.
///
/// Killed at any point, it leaves a state of the module documentation's list, with the same
/// dataset: it renames `O` to `D` only where `D` is absent (`O` is then the dataset, and the
/// rename is atomic), removes `O` only where `D` exists (`O` is then garbage), and otherwise
/// only removes garbage (`T`s, old temporaries), which is garbage still when half removed.
fn repair(root: &Path) -> io::Result<()> {
    let data = root.join(DATA_DIR);
    let old = root.join(OLD_DIR);
    let mut changed = false;
    if exists(&old) {
        if exists(&data) {
            remove(&old, "minari repair: finished swap's .data.old")?;
            changed = true;
        } else if complete(&old) {
            std::fs::rename(&old, &data)?;
            sync_dir(root)?;
            failpoint::hit("minari repair: .data.old restored as data");
        }
    }
    for temp in entries(root, is_temp) {
        remove(&temp, "minari repair: stale .data.*.tmp")?;
        changed = true;
    }
    for temp in entries(&data, is_legacy_temp) {
        remove(&temp, "minari repair: stale data/.*.tmp")?;
        changed = true;
    }
    if changed {
        sync_dir(root)?;
    }
    Ok(())
}

/// Lock the dataset directory `root` for reading, repairing it first where it needs it, and
/// say which folder holds its dataset: `root/data`, or `root/.data.old` where a killed save
/// left the dataset there and `root` cannot be written. Hold the lock while reading.
pub fn open(root: &Path) -> (Lock, PathBuf) {
    let mut guard = lock(root, false);
    if needs_repair(root) {
        drop(guard);
        guard = lock(root, true);
        // Best-effort: what cannot be repaired is read as it is.
        let _ = repair(root);
    }
    let data = root.join(DATA_DIR);
    let old = root.join(OLD_DIR);
    let dir = if !exists(&data) && complete(&old) {
        old
    } else {
        data
    };
    (guard, dir)
}

fn write_error(path: &Path, why: impl ToString) -> DataError {
    DataError::Write {
        path: path.to_path_buf(),
        why: why.to_string(),
    }
}

/// Replace the dataset in `root` by what `write` puts in the (new, empty) folder it is given,
/// in one atomic step: see the module documentation. `write` writes and `fsync`s each file;
/// where it fails, the old dataset stays and the temporary folder is removed.
pub fn replace(
    root: &Path,
    write: impl FnOnce(&Path) -> Result<(), DataError>,
) -> Result<(), DataError> {
    std::fs::create_dir_all(root).map_err(|e| write_error(root, e))?;
    let _guard = lock(root, true);
    repair(root)
        .map_err(|e| write_error(root, format!("cannot clean up after an earlier save: {e}")))?;
    let temp = new_temp_dir(root)?;
    failpoint::hit("minari save: temporary folder created");
    if let Err(e) = write(&temp).and_then(|()| sync_dir(&temp).map_err(|e| write_error(&temp, e))) {
        let _ = remove(&temp, "minari save: failed temporary");
        return Err(e);
    }

    let data = root.join(DATA_DIR);
    let old = root.join(OLD_DIR);
    let had_old = exists(&data);
    if had_old {
        if let Err(e) = std::fs::rename(&data, &old) {
            let _ = remove(&temp, "minari save: failed temporary");
            return Err(write_error(&data, format!("cannot move aside: {e}")));
        }
        sync_dir(root).map_err(|e| write_error(root, e))?;
        failpoint::hit("minari save: old data moved to .data.old");
    }
    if let Err(e) = std::fs::rename(&temp, &data) {
        // Put the old dataset back, as the next repair would.
        if had_old {
            let _ = std::fs::rename(&old, &data);
        }
        let _ = remove(&temp, "minari save: failed temporary");
        let _ = sync_dir(root);
        return Err(write_error(&data, format!("cannot rename into place: {e}")));
    }
    sync_dir(root).map_err(|e| write_error(root, e))?;
    failpoint::hit("minari save: new data in place");
    if had_old {
        // The new dataset is saved: what fails here, the next open removes.
        let _ = remove(&old, "minari save: .data.old").and_then(|()| sync_dir(root));
    }
    Ok(())
}

/// Create `root/.data.<random>.tmp`, with the permissions of a plain `mkdir`.
fn new_temp_dir(root: &Path) -> Result<PathBuf, DataError> {
    let mut builder = tempfile::Builder::new();
    builder.prefix(TEMP_PREFIX).suffix(TEMP_SUFFIX);
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        builder.permissions(std::fs::Permissions::from_mode(0o777));
    }
    let dir = builder
        .tempdir_in(root)
        .map_err(|e| write_error(root, e))?
        .keep();
    Ok(dir)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn temporary_names() {
        assert!(is_temp(".data.Ab3xYz.tmp"));
        assert!(!is_temp(".data.old"));
        assert!(!is_temp(".data.tmp"));
        assert!(!is_temp("data"));
        assert!(!is_temp(".hidden.tmp"));
        assert!(is_legacy_temp(".main_data.hdf5.Ab12Cd.tmp"));
        assert!(is_legacy_temp(".metadata.json.x.tmp"));
        assert!(!is_legacy_temp("main_data.hdf5"));
        assert!(!is_legacy_temp(".main_data.hdf5.tmp"));
        assert!(!is_legacy_temp(".other.json.x.tmp"));
    }
}
