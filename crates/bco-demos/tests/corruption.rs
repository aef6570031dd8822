//! Damaged datasets: a dataset bco wrote, with any one byte of `main_data.hdf5` or
//! `metadata.json` changed or either file cut short, loads as an error (in this process: no
//! crash inside libhdf5, whose parser the checksum keeps away from a damaged file) or as the
//! dataset it was, to the bit; never as other numbers.
//!
//! The positions and the new bytes are seeded: `corruption_fuzz_of_minari_datasets` tries
//! [`FLIPS_H5`] positions of `main_data.hdf5` per dataset and every byte of `metadata.json`;
//! the ignored `corruption_fuzz_long` tries every 16th byte (`BCO_FUZZ_STRIDE=1`: every byte) of
//! `main_data.hdf5` and every bit of
//! `metadata.json` of more datasets
//! (`cargo test --workspace --locked -p bco-demos --test corruption -- --ignored`).

mod common;
use common::h5py_digest;
use std::path::Path;

use bco_demos::{DataError, Dataset, DatasetInfo, RandomPolicy, RolloutConfig, minari};

/// Positions of `main_data.hdf5` that the quick test changes, per dataset.
const FLIPS_H5: usize = 500;

/// A seeded stream of numbers (splitmix64).
struct Seq(u64);

impl Seq {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }

    /// A byte other than 0: what a position is XORed with.
    fn mask(&mut self) -> u8 {
        (self.below(255) + 1) as u8
    }
}

fn collected(env_id: &str, episodes: usize, seed: u64) -> Dataset {
    let spec = bco_envs::spec(env_id).unwrap();
    let env = spec.make().unwrap();
    let policy = RandomPolicy::new(env.action_space().clone());
    let config = RolloutConfig::new(episodes, seed);
    let episodes = bco_demos::threads::install(Some(1), || {
        bco_demos::collect_episodes(|| spec.make(), &policy, &config, &|_| {})
    })
    .unwrap();
    Dataset {
        env_id: spec.id.to_string(),
        observation_space: env.observation_space().clone(),
        action_space: env.action_space().clone(),
        episodes,
        info: DatasetInfo {
            dataset_id: format!("fuzz/{}-v0", env_id.to_lowercase().replace("-v", "_v")),
            algorithm_name: Some("random".into()),
            author: Some("bco corruption test".into()),
            description: Some("a random policy's episodes".into()),
        },
    }
}

/// The datasets the quick test damages: Discrete and Box actions, one observation-only
/// episode (placeholder actions).
fn datasets() -> Vec<Dataset> {
    let mut mc = collected("MountainCar-v0", 3, 7);
    mc.episodes[1].actions = None;
    vec![mc, collected("Pendulum-v1", 2, 11)]
}

/// Every number of a dataset as bits (so that `-0.0` differs from `0.0` and a NaN from itself
/// is no excuse), and everything else as it is.
fn fingerprint(ds: &Dataset) -> String {
    let f32s = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    let f64s = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    let mut out = format!(
        "{} {:?} {:?} {:?}\n",
        ds.env_id, ds.observation_space, ds.action_space, ds.info
    );
    for e in &ds.episodes {
        let actions = match &e.actions {
            None => "none".to_string(),
            Some(bco_demos::Actions::Discrete(a)) => format!("{a:?}"),
            Some(bco_demos::Actions::Continuous { dim, values }) => {
                format!("{dim} {:?}", f32s(values))
            }
        };
        out += &format!(
            "{:?} {:?} {actions} {:?} {:?} {:?}\n",
            e.seed,
            f32s(&e.observations),
            f64s(&e.rewards),
            e.terminations,
            e.truncations
        );
    }
    out
}

#[derive(Default, Debug)]
struct Tally {
    tried: usize,
    errors: usize,
    /// Loaded, and equal to the original.
    same: usize,
}

/// Write `bytes` as `dir/data/<file>`, load, and check the outcome: an error naming a file of
/// the dataset, or the original dataset.
fn try_damaged(dir: &Path, file: &str, bytes: &[u8], want: &str, what: &str, tally: &mut Tally) {
    std::fs::write(dir.join("data").join(file), bytes).unwrap();
    tally.tried += 1;
    match minari::load(dir) {
        Ok(ds) => {
            assert_eq!(
                fingerprint(&ds),
                want,
                "{what}: loaded without an error, but other content"
            );
            tally.same += 1;
        }
        Err(e) => {
            assert!(
                matches!(e, DataError::Corrupt { .. }),
                "{what}: not reported as corrupt: {e}"
            );
            let msg = e.to_string();
            assert!(
                msg.contains("main_data.hdf5") || msg.contains("metadata.json"),
                "{what}: the error names neither file: {msg}"
            );
            tally.errors += 1;
        }
    }
}

