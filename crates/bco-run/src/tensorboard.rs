//! TensorBoard's event files: every run directory's `tb/events.out.tfevents.*`, written as the
//! run's rows are, and cut back with them on a resume.
//!
//! A file is a sequence of TFRecords (length, masked CRC32C of the length, an `Event`
//! protobuf, masked CRC32C of it), the format TensorFlow's `tf.summary` and PyTorch's
//! `SummaryWriter` write and `tensorboard` reads. The framing's checksum is the `crc32c`
//! crate's; the messages are the fields of TensorFlow's `event.proto` and `summary.proto`
//! that scalars need, declared for `prost` (no `protoc` at build time; TensorBoard skips the
//! fields a writer leaves out).
//!
//! Crash safety is the run directory's: the commit record keeps the file's name and committed
//! length ([`EventsCommitted`]), and a resume cuts the file back to it, so the events of rows
//! done again after a kill are written once. A record without it (a run begun with TensorBoard
//! off) starts a new file from the committed rows.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use prost::Message;
use serde::{Deserialize, Serialize};

use crate::{Error, run_error};

/// The folder of a run directory's event files.
pub const TB_DIR: &str = "tb";

/// A config's `tensorboard` key when it has none: on.
pub fn on_by_default() -> bool {
    true
}

/// Whether a config's `tensorboard` key is its default, and so left out of `config.toml`
/// (which then reads as it did before the key existed).
pub fn is_default(on: &bool) -> bool {
    *on
}

/// `tensorboard`'s `Event`: a wall time, a step, and a file version or a summary.
#[derive(Clone, PartialEq, prost::Message)]
struct Event {
    #[prost(double, tag = "1")]
    wall_time: f64,
    #[prost(int64, tag = "2")]
    step: i64,
    #[prost(oneof = "What", tags = "3, 5")]
    what: Option<What>,
}

#[derive(Clone, PartialEq, prost::Oneof)]
enum What {
    /// The first event of every file: "brain.Event:2".
    #[prost(string, tag = "3")]
    FileVersion(String),
    #[prost(message, tag = "5")]
    Summary(Summary),
}

#[derive(Clone, PartialEq, prost::Message)]
struct Summary {
    #[prost(message, repeated, tag = "1")]
    value: Vec<SummaryValue>,
}

/// One tagged value of a summary: a float32 scalar (`simple_value`), or a plugin's data in
/// its metadata (the HParams plugin's).
#[derive(Clone, PartialEq, prost::Message)]
struct SummaryValue {
    #[prost(string, tag = "1")]
    tag: String,
    #[prost(float, optional, tag = "2")]
    simple_value: Option<f32>,
    #[prost(message, optional, tag = "9")]
    metadata: Option<SummaryMetadata>,
}

#[derive(Clone, PartialEq, prost::Message)]
struct SummaryMetadata {
    #[prost(message, optional, tag = "1")]
    plugin_data: Option<PluginData>,
}

#[derive(Clone, PartialEq, prost::Message)]
struct PluginData {
    #[prost(string, tag = "1")]
    plugin_name: String,
    #[prost(bytes = "vec", tag = "2")]
    content: Vec<u8>,
}

/// The HParams plugin's `HParamsPluginData` (tensorboard/plugins/hparams/plugin_data.proto),
/// its `SessionStartInfo` alone: from those the plugin makes its table of runs by their values.
#[derive(Clone, PartialEq, prost::Message)]
struct HParamsPluginData {
    #[prost(int32, tag = "1")]
    version: i32,
    #[prost(message, optional, tag = "3")]
    session_start_info: Option<SessionStartInfo>,
}

#[derive(Clone, PartialEq, prost::Message)]
struct SessionStartInfo {
    #[prost(btree_map = "string, message", tag = "1")]
    hparams: BTreeMap<String, ProtoValue>,
    #[prost(string, tag = "4")]
    group_name: String,
    #[prost(double, tag = "5")]
    start_time_secs: f64,
}

/// `google.protobuf.Value`: a number, a string or a bool.
#[derive(Clone, PartialEq, prost::Message)]
struct ProtoValue {
    #[prost(oneof = "Kind", tags = "2, 3, 4")]
    kind: Option<Kind>,
}

