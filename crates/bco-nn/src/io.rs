//! Network files: [`Net::save`] and [`Net::load`]; the format is documented on
//! [`FORMAT_VERSION`].

use std::collections::HashMap;
use std::path::Path;

use safetensors::{Dtype, SafeTensors, tensor::TensorView};
use serde::{Deserialize, Serialize};

use super::NnError;
use super::mlp::{Activation, Dense, Head, Net, Standardizer};

/// The version of the network file format that [`Net::save`] writes and [`Net::load`] reads.
///
/// A network file is one `.safetensors` file holding every number as float32 tensors and a JSON
/// header in the safetensors `__metadata__`.
///
/// Tensors (all `F32`, little-endian, as safetensors always is):
///
/// | name                  | shape         | content                                         |
/// | --------------------- | ------------- | ----------------------------------------------- |
/// | `layers.{k}.weight`   | `[out, in]`   | layer `k`'s weights, PyTorch `nn.Linear` layout |
/// | `layers.{k}.bias`     | `[out]`       | layer `k`'s biases                              |
/// | `standardizer.mean`   | `[in_dim]`    | inputs are fed as `(x - mean) / std`            |
/// | `standardizer.std`    | `[in_dim]`    |                                                 |
/// | `head.low`/`head.high`| `[dim]`       | continuous and tanh-Gaussian heads: the bounds  |
///
/// `__metadata__` has `"format": "bco-nn"` and `"bco_nn"`: a JSON string
/// `{"format_version": 1, "in_dim", "hidden", "head": {"kind": "discrete", "n"} | {"kind":
/// "continuous", "dim"} | {"kind": "tanh_gaussian", "dim"}, "metadata": <the caller's JSON>}`
/// (a `tanh_gaussian` head has `2 * dim` outputs: means, then log standard deviations). Layers are the hidden ones in
/// order, then the output layer; hidden layers are followed by the header's `"activation"`
/// (`"relu"`, the default when absent, or `"tanh"`).
///
/// `"bco_nn_sha256"` (written since it was added; a file without it loads unchecked) is the
/// lowercase hex SHA-256 of the `bco_nn` header's UTF-8 bytes followed by the file's tensor
/// data (every byte after the safetensors header). [`Net::load`] checks it before it returns
/// (after the checks that name a wrong shape, dtype or value), so a damaged file is an error,
/// never changed weights; the rest of the safetensors header (names, dtypes, shapes, offsets)
/// is checked against the `bco_nn` header.
///
/// `safetensors.torch.load_file` reads it in PyTorch: `layers.{k}.weight` and `.bias` are
/// the `weight` and `bias` of the `k`-th `nn.Linear`.
pub const FORMAT_VERSION: u32 = 1;

const FORMAT_KEY: &str = "format";
const FORMAT_NAME: &str = "bco-nn";
const HEADER_KEY: &str = "bco_nn";
const CHECKSUM_KEY: &str = "bco_nn_sha256";

