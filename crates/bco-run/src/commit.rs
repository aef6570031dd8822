//! The commit record of a run directory (`state.json`), a learner's and an expert's alike:
//! what a resume starts from, written last, so that a run killed at any instant resumes from
//! its last commit. It is sealed with its own SHA-256 and holds the SHA-256 of every file a
//! resume reads and of `progress.csv`'s committed lines, all checked before anything is read.
//! Both sit in the checkpoint folder as `checkpoints/state.json`: a learner's beside the nets of
//! its last committed iteration (`checkpoints/iteration-K/`), an expert's inside the folder it
//! swaps in whole.

use std::path::Path;

use bco_demos::checksum::{self, Manifest};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::{Error, progress, run_error};

/// A commit record: the trainer's `state`, beside its checks.
#[derive(Debug, Serialize, Deserialize)]
pub struct CommitRecord<T> {
    #[serde(flatten)]
    pub state: T,
    /// The SHA-256 of every file the next step starts from, by path relative to the folder
    /// [`read`] is given; a record without it is read unchecked.
    #[serde(default, skip_serializing_if = "Manifest::is_empty")]
    pub files: Manifest,
    /// `progress.csv` as of the commit (a record without it: the caller's own rule).
    #[serde(
        default,
        rename = "progress_sha256",
        skip_serializing_if = "Option::is_none"
    )]
    pub progress: Option<Committed>,
    /// The TensorBoard event file as of the commit (a record without it: none was written;
    /// see [`crate::tensorboard`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tensorboard: Option<crate::tensorboard::EventsCommitted>,
}

/// `progress.csv`'s committed lines (header and rows) and their SHA-256.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Committed(usize, String);

impl Committed {
    /// The file's committed lines now ([`progress::committed_lines`]); `None` without a file.
    pub fn of(progress_path: &Path) -> Option<Committed> {
        progress::committed_lines(progress_path).map(|(lines, d)| Committed(lines, d))
    }

    /// The committed lines of a `progress.csv` just written as `bytes`.
    pub fn of_written(bytes: &[u8]) -> Committed {
        let (lines, digest) = progress::lines_of(bytes);
        Committed(lines, digest)
    }

    /// Cut `progress.csv` back to these lines ([`progress::keep_committed`]).
    pub fn keep(&self, progress_path: &Path, record: &Path) -> Result<(), Error> {
        progress::keep_committed(progress_path, self.0, &self.1, record)
    }
}

/// Write the record to `path`, sealed, atomically: the commit point.
pub fn write<T: Serialize>(path: &Path, record: &CommitRecord<T>) -> Result<(), Error> {
    let text = serde_json::to_string_pretty(record).map_err(|e| run_error(path, e))?;
    bco_demos::atomic::write_bytes(path, checksum::seal_json(&text).as_bytes())?;
    Ok(())
}

/// The record at `path`, its seal checked and then every file it lists, relative to `root`;
/// `None` if there is no file. `what` names it in an error ("resume state").
pub fn read<T: DeserializeOwned>(
    path: &Path,
    root: &Path,
    what: &str,
) -> Result<Option<CommitRecord<T>>, Error> {
    let Ok(text) = std::fs::read_to_string(path) else {
        return Ok(None);
    };
    let corrupt = |why: String| {
        run_error(
            path,
            format!(
                "corrupt {what}: {why}; delete the run directory (or choose another --out) to start afresh"
            ),
        )
    };
    let text = checksum::unseal_json(&text).map_err(corrupt)?;
    let record: CommitRecord<T> =
        serde_json::from_str(&text).map_err(|e| corrupt(e.to_string()))?;
    checksum::verify(root, &record.files, path)?;
    Ok(Some(record))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, PartialEq, Serialize, Deserialize)]
    struct Steps {
        next: usize,
    }

    /// A record reads back as written; a changed byte of it or of a file it lists is refused,
    /// naming the file.
    #[test]
    fn a_record_reads_back_and_refuses_damage() {
        let dir = tempfile::tempdir().expect("tempdir");
        let root = dir.path();
        std::fs::write(root.join("net.bin"), b"weights").expect("write");
        std::fs::write(root.join("progress.csv"), b"a,b\n1,2\n").expect("write");
        let path = root.join("state.json");
        let record = CommitRecord {
            state: Steps { next: 3 },
            files: checksum::manifest(root, ["net.bin".to_string()]).expect("manifest"),
            progress: Committed::of(&root.join("progress.csv")),
            tensorboard: None,
        };
        write(&path, &record).expect("write");
        let back: CommitRecord<Steps> = read(&path, root, "resume state")
            .expect("read")
            .expect("a record");
        assert_eq!(back.state, Steps { next: 3 });
        assert_eq!(back.files, record.files);
        assert!(matches!(back.progress, Some(Committed(2, _))));
        assert!(
            read::<Steps>(&root.join("none.json"), root, "x")
                .expect("no file")
                .is_none()
        );

        std::fs::write(root.join("net.bin"), b"weighTs").expect("write");
        let e = read::<Steps>(&path, root, "resume state").expect_err("a damaged file");
        assert!(e.to_string().contains("net.bin"), "{e}");

        let text = std::fs::read_to_string(&path).expect("read");
        std::fs::write(&path, text.replace("\"next\": 3", "\"next\": 4")).expect("write");
        let e = read::<Steps>(&path, root, "resume state").expect_err("a changed record");
        assert!(e.to_string().contains("corrupt resume state"), "{e}");
    }
}
