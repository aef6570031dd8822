//! Atomic file writes: write beside the target, then rename, so that an interrupted write
//! never leaves a half-written file where a good one was.

use std::io::Write;
use std::path::{Path, PathBuf};

use crate::DataError;

fn write_error(path: &Path, e: impl std::fmt::Display) -> DataError {
    DataError::Write {
        path: path.to_path_buf(),
        why: e.to_string(),
    }
}

/// Run `write` on a temporary path in `path`'s folder, then rename it onto `path`.
/// The temporary file is removed if `write` fails.
pub fn write_with<T>(
    path: &Path,
    write: impl FnOnce(&Path) -> Result<T, DataError>,
) -> Result<T, DataError> {
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    std::fs::create_dir_all(&dir).map_err(|e| write_error(&dir, e))?;
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = tempfile::Builder::new()
        .prefix(&format!(".{name}."))
        .suffix(".tmp")
        .tempfile_in(&dir)
        .map_err(|e| write_error(&dir, e))?
        .into_temp_path();
    let out = write(&tmp)?;
    crate::failpoint::hit(&format!("atomic write: {name} written aside"));
    // tempfile creates 0600 files; a dataset or checkpoint is as readable as any other file.
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&tmp, std::fs::Permissions::from_mode(0o644))
            .map_err(|e| write_error(&tmp, e))?;
    }
    tmp.persist(path).map_err(|e| write_error(path, e))?;
    crate::failpoint::hit(&format!("atomic write: {name} renamed into place"));
    Ok(out)
}

/// Write `bytes` to `path` atomically.
pub fn write_bytes(path: &Path, bytes: &[u8]) -> Result<(), DataError> {
    write_with(path, |tmp| {
        let mut f = std::fs::File::create(tmp).map_err(|e| write_error(tmp, e))?;
        f.write_all(bytes).map_err(|e| write_error(tmp, e))?;
        f.sync_all().map_err(|e| write_error(tmp, e))
    })
}