/// Damage `file` of the dataset saved in `dir` at `positions` (each XORed with a seeded
/// nonzero byte, or with each single bit when `every_bit`), then cut it at `cuts`, restoring it
/// after each.
fn damage(
    dir: &Path,
    file: &str,
    positions: &[usize],
    every_bit: bool,
    cuts: &[usize],
    seq: &mut Seq,
    want: &str,
) -> Tally {
    let path = dir.join("data").join(file);
    let original = std::fs::read(&path).unwrap();
    let mut tally = Tally::default();
    for &pos in positions {
        let masks: Vec<u8> = if every_bit {
            (0..8).map(|b| 1u8 << b).collect()
        } else {
            vec![seq.mask()]
        };
        for mask in masks {
            let mut bytes = original.clone();
            bytes[pos] ^= mask;
            let what = format!("{file} byte {pos} ^ {mask:#04x}");
            try_damaged(dir, file, &bytes, want, &what, &mut tally);
        }
    }
    for &cut in cuts {
        let what = format!("{file} cut to {cut} of {} bytes", original.len());
        try_damaged(dir, file, &original[..cut], want, &what, &mut tally);
    }
    std::fs::write(&path, &original).unwrap();
    tally
}

fn fuzz(datasets: &[Dataset], h5_flips: Option<usize>, seed: u64) -> (Tally, Tally) {
    let mut seq = Seq(seed);
    let (mut h5, mut md) = (Tally::default(), Tally::default());
    for ds in datasets {
        let dir = tempfile::tempdir().unwrap();
        minari::save(ds, dir.path()).unwrap();
        let want = fingerprint(&minari::load(dir.path()).unwrap());
        assert_eq!(want, fingerprint(ds), "the undamaged dataset reads back");

        let h5_len = std::fs::metadata(dir.path().join("data/main_data.hdf5"))
            .unwrap()
            .len() as usize;
        let (positions, every_bit): (Vec<usize>, bool) = match h5_flips {
            Some(n) => ((0..n).map(|_| seq.below(h5_len)).collect(), false),
            None => ((0..h5_len).step_by(long_stride()).collect(), false),
        };
        let cuts: Vec<usize> = (0..20).map(|_| seq.below(h5_len)).chain([0]).collect();
        let t = damage(
            dir.path(),
            "main_data.hdf5",
            &positions,
            every_bit,
            &cuts,
            &mut seq,
            &want,
        );
        // Every change of main_data.hdf5 is caught by its checksum before libhdf5 reads it.
        assert_eq!(t.same, 0, "{t:?}");
        h5 = Tally {
            tried: h5.tried + t.tried,
            errors: h5.errors + t.errors,
            same: h5.same + t.same,
        };

        let md_len = std::fs::metadata(dir.path().join("data/metadata.json"))
            .unwrap()
            .len() as usize;
        let cuts: Vec<usize> = (0..md_len).step_by(7).collect();
        let t = damage(
            dir.path(),
            "metadata.json",
            &(0..md_len).collect::<Vec<_>>(),
            h5_flips.is_none(),
            &cuts,
            &mut seq,
            &want,
        );
        md = Tally {
            tried: md.tried + t.tried,
            errors: md.errors + t.errors,
            same: md.same + t.same,
        };
        assert_eq!(
            fingerprint(&minari::load(dir.path()).unwrap()),
            want,
            "restored"
        );
    }
    (h5, md)
}

#[test]
fn corruption_fuzz_of_minari_datasets() {
    let start = std::time::Instant::now();
    let (h5, md) = fuzz(&datasets(), Some(FLIPS_H5), 2026);
    eprintln!(
        "corruption fuzz: main_data.hdf5 {h5:?}, metadata.json {md:?}, failures 0, {:.1} s",
        start.elapsed().as_secs_f64()
    );
    assert!(h5.tried >= 2 * FLIPS_H5 && md.tried > 1000, "{h5:?} {md:?}");
}