#[derive(Clone, PartialEq, prost::Oneof)]
enum Kind {
    #[prost(double, tag = "2")]
    Number(f64),
    #[prost(string, tag = "3")]
    Text(String),
    #[prost(bool, tag = "4")]
    Bool(bool),
}

/// A hyperparameter's value, as the HParams plugin takes it.
#[derive(Clone, Debug, PartialEq)]
pub enum HParam {
    Number(f64),
    Text(String),
    Bool(bool),
}

/// The name of the file in `tb/` that holds a run's hyperparameters (beside its event file,
/// so that TensorBoard reads both as one run: the plugin finds the run's scalars as its
/// metrics).
pub const HPARAMS_FILE: &str = "events.out.tfevents.hparams";

/// Write `run/tb/`'s hyperparameters file (atomically): the HParams plugin's `SessionStartInfo`
/// with `hparams` by name, in `group` (the runs the plugin averages: one setting's seeds).
pub fn write_hparams(run: &Path, group: &str, hparams: &[(String, HParam)]) -> Result<(), Error> {
    let dir = run.join(TB_DIR);
    std::fs::create_dir_all(&dir).map_err(|e| run_error(&dir, e))?;
    let start = SessionStartInfo {
        hparams: hparams
            .iter()
            .map(|(name, v)| {
                let kind = match v {
                    HParam::Number(x) => Kind::Number(*x),
                    HParam::Text(t) => Kind::Text(t.clone()),
                    HParam::Bool(b) => Kind::Bool(*b),
                };
                (name.clone(), ProtoValue { kind: Some(kind) })
            })
            .collect(),
        group_name: group.to_string(),
        start_time_secs: now(),
    };
    let content = HParamsPluginData {
        version: 0,
        session_start_info: Some(start),
    }
    .encode_to_vec();
    let mut bytes = frame(&file_version(now()).encode_to_vec());
    let summary = Event {
        wall_time: now(),
        step: 0,
        what: Some(What::Summary(Summary {
            value: vec![SummaryValue {
                tag: "_hparams_/session_start_info".into(),
                simple_value: None,
                metadata: Some(SummaryMetadata {
                    plugin_data: Some(PluginData {
                        plugin_name: "hparams".into(),
                        content,
                    }),
                }),
            }],
        })),
    };
    bytes.extend(frame(&summary.encode_to_vec()));
    bco_demos::atomic::write_bytes(&dir.join(HPARAMS_FILE), &bytes)?;
    Ok(())
}

fn file_version(wall_time: f64) -> Event {
    Event {
        wall_time,
        step: 0,
        what: Some(What::FileVersion("brain.Event:2".into())),
    }
}

/// The frame of one record: its length and data, each followed by its masked CRC32C.
fn frame(data: &[u8]) -> Vec<u8> {
    let len = (data.len() as u64).to_le_bytes();
    let mut out = Vec::with_capacity(data.len() + 16);
    out.extend_from_slice(&len);
    out.extend_from_slice(&masked_crc(&len).to_le_bytes());
    out.extend_from_slice(data);
    out.extend_from_slice(&masked_crc(data).to_le_bytes());
    out
}

/// TFRecord's masked CRC32C: rotated right by 15 bits, plus a constant.
fn masked_crc(bytes: &[u8]) -> u32 {
    let crc = crc32c::crc32c(bytes);
    crc.rotate_right(15).wrapping_add(0xa282_ead8)
}

fn now() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// What a commit record keeps of the event file: its name in `tb/`, its committed length,
/// and how many epochs of each net's fits its curves hold (their steps go on from there).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EventsCommitted {
    pub file: String,
    pub bytes: u64,
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub epochs: BTreeMap<String, u64>,
}

/// One row's values for TensorBoard, by tag, at `step` (the x axis).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Scalars {
    pub step: u64,
    pub values: Vec<(String, f64)>,
}

impl Scalars {
    pub fn at(step: u64) -> Self {
        Self {
            step,
            values: Vec::new(),
        }
    }

    /// Add `value` under `tag` (nothing for `None` or a value that is not finite, as
    /// `progress.csv`'s empty cell).
    pub fn add(&mut self, tag: &str, value: impl Into<Option<f64>>) -> &mut Self {
        if let Some(v) = value.into().filter(|v| v.is_finite()) {
            self.values.push((tag.to_string(), v));
        }
        self
    }
}

