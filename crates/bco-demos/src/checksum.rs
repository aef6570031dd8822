//! Checksums that let a resume trust the files it reads: a run's commit record lists the
//! SHA-256 of every file the next resume starts from (a [`Manifest`]), and the record itself
//! carries a SHA-256 of its own text (a sealed JSON file, [`seal_json`]).
//!
//! Network files and datasets carry checksums of their own (`bco_nn_sha256`, `bco_sha256`);
//! this is for the rest: optimizer records, replay buffers, a learner's JSON state,
//! `progress.csv`. The manifest is kept in the commit record rather than in each file so that
//! every format stays what its readers expect (burn's records, safetensors, CSV).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::DataError;

/// Lowercase hex of `bytes`.
pub fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// The SHA-256 of `bytes`, in lowercase hex.
pub fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::Digest;
    hex(&sha2::Sha256::digest(bytes))
}

/// The SHA-256 of the file at `path`, in lowercase hex, read in pieces.
pub fn sha256_file(path: &Path) -> std::io::Result<String> {
    use sha2::Digest;
    let mut file = std::fs::File::open(path)?;
    let mut hasher = sha2::Sha256::new();
    std::io::copy(&mut file, &mut hasher)?;
    Ok(hex(&hasher.finalize()))
}

/// The key a sealed JSON object starts with.
pub const SEAL_KEY: &str = "bco_sha256";

/// `json` (the text of a JSON object) with the SHA-256 of that text put first, as
/// `{"bco_sha256":"…",` + the rest: still one JSON object for any reader, and the original
/// text is recovered exactly (no re-serialization, so no float that reads back one ulp off).
pub fn seal_json(json: &str) -> String {
    let digest = sha256_hex(json.as_bytes());
    let rest = json.strip_prefix('{').unwrap_or(json);
    let empty = rest.trim_start().starts_with('}');
    let comma = if empty { "" } else { "," };
    format!("{{\"{SEAL_KEY}\":\"{digest}\"{comma}{rest}")
}

/// The text [`seal_json`] sealed, checked against its digest; a text without a seal (written
/// by hand or by another tool) is returned as it is. The error says what does not match.
pub fn unseal_json(text: &str) -> Result<String, String> {
    let prefix = format!("{{\"{SEAL_KEY}\":\"");
    let Some(after) = text.strip_prefix(&prefix) else {
        return Ok(text.to_string());
    };
    let (digest, rest) = match (after.get(..64), after.get(64..)) {
        (Some(d), Some(r)) if r.starts_with('"') => (d, &r[1..]),
        _ => return Err(format!("its {SEAL_KEY} is not a SHA-256")),
    };
    let original = format!("{{{}", rest.strip_prefix(',').unwrap_or(rest));
    if sha256_hex(original.as_bytes()) != digest {
        return Err(format!(
            "its text does not match its {SEAL_KEY} (the file was changed after it was written)"
        ));
    }
    Ok(original)
}

/// The length and SHA-256 of the first `lines` lines of `bytes` (none if it has fewer): the
/// committed part of a file that only grows by whole lines (a progress file's header and
/// rows, whose fields hold no line breaks).
pub fn lines_digest(bytes: &[u8], lines: usize) -> Option<(usize, String)> {
    let mut end = 0;
    for _ in 0..lines {
        end += bytes.get(end..)?.iter().position(|&b| b == b'\n')? + 1;
    }
    Some((end, sha256_hex(&bytes[..end])))
}

/// The SHA-256 of files, by their path relative to a run directory (`/`-separated).
pub type Manifest = BTreeMap<String, String>;

/// The files under `root/dir`, recursively, as paths relative to `root`, sorted; none if
/// `dir` does not exist.
pub fn files_under(root: &Path, dir: &str) -> Vec<String> {
    fn walk(root: &Path, dir: &Path, out: &mut Vec<String>) {
        let Ok(entries) = std::fs::read_dir(dir) else {
            return;
        };
        for entry in entries.flatten() {
            let path = entry.path();
            if path.is_dir() {
                walk(root, &path, out);
            } else if let Ok(rel) = path.strip_prefix(root) {
                let parts: Vec<String> = rel
                    .components()
                    .map(|c| c.as_os_str().to_string_lossy().into_owned())
                    .collect();
                out.push(parts.join("/"));
            }
        }
    }
    let mut out = Vec::new();
    walk(root, &root.join(dir), &mut out);
    out.sort();
    out
}