/// Every how many bytes of `main_data.hdf5` the long fuzz changes: `$BCO_FUZZ_STRIDE`, else 16
/// (CI's share of the ~15 minutes that every byte takes; `BCO_FUZZ_STRIDE=1` tries them all).
fn long_stride() -> usize {
    std::env::var("BCO_FUZZ_STRIDE")
        .ok()
        .and_then(|s| s.parse().ok())
        .filter(|&n| n > 0)
        .unwrap_or(16)
}

#[test]
#[ignore = "a minute (every 16th byte of main_data.hdf5, every bit of metadata.json; BCO_FUZZ_STRIDE=1: every byte, 15 minutes); run with --ignored"]
fn corruption_fuzz_long() {
    let start = std::time::Instant::now();
    let mut all = datasets();
    all.push(collected("CartPole-v1", 4, 3));
    all.push(collected("MountainCarContinuous-v0", 2, 5));
    let (h5, md) = fuzz(&all, None, 7);
    eprintln!(
        "corruption fuzz (long): main_data.hdf5 {h5:?}, metadata.json {md:?}, failures 0, {:.1} s",
        start.elapsed().as_secs_f64()
    );
}

#[test]
fn the_checksum_is_written_and_fletcher32_guards_unchecked_files() {
    let dir = tempfile::tempdir().unwrap();
    let ds = collected("MountainCar-v0", 2, 1);
    minari::save(&ds, dir.path()).unwrap();
    let md_path = dir.path().join("data/metadata.json");
    let h5_path = dir.path().join("data/main_data.hdf5");
    let md: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&md_path).unwrap()).unwrap();
    let sum = &md[minari::CHECKSUM_KEY];
    assert_eq!(sum["total_episodes"], 2);
    assert_eq!(sum["total_steps"], ds.total_steps());
    assert_eq!(sum["main_data.hdf5"].as_str().unwrap().len(), 64);

    // Without the key (as a dataset of another writer), a changed number inside a dataset's
    // chunk is still caught: by the chunk's Fletcher32 checksum, in libhdf5.
    let mut md_obj = md.as_object().unwrap().clone();
    md_obj.remove(minari::CHECKSUM_KEY);
    std::fs::write(&md_path, serde_json::to_string(&md_obj).unwrap()).unwrap();
    assert_eq!(minari::load(dir.path()).unwrap(), ds, "loads unchecked");
    let original = std::fs::read(&h5_path).unwrap();
    let needle: Vec<u8> = ds.episodes[0].observations[..4]
        .iter()
        .flat_map(|x| x.to_le_bytes())
        .collect();
    let at = original
        .windows(needle.len())
        .position(|w| w == needle.as_slice())
        .expect("the first observations are in the file as written");
    for k in [0, 5, 13] {
        let mut bytes = original.clone();
        bytes[at + k] ^= 0x10;
        std::fs::write(&h5_path, &bytes).unwrap();
        let err = minari::load(dir.path()).unwrap_err();
        assert!(matches!(err, DataError::Corrupt { .. }), "{err}");
        assert!(err.to_string().contains("observations"), "{err}");
    }
}

#[test]
fn a_dataset_bco_wrote_and_another_program_changed() {
    // Another writer appending episodes (as Minari's DataCollector does) rewrites the counts
    // and keeps bco's key: the record no longer applies, and the file loads unchecked.
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let mut small = collected("MountainCar-v0", 3, 1);
    let big = Dataset {
        episodes: collected("MountainCar-v0", 4, 2).episodes,
        ..small.clone()
    };
    minari::save(&small, a.path()).unwrap();
    minari::save(&big, b.path()).unwrap();
    let md_path = a.path().join("data/metadata.json");
    let mut md: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&md_path).unwrap()).unwrap();
    md["total_episodes"] = 4.into();
    md["total_steps"] = big.total_steps().into();
    std::fs::write(&md_path, serde_json::to_string(&md).unwrap()).unwrap();
    std::fs::copy(
        b.path().join("data/main_data.hdf5"),
        a.path().join("data/main_data.hdf5"),
    )
    .unwrap();
    assert_eq!(minari::load(a.path()).unwrap(), big);

    // An edit of a field the digest covers is refused, saying how to load it anyway.
    minari::save(&small, a.path()).unwrap();
    md = serde_json::from_str(&std::fs::read_to_string(&md_path).unwrap()).unwrap();
    md["description"] = "edited".into();
    std::fs::write(&md_path, serde_json::to_string(&md).unwrap()).unwrap();
    let err = minari::load(a.path()).unwrap_err().to_string();
    assert!(err.contains("metadata.json"), "{err}");
    assert!(err.contains(minari::CHECKSUM_KEY), "{err}");
    md.as_object_mut().unwrap().remove(minari::CHECKSUM_KEY);
    std::fs::write(&md_path, serde_json::to_string(&md).unwrap()).unwrap();
    small.info.description = Some("edited".into());
    assert_eq!(minari::load(a.path()).unwrap(), small);

    // A damaged file is named, with what to do.
    minari::save(&big, a.path()).unwrap();
    let h5 = a.path().join("data/main_data.hdf5");
    let mut bytes = std::fs::read(&h5).unwrap();
    bytes[0] ^= 1;
    std::fs::write(&h5, &bytes).unwrap();
    let err = minari::load(a.path()).unwrap_err().to_string();
    assert!(err.contains("main_data.hdf5"), "{err}");
    assert!(err.contains("SHA-256"), "{err}");
    assert!(err.contains("collect"), "{err}");
}