/// A row type's TensorBoard scalars (a learner's iteration, an expert's log interval).
pub trait ToScalars {
    fn scalars(&self) -> Scalars;
}

/// The name in tags of a fitted net (`what`: "policy", "inverse dynamics model").
fn fit_name(what: &str) -> String {
    match what {
        "inverse dynamics model" => "inverse_model".into(),
        other => other.replace(' ', "_"),
    }
}

/// One scalar of an event file as TensorBoard reads it: step, tag, float32 value.
pub type ScalarEvent = (i64, String, f32);

/// The records of an event file's `bytes` (from `path`), each checked against its checksums.
fn records(path: &Path, bytes: &[u8]) -> Result<Vec<Event>, Error> {
    let damaged = |at: usize, why: &str| {
        run_error(
            path,
            format!(
                "is damaged ({why} at byte {at}); delete it to write its curves again from \
                 progress.csv (a fit's epoch curves are not there), or turn TensorBoard off \
                 with --no-tensorboard"
            ),
        )
    };
    let mut events = Vec::new();
    let mut at = 0;
    while at < bytes.len() {
        let head = bytes
            .get(at..at + 12)
            .ok_or_else(|| damaged(at, "a cut record"))?;
        let (len_bytes, crc) = head.split_at(8);
        if u32::from_le_bytes(crc.try_into().unwrap_or_default()) != masked_crc(len_bytes) {
            return Err(damaged(at, "a length that fails its checksum"));
        }
        let len = u64::from_le_bytes(len_bytes.try_into().unwrap_or_default()) as usize;
        let data = bytes
            .get(at + 12..at + 12 + len)
            .ok_or_else(|| damaged(at, "a cut record"))?;
        let crc = bytes
            .get(at + 12 + len..at + 16 + len)
            .ok_or_else(|| damaged(at, "a cut record"))?;
        if u32::from_le_bytes(crc.try_into().unwrap_or_default()) != masked_crc(data) {
            return Err(damaged(at, "a record that fails its checksum"));
        }
        events.push(Event::decode(data).map_err(|e| damaged(at, &e.to_string()))?);
        at += 16 + len;
    }
    Ok(events)
}

/// Every scalar of the event file at `path`, in the order written (its records checked).
pub fn read_scalars(path: &Path) -> Result<Vec<ScalarEvent>, Error> {
    let bytes = std::fs::read(path).map_err(|e| run_error(path, e))?;
    let mut out = Vec::new();
    for event in records(path, &bytes)? {
        if let Some(What::Summary(summary)) = event.what {
            for v in summary.value {
                if let Some(x) = v.simple_value {
                    out.push((event.step, v.tag, x));
                }
            }
        }
    }
    Ok(out)
}

/// A run's event file, open for appending; `None` inside when TensorBoard is off.
#[derive(Debug)]
pub struct Events {
    open: Option<OpenFile>,
}

#[derive(Debug)]
struct OpenFile {
    path: PathBuf,
    file: File,
    bytes: u64,
    epochs: BTreeMap<String, u64>,
}

impl Events {
    /// No events (TensorBoard off).
    pub fn off() -> Self {
        Self { open: None }
    }

    /// A new event file in `run/tb/`, in place of any the folder held (a run starting afresh
    /// writes its curves anew; a sweep's hyperparameters file stays).
    pub fn create(run: &Path) -> Result<Self, Error> {
        let dir = run.join(TB_DIR);
        if let Ok(entries) = std::fs::read_dir(&dir) {
            for entry in entries.flatten() {
                let name = entry.file_name().to_string_lossy().into_owned();
                if name.starts_with("events.out.tfevents.") && name != HPARAMS_FILE {
                    let path = entry.path();
                    std::fs::remove_file(&path).map_err(|e| run_error(&path, e))?;
                }
            }
        }
        std::fs::create_dir_all(&dir).map_err(|e| run_error(&dir, e))?;
        let wall = now();
        let path = dir.join(format!("events.out.tfevents.{}.bco", wall as u64));
        let file = File::create(&path).map_err(|e| run_error(&path, e))?;
        let mut events = Self {
            open: Some(OpenFile {
                path,
                file,
                bytes: 0,
                epochs: BTreeMap::new(),
            }),
        };
        events.write(&file_version(wall))?;
        Ok(events)
    }