/// The manifest of `files` (paths relative to `root`).
pub fn manifest(
    root: &Path,
    files: impl IntoIterator<Item = String>,
) -> Result<Manifest, DataError> {
    files
        .into_iter()
        .map(|rel| {
            let path = root.join(&rel);
            let digest = sha256_file(&path).map_err(|e| DataError::Corrupt {
                path: path.clone(),
                why: format!("cannot read it to record its checksum: {e}"),
            })?;
            Ok((rel, digest))
        })
        .collect()
}

/// Check that every file of `manifest` under `root` is the one that was recorded;
/// `record` names the file that holds the manifest (for the message). The first file that
/// is missing or differs is an error that names it.
pub fn verify(root: &Path, manifest: &Manifest, record: &Path) -> Result<(), DataError> {
    for (rel, digest) in manifest {
        let path: PathBuf = root.join(rel);
        let damaged = |why: String| DataError::Damaged {
            path: path.clone(),
            why: format!(
                "{why}, but {} records it as part of the last commit; the run cannot resume \
                 from it: restore the file from a backup, or delete the run directory (or \
                 choose another --out) to start afresh",
                record.display()
            ),
        };
        match sha256_file(&path) {
            Ok(d) if &d == digest => {}
            Ok(_) => return Err(damaged("its content is not what was written".into())),
            Err(e) => return Err(damaged(format!("it cannot be read ({e})"))),
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sealed_text_unseals_to_itself_and_stays_json() {
        for text in [
            "{\"a\":1.5,\"b\":[1,2]}",
            "{}",
            "{\n  \"x\": \"y\"\n}",
            "{ }",
        ] {
            let sealed = seal_json(text);
            let parsed: serde_json::Value = serde_json::from_str(&sealed).expect("json");
            assert!(parsed.get(SEAL_KEY).is_some(), "{sealed}");
            assert_eq!(unseal_json(&sealed).as_deref(), Ok(text));
        }
        // A text without a seal reads as it is.
        assert_eq!(unseal_json("{\"a\":1}").as_deref(), Ok("{\"a\":1}"));
    }

    /// Every single-byte change of a sealed text is refused, or (a change in the seal's own
    /// key, which makes it an unsealed text) reads back the same value.
    #[test]
    fn every_byte_change_of_a_sealed_text_is_caught_or_harmless() {
        let text = "{\"next_iteration\":3,\"env_steps\":1234,\"x\":0.30000000000000004}";
        let original: serde_json::Value = serde_json::from_str(text).expect("json");
        let sealed = seal_json(text).into_bytes();
        let mut caught = 0;
        for i in 0..sealed.len() {
            for flip in [0x01u8, 0x10, 0x80] {
                let mut bytes = sealed.clone();
                bytes[i] ^= flip;
                let Ok(s) = String::from_utf8(bytes) else {
                    caught += 1;
                    continue;
                };
                match unseal_json(&s) {
                    Err(_) => caught += 1,
                    Ok(back) => {
                        let mut v: serde_json::Value = match serde_json::from_str(&back) {
                            Ok(v) => v,
                            Err(_) => {
                                caught += 1;
                                continue;
                            }
                        };
                        // Only the seal's own key can have changed: a key the reader ignores.
                        if let Some(map) = v.as_object_mut() {
                            map.retain(|k, _| original.get(k).is_some());
                        }
                        assert_eq!(v, original, "byte {i} ^ {flip:#x} read back other values");
                    }
                }
            }
        }
        assert!(caught > 3 * sealed.len() * 8 / 10, "{caught}");
    }

    #[test]
    fn a_changed_or_missing_file_is_named() {
        let dir = tempfile::tempdir().expect("tempdir");
        let root = dir.path();
        std::fs::create_dir_all(root.join("a/b")).expect("mkdir");
        std::fs::write(root.join("a/b/x.bin"), [1u8, 2, 3]).expect("write");
        std::fs::write(root.join("a/y.csv"), "h\n1\n").expect("write");
        let files = files_under(root, "a");
        assert_eq!(files, ["a/b/x.bin", "a/y.csv"]);
        let m = manifest(root, files).expect("manifest");
        let record = root.join("state.json");
        verify(root, &m, &record).expect("unchanged files verify");
        std::fs::write(root.join("a/b/x.bin"), [1u8, 2, 4]).expect("write");
        let e = verify(root, &m, &record).expect_err("changed").to_string();
        assert!(e.contains("x.bin") && e.contains("state.json"), "{e}");
        std::fs::write(root.join("a/b/x.bin"), [1u8, 2, 3]).expect("write");
        std::fs::remove_file(root.join("a/y.csv")).expect("rm");
        let e = verify(root, &m, &record).expect_err("missing").to_string();
        assert!(e.contains("y.csv") && e.contains("cannot be read"), "{e}");
    }
}
