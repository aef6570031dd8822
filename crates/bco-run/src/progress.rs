//! `progress.csv`, every run's (a learner's iteration or an expert's log interval a row): the
//! record type's fixed columns, then the trainer's own metrics by name, as Stable-Baselines3's
//! `logger.record` adds keys to its CSV. A metric a row lacks is an empty cell; a metric first
//! reported after the header was written grows the header (the file is written again whole).
//!
//! Rows are appended; the commit record of a run (`state.json`) keeps the file's committed
//! lines by count and SHA-256 ([`committed_lines`]), and a resume cuts the file back to them
//! ([`keep_committed`]), so rows appended after the last commit are done again.

use std::collections::BTreeMap;
use std::io::{BufRead, Write};
use std::path::Path;

use bco_demos::checksum;
use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::{Error, run_error};

/// A trainer's own measurements of one row, by name (Value-DICE's objective, SAC's entropy
/// coefficient, a discriminator's accuracy).
pub type Metrics = BTreeMap<String, f64>;

/// The type of a `progress.csv` row: its fixed columns are its serde fields but `metrics`,
/// whose entries are the columns after them.
pub trait Record: Serialize + DeserializeOwned + Default + Clone {
    fn metrics(&self) -> &Metrics;
    fn metrics_mut(&mut self) -> &mut Metrics;
}

/// The row's fixed columns (names and cells), as serde writes them.
fn fixed<R: Record>(row: &R) -> Result<(csv::StringRecord, csv::StringRecord), csv::Error> {
    let mut fixed = row.clone();
    fixed.metrics_mut().clear();
    let mut writer = csv::Writer::from_writer(Vec::new());
    writer.serialize(&fixed)?;
    let bytes = writer.into_inner().map_err(|e| e.into_error())?;
    let mut reader = csv::Reader::from_reader(&bytes[..]);
    let names = reader.headers()?.clone();
    let cells = reader.records().next().transpose()?.unwrap_or_default();
    Ok((names, cells))
}

/// The fixed columns of `R`, in order.
pub fn fixed_columns<R: Record>() -> Result<csv::StringRecord, csv::Error> {
    Ok(fixed(&R::default())?.0)
}

/// `row`'s cells in the order of `header`: a fixed column from its fields, any other from its
/// metrics (empty where it has none of that name).
fn cells<R: Record>(row: &R, header: &csv::StringRecord) -> Result<Vec<String>, csv::Error> {
    let (names, values) = fixed(row)?;
    let metrics: Vec<Option<f64>> = header
        .iter()
        .map(|name| row.metrics().get(name).copied())
        .collect();
    // Metric values formatted as the csv crate formats an `Option<f64>` field.
    let mut writer = csv::WriterBuilder::new()
        .has_headers(false)
        .from_writer(Vec::new());
    writer.serialize(&metrics)?;
    let bytes = writer.into_inner().map_err(|e| e.into_error())?;
    let formatted = csv::ReaderBuilder::new()
        .has_headers(false)
        .from_reader(&bytes[..])
        .records()
        .next()
        .transpose()?
        .unwrap_or_default();
    Ok(header
        .iter()
        .enumerate()
        .map(|(k, name)| match names.iter().position(|n| n == name) {
            Some(i) => values.get(i).unwrap_or("").to_string(),
            None => formatted.get(k).unwrap_or("").to_string(),
        })
        .collect())
}

/// The header of a file of `rows`: the fixed columns, then every metric any row has, sorted.
fn header_of<R: Record>(rows: &[R]) -> Result<csv::StringRecord, csv::Error> {
    let mut header = fixed_columns::<R>()?;
    let names: std::collections::BTreeSet<&String> =
        rows.iter().flat_map(|r| r.metrics().keys()).collect();
    header.extend(names);
    Ok(header)
}

/// `rows` as a whole file.
fn file_bytes<R: Record>(rows: &[R]) -> Result<Vec<u8>, csv::Error> {
    let header = header_of(rows)?;
    let mut writer = csv::Writer::from_writer(Vec::new());
    writer.write_record(&header)?;
    for row in rows {
        writer.write_record(cells(row, &header)?)?;
    }
    Ok(writer.into_inner().map_err(|e| e.into_error())?)
}

/// Write `progress.csv` whole (atomically): the fixed columns, then every metric any row has;
/// returns what was written.
pub fn write<R: Record>(path: &Path, rows: &[R]) -> Result<Vec<u8>, Error> {
    let bytes = file_bytes(rows).map_err(|e| run_error(path, e))?;
    bco_demos::atomic::write_bytes(path, &bytes)?;
    Ok(bytes)
}