    /// The event file of a resumed run, cut back to what `committed` says (its events after
    /// that belong to rows done again now). `None`, or a file that is gone or shorter: a new
    /// file, drawn from the committed rows (`rows`, asked for only then).
    pub fn resume<R: ToScalars>(
        run: &Path,
        committed: Option<&EventsCommitted>,
        rows: impl FnOnce() -> Result<Vec<R>, Error>,
    ) -> Result<Self, Error> {
        let dir = run.join(TB_DIR);
        if let Some(c) = committed {
            let path = dir.join(&c.file);
            let whole = !c.file.contains('/') && !c.file.contains('\\');
            let len = std::fs::metadata(&path).map(|m| m.len()).ok();
            if whole && len.is_some_and(|len| len >= c.bytes) {
                let mut bytes = std::fs::read(&path).map_err(|e| run_error(&path, e))?;
                bytes.truncate(c.bytes as usize);
                records(&path, &bytes)?;
                let mut file = std::fs::OpenOptions::new()
                    .write(true)
                    .open(&path)
                    .map_err(|e| run_error(&path, e))?;
                file.set_len(c.bytes).map_err(|e| run_error(&path, e))?;
                use std::io::Seek;
                file.seek(std::io::SeekFrom::End(0))
                    .map_err(|e| run_error(&path, e))?;
                return Ok(Self {
                    open: Some(OpenFile {
                        path,
                        file,
                        bytes: c.bytes,
                        epochs: c.epochs.clone(),
                    }),
                });
            }
        }
        // No file the record names: the curves start again from the committed rows, in place
        // of any file there (written since, or by `bco report --tensorboard`: the same rows).
        Self::of_rows(run, &rows()?)
    }

    /// An event file of `rows` alone, in place of any in `run/tb/` (a resume whose record
    /// names none, or a run directory written before bco wrote them, drawn from its
    /// `progress.csv`; see [`Events::path`]).
    pub fn of_rows<R: ToScalars>(run: &Path, rows: &[R]) -> Result<Self, Error> {
        let mut events = Self::create(run)?;
        for row in rows {
            events.row(row)?;
        }
        Ok(events)
    }

    fn write(&mut self, event: &Event) -> Result<(), Error> {
        let Some(open) = &mut self.open else {
            return Ok(());
        };
        let bytes = frame(&event.encode_to_vec());
        open.file
            .write_all(&bytes)
            .map_err(|e| run_error(&open.path, e))?;
        open.bytes += bytes.len() as u64;
        Ok(())
    }

    /// One event of `s`'s values, as float32 (TensorBoard's `simple_value`).
    fn scalars(&mut self, s: Scalars) -> Result<(), Error> {
        if s.values.is_empty() {
            return Ok(());
        }
        let value = s
            .values
            .into_iter()
            .map(|(tag, v)| SummaryValue {
                tag,
                simple_value: Some(v as f32),
                metadata: None,
            })
            .collect();
        self.write(&Event {
            wall_time: now(),
            step: s.step as i64,
            what: Some(What::Summary(Summary { value })),
        })
    }

    /// A row's scalars.
    pub fn row(&mut self, row: &impl ToScalars) -> Result<(), Error> {
        self.scalars(row.scalars())
    }

    /// A fit's epoch: its training loss and, with a validation split, its validation loss, at
    /// the net's epoch count over the run (each fit's curve goes on from the one before).
    pub fn epoch(
        &mut self,
        what: &str,
        train_loss: f64,
        val_loss: Option<f64>,
    ) -> Result<(), Error> {
        let Some(open) = &mut self.open else {
            return Ok(());
        };
        let name = fit_name(what);
        let count = open.epochs.entry(name.clone()).or_default();
        *count += 1;
        let mut s = Scalars::at(*count);
        s.add(&format!("fit/{name}/train_loss"), train_loss);
        s.add(&format!("fit/{name}/val_loss"), val_loss);
        self.scalars(s)
    }

    /// Flush the file to disk and say what a commit record keeps of it (`None`: off).
    pub fn commit(&mut self) -> Result<Option<EventsCommitted>, Error> {
        let Some(open) = &mut self.open else {
            return Ok(None);
        };
        open.file
            .sync_data()
            .map_err(|e| run_error(&open.path, e))?;
        let file = open
            .path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        Ok(Some(EventsCommitted {
            file,
            bytes: open.bytes,
            epochs: open.epochs.clone(),
        }))
    }