/// [`h5py_digest`]'s fixture: a dataset Minari 0.5.4's `DataCollector` wrote (2 episodes of
/// CartPole-v1, no `bco_sha256`), and what h5py reads of it with each byte flipped
/// (`tools/minari_interop.py flips DIR 0`, which writes it).
const FLIPS_FIXTURE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/minari-flips");

/// Flip every byte of the fixture's `main_data.hdf5` at the offsets `pick` takes (`flipped`:
/// whether h5py reads that flip otherwise than the intact file), one at a time, loading each,
/// and check every outcome against h5py's: an error, or exactly h5py's numbers; never a crash,
/// other numbers, or numbers where h5py refuses the file.
fn flips_of_a_dataset_minari_wrote(pick: impl Fn(usize, bool) -> bool) {
    let start = std::time::Instant::now();
    let fixture = Path::new(FLIPS_FIXTURE);
    let verdicts: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(fixture.join("h5py_flips.json")).unwrap())
            .unwrap();
    let original = std::fs::read(fixture.join("data/main_data.hdf5")).unwrap();
    assert_eq!(
        bco_demos::checksum::sha256_hex(&original),
        verdicts["sha256"].as_str().unwrap(),
        "the fixture's verdicts are of its main_data.hdf5"
    );
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir(dir.path().join("data")).unwrap();
    std::fs::copy(
        fixture.join("data/metadata.json"),
        dir.path().join("data/metadata.json"),
    )
    .unwrap();
    let h5 = dir.path().join("data/main_data.hdf5");
    std::fs::write(&h5, &original).unwrap();
    let intact = verdicts["intact"].as_str().unwrap();
    assert_eq!(h5py_digest(&minari::load(dir.path()).unwrap()), intact);

    let (mut errors, mut same, mut other) = (0, 0, 0);
    let mut wrong = Vec::new();
    for offset in 0..original.len() {
        let verdict = verdicts["flips"].get(offset.to_string());
        if !pick(offset, verdict.is_some()) {
            continue;
        }
        // h5py's digest of the damaged file; None where h5py refuses it.
        let h5py = verdict.map_or(Some(intact), |v| v.as_str());
        let mut bytes = original.clone();
        bytes[offset] ^= 0xff;
        std::fs::write(&h5, &bytes).unwrap();
        match (minari::load(dir.path()), h5py) {
            // Damage, or numbers the dataset's checks refuse (an action outside the space).
            (Err(_), _) => errors += 1,
            (Ok(ds), Some(want)) if h5py_digest(&ds) == want => {
                if want == intact {
                    same += 1;
                } else {
                    other += 1;
                }
            }
            (Ok(_), Some(_)) => wrong.push(format!("byte {offset}: other numbers than h5py's")),
            (Ok(_), None) => wrong.push(format!("byte {offset}: read where h5py refuses it")),
        }
    }
    eprintln!(
        "{} flips of a dataset Minari wrote: {errors} errors, {same} read as the intact file, \
         {other} read as h5py reads the damaged one, {} wrong, {:.1} s",
        errors + same + other + wrong.len(),
        wrong.len(),
        start.elapsed().as_secs_f64()
    );
    assert!(wrong.is_empty(), "{}", wrong.join("\n"));
    assert!(
        errors > 0 && other > 0,
        "the sample reaches HDF5's structures and its numbers"
    );
}