/// Append `row` to `progress.csv` in its header's columns (a new file: the header first). A
/// metric the header lacks grows it: the file is written again whole, the rows read back by
/// column name.
pub fn append<R: Record>(path: &Path, row: &R) -> Result<(), Error> {
    // The header line alone: a row is appended without reading the rows before it.
    let mut first = String::new();
    if let Ok(file) = std::fs::File::open(path) {
        std::io::BufReader::new(file)
            .read_line(&mut first)
            .map_err(|e| run_error(path, e))?;
    }
    let header = match first.is_empty() {
        true => None,
        false => Some(
            csv::Reader::from_reader(first.as_bytes())
                .headers()
                .map_err(|e| corrupt(path, &e))?
                .clone(),
        ),
    };
    let Some(header) = header else {
        return write(path, std::slice::from_ref(row)).map(drop);
    };
    if row
        .metrics()
        .keys()
        .any(|name| !header.iter().any(|h| h == name))
    {
        let mut rows: Vec<R> = read(path)?;
        rows.push(row.clone());
        return write(path, &rows).map(drop);
    }
    let mut writer = csv::WriterBuilder::new()
        .has_headers(false)
        .from_writer(Vec::new());
    writer
        .write_record(cells(row, &header).map_err(|e| run_error(path, e))?)
        .map_err(|e| run_error(path, e))?;
    let line = writer.into_inner().map_err(|e| run_error(path, e))?;
    let mut file = std::fs::OpenOptions::new()
        .append(true)
        .open(path)
        .map_err(|e| run_error(path, e))?;
    file.write_all(&line).map_err(|e| run_error(path, e))?;
    file.sync_all().map_err(|e| run_error(path, e))?;
    bco_demos::failpoint::hit("progress: a row appended");
    Ok(())
}

fn corrupt(path: &Path, e: &dyn std::fmt::Display) -> Error {
    run_error(path, format!("corrupt progress file: {e}"))
}

/// Read `progress.csv`: the fixed columns by name (one the file lacks takes its default), the
/// others as metrics (an empty cell: not measured in that row).
pub fn read<R: Record>(path: &Path) -> Result<Vec<R>, Error> {
    let mut reader = csv::Reader::from_path(path).map_err(|e| run_error(path, e))?;
    let headers = reader.headers().map_err(|e| corrupt(path, &e))?.clone();
    let fixed = fixed_columns::<R>().map_err(|e| corrupt(path, &e))?;
    let mut rows = Vec::new();
    for row in reader.records() {
        let row = row.map_err(|e| corrupt(path, &e))?;
        let mut record: R = row
            .deserialize(Some(&headers))
            .map_err(|e| corrupt(path, &e))?;
        for (name, cell) in headers.iter().zip(row.iter()) {
            if cell.is_empty() || fixed.iter().any(|f| f == name) {
                continue;
            }
            let value = cell
                .parse()
                .map_err(|_| corrupt(path, &format!("{name} = {cell:?} is not a number")))?;
            record.metrics_mut().insert(name.to_string(), value);
        }
        rows.push(record);
    }
    Ok(rows)
}

/// The lines of `progress.csv` now (header and rows) and their SHA-256: what a commit record
/// keeps. `None` for a missing file.
pub fn committed_lines(path: &Path) -> Option<(usize, String)> {
    Some(lines_of(&std::fs::read(path).ok()?))
}

/// The lines of a `progress.csv` whose bytes are `bytes` (what [`write`] returned) and their
/// SHA-256.
pub fn lines_of(bytes: &[u8]) -> (usize, String) {
    let lines = bytes.iter().filter(|&&b| b == b'\n').count();
    let end = bytes.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
    (lines, checksum::sha256_hex(&bytes[..end]))
}