    /// The event file's path (`None`: off).
    pub fn path(&self) -> Option<&Path> {
        self.open.as_ref().map(|o| o.path.as_path())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// CRC-32C's check value, and a record framed as TensorFlow frames it: the masked CRC of
    /// the 8 length bytes, then of the data.
    #[test]
    fn a_record_is_framed_with_masked_crc32c() {
        assert_eq!(crc32c::crc32c(b"123456789"), 0xe306_9283);
        let framed = frame(b"abc");
        assert_eq!(framed.len(), 8 + 4 + 3 + 4);
        assert_eq!(&framed[..8], &3u64.to_le_bytes());
        let crc = u32::from_le_bytes(framed[8..12].try_into().unwrap());
        assert_eq!(crc, masked_crc(&3u64.to_le_bytes()));
        assert_eq!(&framed[12..15], b"abc");
        let unmasked = crc32c::crc32c(b"abc");
        let tail = u32::from_le_bytes(framed[15..].try_into().unwrap());
        assert_eq!(tail.wrapping_sub(0xa282_ead8).rotate_left(15), unmasked);
    }

    /// A resume cuts the file back to its committed length and goes on after it; a record
    /// naming a file that is gone starts a new one and asks for the committed rows.
    #[test]
    fn a_resume_cuts_the_file_back_to_its_commit() {
        let dir = tempfile::tempdir().expect("tempdir");
        let mut events = Events::create(dir.path()).expect("create");
        let mut s = Scalars::at(10);
        s.add("eval/normalized_reward", 0.5);
        struct Row(Scalars);
        impl ToScalars for Row {
            fn scalars(&self) -> Scalars {
                self.0.clone()
            }
        }
        events.row(&Row(s.clone())).expect("row");
        events.epoch("policy", 1.0, Some(2.0)).expect("epoch");
        let committed = events.commit().expect("commit").expect("on");
        assert_eq!(committed.epochs.get("policy"), Some(&1));
        events.row(&Row(s.clone())).expect("an uncommitted row");
        let path = events.path().expect("on").to_path_buf();
        drop(events);
        assert!(std::fs::metadata(&path).expect("file").len() > committed.bytes);

        let asked = std::cell::Cell::new(false);
        let rows = || {
            asked.set(true);
            Ok(vec![Row(s.clone())])
        };
        let mut resumed = Events::resume(dir.path(), Some(&committed), rows).expect("resume");
        assert!(
            !asked.get(),
            "the committed file goes on: no rows drawn again"
        );
        assert_eq!(
            std::fs::metadata(&path).expect("file").len(),
            committed.bytes
        );
        resumed.epoch("policy", 1.0, None).expect("epoch");
        let again = resumed.commit().expect("commit").expect("on");
        assert_eq!(again.epochs.get("policy"), Some(&2), "the curve goes on");

        let scalars = read_scalars(&path).expect("read back");
        assert_eq!(
            scalars,
            vec![
                (10, "eval/normalized_reward".to_string(), 0.5),
                (1, "fit/policy/train_loss".to_string(), 1.0),
                (1, "fit/policy/val_loss".to_string(), 2.0),
                (2, "fit/policy/train_loss".to_string(), 1.0),
            ]
        );
        let mut bytes = std::fs::read(&path).expect("read");
        bytes[40] ^= 0x5a;
        std::fs::write(&path, &bytes).expect("write");
        let err = Events::resume(dir.path(), Some(&again), || Ok(Vec::<Row>::new()))
            .expect_err("damage is refused");
        assert!(err.to_string().contains("is damaged"), "{err}");
        assert!(err.to_string().contains("delete it"), "{err}");

        std::fs::remove_file(&path).expect("remove");
        let mut fresh =
            Events::resume(dir.path(), Some(&again), || Ok(vec![Row(s.clone())])).expect("resume");
        fresh.commit().expect("commit");
        let new = fresh.path().expect("on");
        assert_eq!(
            read_scalars(new).expect("a new file"),
            vec![(10, "eval/normalized_reward".to_string(), 0.5)],
            "the committed rows drawn again, alone"
        );
    }
}