/// The checksum of a network file (see [`FORMAT_VERSION`]).
fn checksum(header: &str, data: &[u8]) -> String {
    use sha2::Digest;
    let mut hasher = sha2::Sha256::new();
    hasher.update(header.as_bytes());
    hasher.update(data);
    hasher
        .finalize()
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// The tensor data of a safetensors file whose header is `header_len` bytes long.
fn tensor_data(bytes: &[u8], header_len: usize) -> &[u8] {
    bytes.get(8 + header_len..).unwrap_or(&[])
}

#[derive(Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
enum FileHead {
    Discrete { n: usize },
    Continuous { dim: usize },
    TanhGaussian { dim: usize },
}

#[derive(Serialize, Deserialize)]
struct Header {
    format_version: u32,
    in_dim: usize,
    hidden: Vec<usize>,
    /// Absent in files that predate it: ReLU.
    #[serde(default)]
    activation: Activation,
    head: FileHead,
    metadata: serde_json::Value,
}

/// Float32 values as little-endian bytes (safetensors' layout).
pub fn bytes_of(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// [`bytes_of`]'s bytes back as float32 values.
pub fn f32s(bytes: &[u8]) -> Vec<f32> {
    bytes
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect()
}

/// `[rows][cols]` -> `[cols][rows]`: element `k` of the result is row `k % rows`, column
/// `k / rows` of `v`.
fn transpose(v: &[f32], rows: usize, cols: usize) -> Vec<f32> {
    (0..v.len())
        .map(|k| v[(k % rows) * cols + k / rows])
        .collect()
}

impl Net {
    /// Write the network and the caller's `metadata` (env id, spaces, training config...) to
    /// `path`, atomically (a temporary file renamed into place), in the format described on
    /// [`FORMAT_VERSION`].
    pub fn save(&self, path: &Path, metadata: &serde_json::Value) -> Result<(), NnError> {
        let write_err = |why: String| NnError::Write {
            path: path.to_path_buf(),
            why,
        };
        // A file that `load` would refuse is not written: a diverged fit (NaN or infinite
        // weights) stops the run before its commit, which then still holds finite nets.
        for (k, l) in self.layers.iter().enumerate() {
            for (name, v) in [("weight", &l.w), ("bias", &l.b)] {
                if let Some(index) = v.iter().position(|x| !x.is_finite()) {
                    return Err(NnError::Diverged {
                        path: path.to_path_buf(),
                        tensor: format!("layers.{k}.{name}"),
                        index,
                        value: v[index],
                    });
                }
            }
        }
        let head = match &self.head {
            Head::Discrete { n } => FileHead::Discrete { n: *n },
            Head::Continuous { dim, .. } => FileHead::Continuous { dim: *dim },
            Head::TanhGaussian { dim, .. } => FileHead::TanhGaussian { dim: *dim },
        };
        let header = Header {
            format_version: FORMAT_VERSION,
            in_dim: self.in_dim(),
            hidden: self.hidden(),
            activation: self.activation,
            head,
            metadata: metadata.clone(),
        };
        let header =
            serde_json::to_string(&header).map_err(|e| write_err(format!("header: {e}")))?;

        let mut tensors: Vec<(String, Vec<usize>, Vec<u8>)> = Vec::new();
        let mut push = |name: String, shape: Vec<usize>, v: &[f32]| {
            tensors.push((name, shape, bytes_of(v)));
        };
        for (k, l) in self.layers.iter().enumerate() {
            let w = transpose(&l.w, l.in_dim, l.out_dim);
            push(format!("layers.{k}.weight"), vec![l.out_dim, l.in_dim], &w);
            push(format!("layers.{k}.bias"), vec![l.out_dim], &l.b);
        }
        let (in_dim, s) = (self.in_dim(), &self.standardizer);
        push("standardizer.mean".into(), vec![in_dim], &s.mean);
        push("standardizer.std".into(), vec![in_dim], &s.std);
        if let Head::Continuous { dim, low, high } | Head::TanhGaussian { dim, low, high } =
            &self.head
        {
            push("head.low".into(), vec![*dim], low);
            push("head.high".into(), vec![*dim], high);
        }
        let views = tensors
            .iter()
            .map(|(name, shape, data)| {
                TensorView::new(Dtype::F32, shape.clone(), data).map(|v| (name.clone(), v))
            })
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| write_err(format!("tensor: {e}")))?;
        let mut info = HashMap::from([
            (FORMAT_KEY.to_string(), FORMAT_NAME.to_string()),
            (HEADER_KEY.to_string(), header.clone()),
        ]);
        // The tensor data does not depend on the metadata: serialize, hash it, serialize again
        // with the hash.
        let draft = safetensors::serialize(views.clone(), Some(info.clone()))
            .map_err(|e| write_err(e.to_string()))?;
        let (header_len, _) =
            SafeTensors::read_metadata(&draft).map_err(|e| write_err(e.to_string()))?;
        let sum = checksum(&header, tensor_data(&draft, header_len));
        info.insert(CHECKSUM_KEY.to_string(), sum);
        let bytes =
            safetensors::serialize(views, Some(info)).map_err(|e| write_err(e.to_string()))?;
        bco_demos::atomic::write_bytes(path, &bytes).map_err(|e| match e {
            bco_demos::DataError::Write { why, .. } => write_err(why),
            other => write_err(other.to_string()),
        })
    }

    /// Read a network written by [`Net::save`], and the metadata saved with it. A missing,
    /// truncated, corrupt or foreign file, or one whose tensors do not fit its header, is an
    /// error naming the file and the problem.
    pub fn load(path: &Path) -> Result<(Net, serde_json::Value), NnError> {
        let bytes = std::fs::read(path).map_err(|e| NnError::Read {
            path: path.to_path_buf(),
            why: e.to_string(),
        })?;
        parse(&bytes).map_err(|why| NnError::Corrupt {
            path: path.to_path_buf(),
            why,
        })
    }
}

fn parse(bytes: &[u8]) -> Result<(Net, serde_json::Value), String> {
    let (header_len, meta) = SafeTensors::read_metadata(bytes)
        .map_err(|e| format!("not a safetensors file, or a truncated or damaged one ({e})"))?;
    let info = meta.metadata().as_ref();
    if info.and_then(|m| m.get(FORMAT_KEY)).map(String::as_str) != Some(FORMAT_NAME) {
        return Err(format!(
            "a safetensors file, but not a bco network (its metadata lacks \"{FORMAT_KEY}\": \"{FORMAT_NAME}\")"
        ));
    }
    // Only bco's keys: a damaged key name (the checksum's would otherwise leave the file
    // unchecked) is an error, not a file that loads and stays damaged.
    if let Some(key) = info
        .into_iter()
        .flat_map(|m| m.keys())
        .find(|k| ![FORMAT_KEY, HEADER_KEY, CHECKSUM_KEY].contains(&k.as_str()))
    {
        return Err(format!(
            "its metadata has the key {key:?}, which bco does not write (bco's are \"{FORMAT_KEY}\", \"{HEADER_KEY}\" and \"{CHECKSUM_KEY}\"): the file is damaged, or was changed by another tool"
        ));
    }
    let header_text = info
        .and_then(|m| m.get(HEADER_KEY))
        .ok_or_else(|| format!("no \"{HEADER_KEY}\" header in its metadata"))?;
    let version = serde_json::from_str::<serde_json::Value>(header_text)
        .ok()
        .and_then(|h| h.get("format_version").and_then(|v| v.as_u64()));
    if let Some(v) = version
        && v != FORMAT_VERSION as u64
    {
        return Err(format!(
            "format version {v}, but this build reads version {FORMAT_VERSION}"
        ));
    }
    let header: Header = serde_json::from_str(header_text)
        .map_err(|e| format!("bad \"{HEADER_KEY}\" header: {e}"))?;
    if header.in_dim == 0 {
        return Err("header: in_dim is 0".into());
    }
    if header.hidden.contains(&0) {
        return Err(format!(
            "header: a hidden layer of width 0 in {:?}",
            header.hidden
        ));
    }
    let out_dim = match header.head {
        FileHead::Discrete { n } => n,
        FileHead::Continuous { dim } => dim,
        FileHead::TanhGaussian { dim } => 2 * dim,
    };
    if out_dim == 0 {
        return Err("header: the head has 0 outputs".into());
    }

    let st = SafeTensors::deserialize(bytes).map_err(|e| format!("safetensors: {e}"))?;
    let mut expected: Vec<String> = Vec::new();
    // Tensor `name`, checked to have `shape` (and, where `finite`, only finite values).
    let mut get = |name: String, shape: &[usize], finite: bool| -> Result<Vec<f32>, String> {
        let t = st
            .tensor(&name)
            .map_err(|_| format!("missing tensor {name:?}"))?;
        if t.dtype() != Dtype::F32 {
            return Err(format!("tensor {name:?} is {:?}, expected F32", t.dtype()));
        }
        if t.shape() != shape {
            return Err(format!(
                "tensor {name:?} has shape {:?}, but the header implies {shape:?}",
                t.shape()
            ));
        }
        let v = f32s(t.data());
        if finite && let Some(i) = v.iter().position(|x| !x.is_finite()) {
            return Err(format!("tensor {name:?} holds {} at index {i}", v[i]));
        }
        expected.push(name);
        Ok(v)
    };

    let dims = crate::init::layer_dims(header.in_dim, &header.hidden, out_dim);
    let mut layers = Vec::with_capacity(dims.len() - 1);
    for (k, d) in dims.windows(2).enumerate() {
        let (in_dim, out_dim) = (d[0], d[1]);
        let w = get(format!("layers.{k}.weight"), &[out_dim, in_dim], true)?;
        let b = get(format!("layers.{k}.bias"), &[out_dim], true)?;
        layers.push(Dense {
            in_dim,
            out_dim,
            w: transpose(&w, out_dim, in_dim),
            b,
        });
    }
    let mean = get("standardizer.mean".into(), &[header.in_dim], true)?;
    let std = get("standardizer.std".into(), &[header.in_dim], false)?;
    if let Some(i) = std.iter().position(|s| !(s.is_finite() && *s > 0.0)) {
        return Err(format!(
            "tensor \"standardizer.std\" holds {} at index {i} (must be positive and finite)",
            std[i]
        ));
    }
    let head = match header.head {
        FileHead::Discrete { n } => Head::Discrete { n },
        FileHead::Continuous { dim } | FileHead::TanhGaussian { dim } => {
            let low = get("head.low".into(), &[dim], false)?;
            let high = get("head.high".into(), &[dim], false)?;
            crate::config::check_bounds(&low, &high)?;
            match header.head {
                FileHead::TanhGaussian { .. } => Head::TanhGaussian { dim, low, high },
                _ => Head::Continuous { dim, low, high },
            }
        }
    };
    let mut unexpected: Vec<&str> = st
        .names()
        .into_iter()
        .filter(|n| !expected.iter().any(|e| e == n))
        .collect();
    if !unexpected.is_empty() {
        unexpected.sort_unstable();
        return Err(format!(
            "tensors the header does not account for: {unexpected:?}"
        ));
    }
    // Last, so that what the checks above can name, they name; nothing is returned unchecked.
    if let Some(want) = info.and_then(|m| m.get(CHECKSUM_KEY)) {
        let got = checksum(header_text, tensor_data(bytes, header_len));
        if &got != want {
            return Err(format!(
                "damaged: its contents' SHA-256 is {got} but it records {want}; restore it from a copy or train it again"
            ));
        }
    }
    Ok((
        Net {
            layers,
            standardizer: Standardizer { mean, std },
            head,
            activation: header.activation,
        },
        header.metadata,
    ))
}

#[cfg(test)]
mod tests {
    //! Damaged network files: a file [`Net::save`] wrote, with any one byte changed or cut
    //! short anywhere, is an error, never a panic and never other weights.

    use super::*;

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

        fn value(&mut self) -> f32 {
            (self.next() % 2001) as f32 / 1000.0 - 1.0
        }
    }

    fn dense(seq: &mut Seq, in_dim: usize, out_dim: usize) -> Dense {
        Dense {
            in_dim,
            out_dim,
            w: (0..in_dim * out_dim).map(|_| seq.value()).collect(),
            b: (0..out_dim).map(|_| seq.value()).collect(),
        }
    }

    /// Networks with each head, a standardizer that is not the identity, both activations.
    fn nets() -> Vec<Net> {
        let mut seq = Seq(3);
        let mut discrete = Net::plain(
            vec![dense(&mut seq, 2, 16), dense(&mut seq, 16, 3)],
            Head::Discrete { n: 3 },
        );
        discrete.standardizer = Standardizer {
            mean: vec![-0.3, 0.01],
            std: vec![0.5, 0.02],
        };
        let gaussian = Net::plain(
            vec![
                dense(&mut seq, 3, 8),
                dense(&mut seq, 8, 8),
                dense(&mut seq, 8, 2),
            ],
            Head::TanhGaussian {
                dim: 1,
                low: vec![-2.0],
                high: vec![2.0],
            },
        )
        .with_activation(Activation::Tanh);
        let value = Net::plain(vec![dense(&mut seq, 4, 1)], Head::value());
        vec![discrete, gaussian, value]
    }

    /// Every number as bits, the rest as it is.
    fn fingerprint(net: &Net, meta: &serde_json::Value) -> String {
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        let mut out = format!("{:?} {meta}", net.activation);
        for l in &net.layers {
            out += &format!(
                " {}x{} {:?} {:?}",
                l.in_dim,
                l.out_dim,
                bits(&l.w),
                bits(&l.b)
            );
        }
        out += &format!(
            " {:?} {:?}",
            bits(&net.standardizer.mean),
            bits(&net.standardizer.std)
        );
        match &net.head {
            Head::Discrete { n } => out += &format!(" discrete {n}"),
            Head::Continuous { dim, low, high } | Head::TanhGaussian { dim, low, high } => {
                out += &format!(" {dim} {:?} {:?}", bits(low), bits(high))
            }
        }
        out
    }

    fn saved(net: &Net, meta: &serde_json::Value) -> Vec<u8> {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("net.safetensors");
        net.save(&path, meta).unwrap();
        std::fs::read(&path).unwrap()
    }

    /// The same file without the checksum (as another writer of safetensors leaves it).
    fn without_checksum(bytes: Vec<u8>) -> Vec<u8> {
        let st = SafeTensors::deserialize(&bytes).unwrap();
        let (_, meta) = SafeTensors::read_metadata(&bytes).unwrap();
        let mut info = meta.metadata().clone().unwrap();
        assert!(info.remove(CHECKSUM_KEY).is_some());
        safetensors::serialize(st.tensors(), Some(info)).unwrap()
    }

    /// What loading damaged copies of a file gave.
    #[derive(Debug, Default)]
    struct Tally {
        flips: usize,
        flip_errors: usize,
        /// Loaded without an error, with other numbers or metadata.
        changed: usize,
        cuts: usize,
        cut_errors: usize,
    }

    /// Each of [`nets`] saved with `meta` and passed through `prepare` loads as itself; then
    /// every byte XORed with each single bit and with a byte drawn from `Seq(seed)`, then every
    /// length short of the whole.
    fn fuzz(meta: &serde_json::Value, seed: u64, prepare: fn(Vec<u8>) -> Vec<u8>) -> Tally {
        let mut seq = Seq(seed);
        let mut tally = Tally::default();
        for net in nets() {
            let bytes = prepare(saved(&net, meta));
            let want = fingerprint(&net, meta);
            let (loaded, loaded_meta) = parse(&bytes).unwrap();
            assert_eq!(fingerprint(&loaded, &loaded_meta), want);
            fuzz_one(&bytes, &want, &mut seq, &mut tally);
        }
        tally
    }

    fn fuzz_one(bytes: &[u8], want: &str, seq: &mut Seq, tally: &mut Tally) {
        // (an error, a network other than the one saved): each 0 or 1.
        let outcome = |damaged: &[u8]| match parse(damaged) {
            Err(_) => (1, 0),
            Ok((net, meta)) => (0, usize::from(fingerprint(&net, &meta) != want)),
        };
        for pos in 0..bytes.len() {
            let random = (seq.next() % 255 + 1) as u8;
            for mask in (0..8).map(|b| 1u8 << b).chain([random]) {
                let mut damaged = bytes.to_vec();
                damaged[pos] ^= mask;
                let (error, changed) = outcome(&damaged);
                tally.flips += 1;
                tally.flip_errors += error;
                tally.changed += changed;
            }
        }
        for cut in 0..bytes.len() {
            let (error, changed) = outcome(&bytes[..cut]);
            tally.cuts += 1;
            tally.cut_errors += error;
            tally.changed += changed;
        }
    }

    #[test]
    fn a_damaged_or_truncated_file_is_an_error_or_the_same_network() {
        let meta = serde_json::json!({"env": "MountainCar-v0", "config": {"hidden": [16]}});
        let tally = fuzz(&meta, 2026, |bytes| bytes);
        eprintln!("network file fuzz: {tally:?}, failures {}", tally.changed);
        assert_eq!(tally.changed, 0, "{tally:?}");
        assert_eq!(tally.cut_errors, tally.cuts, "{tally:?}");
        // The rest load as the same network: a changed space of the header's padding.
        assert!(tally.flip_errors * 100 >= tally.flips * 99, "{tally:?}");
    }

    /// A damaged name of the checksum's key would leave the file unchecked: an error.
    #[test]
    fn a_damaged_key_name_is_an_error() {
        let net = nets().remove(0);
        let bytes = saved(&net, &serde_json::json!({"a": 1}));
        let at = bytes
            .windows(CHECKSUM_KEY.len())
            .position(|w| w == CHECKSUM_KEY.as_bytes())
            .expect("the checksum's key");
        let mut damaged = bytes.clone();
        damaged[at + CHECKSUM_KEY.len() - 1] ^= 0x5a;
        let err = parse(&damaged).unwrap_err();
        assert!(
            err.contains("which bco does not write") && err.contains("damaged"),
            "{err}"
        );
    }

    #[test]
    fn files_without_the_checksum_still_load_unchecked() {
        let tally = fuzz(&serde_json::json!({"a": 1}), 1, without_checksum);
        // What the checksum is for: unchecked, many changed weights go unnoticed.
        eprintln!("network file fuzz, without the checksum: {tally:?}");
        assert!(tally.changed > tally.flips / 5, "{tally:?}");
    }

    #[test]
    fn a_damaged_file_names_itself_and_says_what_to_do() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("policy_best.safetensors");
        let net = nets().remove(0);
        net.save(&path, &serde_json::Value::Null).unwrap();
        let mut bytes = std::fs::read(&path).unwrap();
        let last = bytes.len() - 1;
        bytes[last] ^= 0x01;
        std::fs::write(&path, &bytes).unwrap();
        let err = Net::load(&path).unwrap_err();
        assert!(matches!(err, NnError::Corrupt { .. }), "{err}");
        let msg = err.to_string();
        assert!(msg.contains("policy_best.safetensors"), "{msg}");
        assert!(msg.contains("SHA-256"), "{msg}");
        std::fs::write(&path, &bytes[..last]).unwrap();
        let err = Net::load(&path).unwrap_err();
        assert!(matches!(err, NnError::Corrupt { .. }), "{err}");
        assert!(err.to_string().contains("truncated"), "{err}");
    }
}