/// Keep the first `lines` lines of `progress.csv`, those `record` (a commit record) holds the
/// SHA-256 of: rows appended after the commit are cut, to be done again. Lines that differ
/// from the recorded ones are an error naming both files.
pub fn keep_committed(path: &Path, lines: usize, digest: &str, record: &Path) -> Result<(), Error> {
    let bytes = std::fs::read(path).unwrap_or_default();
    match checksum::lines_digest(&bytes, lines) {
        Some((end, d)) if d == digest => {
            if end < bytes.len() {
                bco_demos::atomic::write_bytes(path, &bytes[..end])?;
            }
            Ok(())
        }
        _ => Err(run_error(
            path,
            format!(
                "damaged: its first {lines} lines are not the ones {} records; restore the file from a backup, or delete the run directory (or choose another --out) to start afresh",
                record.display()
            ),
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    #[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
    struct Row {
        step: u64,
        value: Option<f64>,
        seconds: f64,
        #[serde(default, skip_serializing_if = "Metrics::is_empty")]
        metrics: Metrics,
    }

    impl Record for Row {
        fn metrics(&self) -> &Metrics {
            &self.metrics
        }
        fn metrics_mut(&mut self) -> &mut Metrics {
            &mut self.metrics
        }
    }

    fn row(step: u64, metrics: &[(&str, f64)]) -> Row {
        Row {
            step,
            value: (step > 0).then_some(0.5),
            seconds: 0.25,
            metrics: metrics.iter().map(|(k, v)| (k.to_string(), *v)).collect(),
        }
    }

    /// Metrics follow the fixed columns, by name, and read back as written; without metrics
    /// the file is what serde writes of the rows.
    #[test]
    fn rows_with_metrics_read_back_as_written() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("progress.csv");
        let rows = vec![
            row(0, &[("updates", 50.0)]),
            row(1, &[("updates", 50.0), ("objective", -1.0 / 3.0)]),
        ];
        write(&path, &rows).expect("write");
        let text = std::fs::read_to_string(&path).expect("read");
        assert_eq!(
            text,
            "step,value,seconds,objective,updates\n0,,0.25,,50.0\n1,0.5,0.25,-0.3333333333333333,50.0\n"
        );
        assert_eq!(read::<Row>(&path).expect("read"), rows);

        let plain = vec![row(0, &[]), row(1, &[])];
        write(&path, &plain).expect("write");
        let mut serde = csv::Writer::from_writer(Vec::new());
        for r in &plain {
            serde.serialize(r).expect("serialize");
        }
        assert_eq!(
            std::fs::read(&path).expect("read"),
            serde.into_inner().expect("bytes")
        );

        std::fs::write(&path, "step,value,seconds,updates\n0,,0.25,x\n").expect("write");
        let e = read::<Row>(&path).expect_err("a metric that is not a number");
        assert!(e.to_string().contains("corrupt progress file"), "{e}");
    }

    /// Appending row by row gives the file written whole, a metric that appears late growing
    /// the header; a file in other columns goes on in its own.
    #[test]
    fn appended_rows_make_the_file_written_whole() {
        let dir = tempfile::tempdir().expect("tempdir");
        let (appended, whole) = (dir.path().join("a.csv"), dir.path().join("w.csv"));
        let rows = vec![
            row(0, &[]),
            row(1, &[("loss", 2.0)]),
            row(2, &[("loss", 1.5), ("rate", 0.1)]),
            row(3, &[("rate", 0.1)]),
        ];
        for r in &rows {
            append(&appended, r).expect("append");
        }
        write(&whole, &rows).expect("write");
        assert_eq!(
            std::fs::read(&appended).expect("read"),
            std::fs::read(&whole).expect("read")
        );

        let other = dir.path().join("o.csv");
        std::fs::write(&other, "seconds,loss,step,value\n0.25,2.0,1,0.5\n").expect("write");
        append(&other, &row(2, &[("loss", 1.0)])).expect("append");
        assert_eq!(
            std::fs::read_to_string(&other).expect("read"),
            "seconds,loss,step,value\n0.25,2.0,1,0.5\n0.25,1.0,2,0.5\n"
        );
    }

    /// A commit keeps the lines it counted; rows after it are cut, and changed lines refused.
    #[test]
    fn a_resume_keeps_the_committed_lines() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("progress.csv");
        let record = dir.path().join("state.json");
        append(&path, &row(0, &[])).expect("append");
        let (lines, digest) = committed_lines(&path).expect("lines");
        assert_eq!(lines, 2);
        let committed = std::fs::read(&path).expect("read");
        append(&path, &row(1, &[])).expect("append");
        keep_committed(&path, lines, &digest, &record).expect("keep");
        assert_eq!(std::fs::read(&path).expect("read"), committed);

        std::fs::write(&path, "step,value,seconds\n9,,0.25\n").expect("write");
        let e = keep_committed(&path, lines, &digest, &record).expect_err("changed");
        assert!(
            e.to_string().contains("damaged") && e.to_string().contains("state.json"),
            "{e}"
        );
    }
}