/// A dataset Minari wrote has no `bco_sha256`, so libhdf5 parses it however it is damaged:
/// every third flip that h5py reads otherwise than the intact file (the datatype messages,
/// the link names, the numbers) and every 32nd of the rest; the ignored
/// `flips_of_every_byte_of_a_dataset_minari_wrote` tries them all.
#[test]
fn damaged_datasets_minari_wrote_read_as_h5py_reads_them() {
    flips_of_a_dataset_minari_wrote(|offset, flipped| {
        if flipped {
            offset % 3 == 0
        } else {
            offset % 32 == 0
        }
    });
}

#[test]
#[ignore = "a minute and a half (each of the 34,936 bytes); run with --ignored"]
fn flips_of_every_byte_of_a_dataset_minari_wrote() {
    flips_of_a_dataset_minari_wrote(|_, _| true);
}

/// A dataset bco wrote, its `bco_sha256` removed (what bco's error message says to do for a
/// dataset changed on purpose): libhdf5 then parses `main_data.hdf5` unchecked.
fn unchecked_dataset() -> (tempfile::TempDir, Dataset, Vec<u8>) {
    let ds = collected("CartPole-v1", 2, 3);
    let dir = tempfile::tempdir().unwrap();
    minari::save(&ds, dir.path()).unwrap();
    let md_path = dir.path().join("data/metadata.json");
    let mut md: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&md_path).unwrap()).unwrap();
    md.as_object_mut().unwrap().remove(minari::CHECKSUM_KEY);
    std::fs::write(&md_path, md.to_string()).unwrap();
    let original = std::fs::read(dir.path().join("data/main_data.hdf5")).unwrap();
    (dir, ds, original)
}

/// Flip `mask` into each byte at `offsets` of an unchecked dataset bco wrote, loading each:
/// the process survives every one (libhdf5's Fletcher32 filter crashed it, and h5py, on a
/// chunk recorded as shorter than its checksum). Returns (errors, loads).
fn flips_of_an_unchecked_dataset(
    offsets: impl Iterator<Item = usize>,
    masks: &[u8],
) -> (usize, usize) {
    let (dir, _, original) = unchecked_dataset();
    let h5 = dir.path().join("data/main_data.hdf5");
    let (mut errors, mut loads) = (0, 0);
    for offset in offsets.take_while(|&o| o < original.len()) {
        for &mask in masks {
            let mut bytes = original.clone();
            bytes[offset] ^= mask;
            std::fs::write(&h5, &bytes).unwrap();
            match minari::load(dir.path()) {
                Ok(_) => loads += 1,
                Err(_) => errors += 1,
            }
        }
    }
    (errors, loads)
}

#[test]
fn a_chunk_recorded_shorter_than_its_checksum_is_an_error_not_a_crash() {
    let (dir, ds, original) = unchecked_dataset();
    assert_eq!(minari::load(dir.path()).unwrap(), ds);
    // The chunk index's record of an episode's terminations (15 bools, 15 + 4 bytes with
    // Fletcher32): its size (u32), filter mask (u32) and offset (0, and 0 for the element).
    let t = ds.episodes[0].len() as u32;
    let mut record = (t + 4).to_le_bytes().to_vec();
    record.extend_from_slice(&[0; 4 + 16]);
    let at = original
        .windows(record.len())
        .position(|w| w == record.as_slice())
        .expect("the chunk index records the flags' chunk");
    let mut bytes = original.clone();
    bytes[at..at + 4].copy_from_slice(&3u32.to_le_bytes());
    std::fs::write(dir.path().join("data/main_data.hdf5"), &bytes).unwrap();
    let err = minari::load(dir.path()).unwrap_err().to_string();
    assert!(
        err.contains("Fletcher32") && err.contains("damaged"),
        "{err}"
    );
    assert!(err.contains("main_data.hdf5"), "{err}");
}

/// Every 13th byte (and, ignored, every byte) of an unchecked dataset bco wrote, flipped.
#[test]
fn damaged_unchecked_datasets_bco_wrote_do_not_crash() {
    let start = std::time::Instant::now();
    let (errors, loads) = flips_of_an_unchecked_dataset((0..).step_by(13), &[0x10]);
    eprintln!(
        "unchecked dataset: {errors} errors, {loads} loads, {:.1} s",
        start.elapsed().as_secs_f64()
    );
    assert!(errors > 100 && loads > 100, "{errors} {loads}");
}

#[test]
#[ignore = "half a minute (each byte); run with --ignored"]
fn damaged_unchecked_datasets_bco_wrote_do_not_crash_long() {
    let (errors, loads) = flips_of_an_unchecked_dataset(0.., &[0x10]);
    eprintln!("unchecked dataset, every byte: {errors} errors, {loads} loads");
}
