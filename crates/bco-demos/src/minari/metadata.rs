//! Reading Minari's `metadata.json`: the fields a dataset's load checks against its HDF5 file,
//! and the checksums bco writes there.

use bco_envs::Space;
use serde_json::Value;

use super::space::parse_space;
use super::{CHECKSUM_KEY, MAIN_FILE, metadata_digest, pyjson};
use crate::{DatasetInfo, ObservationDtype};

/// What `metadata.json` says.
pub(super) struct Metadata {
    pub(super) env_id: String,
    /// `env_spec` as written.
    pub(super) env_spec: String,
    pub(super) total_episodes: usize,
    pub(super) total_steps: usize,
    pub(super) observation_space: Option<Space>,
    /// The observation space's dtype (float32 where the metadata records no space).
    pub(super) observation_dtype: ObservationDtype,
    pub(super) action_space: Option<Space>,
    pub(super) info: DatasetInfo,
    /// bco's checksum record, where the file has one.
    pub(super) checksum: Option<Checksum>,
}

/// What `metadata.json`'s `bco_sha256` records, and the digest of the fields as read.
pub(super) struct Checksum {
    pub(super) main_data: String,
    pub(super) total_episodes: usize,
    pub(super) total_steps: usize,
    pub(super) metadata: String,
    /// [`metadata_digest`] of the file as read.
    pub(super) fields: String,
}

fn parse_checksum(
    value: &Value,
    metadata: &serde_json::Map<String, Value>,
) -> Result<Checksum, String> {
    let bad = |what: String| {
        format!(
            "`{CHECKSUM_KEY}` {what} (bco writes {{\"{MAIN_FILE}\": <SHA-256>, \"total_episodes\", \"total_steps\", \"metadata\": <SHA-256>}}); the file is damaged, or remove the key to load the dataset unchecked"
        )
    };
    let obj = value
        .as_object()
        .ok_or_else(|| bad(format!("is {value}, not an object")))?;
    let digest = |key: &str| -> Result<String, String> {
        match obj.get(key).and_then(Value::as_str) {
            Some(s)
                if s.len() == 64 && s.bytes().all(|b| matches!(b, b'0'..=b'9' | b'a'..=b'f')) =>
            {
                Ok(s.to_string())
            }
            Some(s) => Err(bad(format!("has `{key}` = {s:?}, not a SHA-256 in hex"))),
            None => Err(bad(format!("has no `{key}` digest"))),
        }
    };
    let count = |key: &str| -> Result<usize, String> {
        obj.get(key)
            .and_then(Value::as_u64)
            .and_then(|n| usize::try_from(n).ok())
            .ok_or_else(|| bad(format!("has no count `{key}`")))
    };
    Ok(Checksum {
        main_data: digest(MAIN_FILE)?,
        total_episodes: count("total_episodes")?,
        total_steps: count("total_steps")?,
        metadata: digest("metadata")?,
        fields: metadata_digest(metadata),
    })
}

pub(super) fn parse_metadata(text: &str) -> Result<Metadata, String> {
    let value: Value = serde_json::from_str(&pyjson::sanitize(text))
        .map_err(|e| format!("not valid JSON: {e}"))?;
    let obj = value.as_object().ok_or("not a JSON object".to_string())?;
    let count = |key: &str| -> Result<usize, String> {
        let v = obj.get(key).ok_or(format!("no `{key}` field"))?;
        v.as_u64()
            .and_then(|n| usize::try_from(n).ok())
            .ok_or(format!("`{key}` is {v}, not a count"))
    };
    let string = |key: &str| -> Result<Option<String>, String> {
        match obj.get(key) {
            None | Some(Value::Null) => Ok(None),
            Some(Value::String(s)) => Ok(Some(s.clone())),
            Some(v) => Err(format!("`{key}` is {v}, not a string")),
        }
    };
    if let Some(format) = string("data_format")?
        && format != "hdf5"
    {
        return Err(format!(
            "data_format is `{format}`; only Minari's `hdf5` format is supported"
        ));
    }
    let total_episodes = count("total_episodes")?;
    let total_steps = count("total_steps")?;
    let env_spec = string("env_spec")?
        .ok_or("no `env_spec`: cannot tell which environment the dataset is of".to_string())?;
    let env_spec_value: Value = serde_json::from_str(&pyjson::sanitize(&env_spec))
        .map_err(|e| format!("env_spec is not valid JSON: {e}"))?;
    let env_id = env_spec_value
        .get("id")
        .and_then(Value::as_str)
        .ok_or("env_spec has no `id`".to_string())?
        .to_string();
    let space = |key: &str| -> Result<Option<(Space, ObservationDtype)>, String> {
        string(key)?
            .map(|s| parse_space(&s).map_err(|e| format!("{key}: {e}")))
            .transpose()
    };
    let (observation_space, observation_dtype) = match space("observation_space")? {
        Some((space, dtype)) => (Some(space), dtype),
        None => (None, ObservationDtype::Float32),
    };
    // A float64 Box of actions is read as float32, which learners and envs take.
    let action_space = space("action_space")?.map(|(space, _)| space);
    let author = match obj.get("author") {
        None | Some(Value::Null) => None,
        Some(Value::String(s)) => Some(s.clone()),
        Some(Value::Array(items)) => {
            let names: Option<Vec<&str>> = items.iter().map(Value::as_str).collect();
            let names = names.ok_or("`author` is not a list of strings".to_string())?;
            (!names.is_empty()).then(|| names.join(", "))
        }
        Some(v) => return Err(format!("`author` is {v}, not a list of names")),
    };
    let info = DatasetInfo {
        dataset_id: string("dataset_id")?.unwrap_or_default(),
        algorithm_name: string("algorithm_name")?,
        author,
        description: string("description")?,
    };
    let checksum = obj
        .get(CHECKSUM_KEY)
        .map(|v| parse_checksum(v, obj))
        .transpose()?;
    Ok(Metadata {
        env_id,
        env_spec,
        total_episodes,
        total_steps,
        observation_space,
        observation_dtype,
        action_space,
        info,
        checksum,
    })
}
