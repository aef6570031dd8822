//! Truncated datasets Minari wrote: `main_data.hdf5` of a dataset without bco's checksum (so
//! libhdf5 parses it however it is damaged), cut at every 16th length and on either side of
//! each structure's start and end, each cut also with the superblock's end-of-file address
//! set to the cut's length (which takes libhdf5 past its check of the file's size, into
//! structures the cut left out). Each load is an error, or exactly the numbers h5py reads of
//! the same bytes; never a crash, other numbers, or numbers where h5py refuses the file. The
//! verdicts are h5py's, recorded with the fixture by `tools/minari_interop.py truncations DIR
//! 0 16`, as `corruption.rs`'s flips are.

mod common;
use common::h5py_digest;
use std::path::Path;

use bco_demos::minari;

const FIXTURE: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/fixtures/minari-truncations"
);

/// Outcomes of one family of cuts.
#[derive(Debug, Default)]
struct Tally {
    errors: usize,
    same: usize,
    other: usize,
    wrong: Vec<String>,
}

#[test]
fn truncated_datasets_minari_wrote_read_as_h5py_reads_them() {
    let start = std::time::Instant::now();
    let fixture = Path::new(FIXTURE);
    let verdicts: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(fixture.join("h5py_truncations.json")).expect("verdicts"),
    )
    .expect("verdicts are JSON");
    let original = std::fs::read(fixture.join("data/main_data.hdf5")).expect("the fixture");
    assert_eq!(
        bco_demos::checksum::sha256_hex(&original),
        verdicts["sha256"].as_str().expect("sha256"),
        "the fixture's verdicts are of its main_data.hdf5"
    );
    let dir = tempfile::tempdir().expect("temporary folder");
    std::fs::create_dir(dir.path().join("data")).expect("data folder");
    std::fs::copy(
        fixture.join("data/metadata.json"),
        dir.path().join("data/metadata.json"),
    )
    .expect("metadata");
    let h5 = dir.path().join("data/main_data.hdf5");
    std::fs::write(&h5, &original).expect("write");
    let intact = verdicts["intact"].as_str().expect("intact");
    assert_eq!(
        h5py_digest(&minari::load(dir.path()).expect("the intact file loads")),
        intact
    );
    let eof_at = verdicts["eof_address"].as_u64().expect("eof_address") as usize;
    assert_eq!(
        u64::from_le_bytes(original[eof_at..eof_at + 8].try_into().expect("8 bytes")),
        original.len() as u64,
        "the superblock's end-of-file address is where the verdicts say"
    );

    let mut tallies = Vec::new();
    for (family, patch) in [("cuts", false), ("patched", true)] {
        let mut tally = Tally::default();
        let cuts = verdicts[family].as_object().expect("a map of cuts");
        assert!(cuts.len() > 2000, "{family}: {} cuts", cuts.len());
        for (length, verdict) in cuts {
            let n: usize = length.parse().expect("a length");
            let mut bytes = original[..n].to_vec();
            if patch {
                bytes[eof_at..eof_at + 8].copy_from_slice(&(n as u64).to_le_bytes());
            }
            std::fs::write(&h5, &bytes).expect("write");
            match (minari::load(dir.path()), verdict.as_str()) {
                (Err(_), _) => tally.errors += 1,
                (Ok(ds), Some(want)) if h5py_digest(&ds) == want => {
                    if want == intact {
                        tally.same += 1;
                    } else {
                        tally.other += 1;
                    }
                }
                (Ok(_), Some(_)) => tally
                    .wrong
                    .push(format!("{family} at {n}: other numbers than h5py's")),
                (Ok(_), None) => tally
                    .wrong
                    .push(format!("{family} at {n}: read where h5py refuses it")),
            }
        }
        eprintln!(
            "{family}: {} errors, {} read as the intact file, {} as h5py reads the cut one, {} \
             wrong",
            tally.errors,
            tally.same,
            tally.other,
            tally.wrong.len()
        );
        tallies.push(tally);
    }
    eprintln!("{:.1} s", start.elapsed().as_secs_f64());
    let wrong: Vec<&String> = tallies.iter().flat_map(|t| &t.wrong).collect();
    assert!(
        wrong.is_empty(),
        "{}",
        wrong
            .iter()
            .map(|s| s.as_str())
            .collect::<Vec<_>>()
            .join("\n")
    );
}
