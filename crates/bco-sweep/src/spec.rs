//! The sweep file as written: every key checked (an unknown key is an error naming it).
//!
//! ```toml
//! root = "runs/sweeps/mountaincar"        # where the runs go (relative to the working directory)
//! title = "MountainCar-v0: BCO* and BC"    # the report's plot title (default: the env ids)
//! run = "{algo}-k{labeled}-seed{seed}"     # run folder under root (default below)
//!
//! [[input]]                                # made once, before any run: `bco demos collect`
//! name = "demos"                           # its folder: root/demos (or `out`, under root)
//! collect = { env = "MountainCar-v0", expert = "scripted", epsilon = 0.01, episodes = 30 }
//!
//! [axes]                                   # crossed in every experiment (after its own axes)
//! seed = [0, 1, 2]
//!
//! [[experiment]]
//! name = "bco-star"
//! config = "configs/mountaincar-paper.toml"  # a `bco run` config (or a `config` axis)
//! demos = "demos"                          # its `demos`: the input of that name
//! set = { "bco_star.max_iterations" = 5 }  # any config key, dotted
//! axes = { labeled = [1, 2, 5] }           # `algo`, `config` or any config key, dotted
//! ```

use std::path::PathBuf;

use bco::collect::Collect;
use serde::Deserialize;

/// A sweep file.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepFile {
    /// The output root: run folders, inputs and the sweep's own files (`root/sweep/`) go here.
    pub root: PathBuf,
    /// The report's plot title (default: the env ids).
    pub title: Option<String>,
    /// The run folder template for every experiment (see [`Experiment::run`]).
    pub run: Option<String>,
    /// Inputs the runs share, made once before them.
    #[serde(default, rename = "input")]
    pub inputs: Vec<Input>,
    /// Config keys set in every experiment (an experiment's own `set` wins).
    #[serde(default)]
    pub set: toml::Table,
    /// Axes crossed in every experiment, after its own (an experiment's axis of the same key
    /// replaces it).
    #[serde(default)]
    pub axes: toml::Table,
    /// The experiments, in the order the plan and the report list them.
    #[serde(default, rename = "experiment")]
    pub experiments: Vec<Experiment>,
}

/// An input the runs share: a dataset of demonstrations, collected once.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Input {
    /// The name experiments refer to it by (`demos = "NAME"`).
    pub name: String,
    /// Its folder, under the root (default: the name).
    pub out: Option<PathBuf>,
    /// What records it, as `bco demos collect` would ([`bco::collect::Collect`]).
    pub collect: Collect,
}

/// One experiment: a base config and the axes crossed over it.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Experiment {
    /// Its name (`{experiment}` in run templates).
    pub name: String,
    /// The base config: a `bco run` TOML file (or a `config` axis of several).
    pub config: Option<PathBuf>,
    /// The input whose folder is the config's `demos`.
    pub demos: Option<String>,
    /// The run folder under the root, from the run's coordinates: `{experiment}`, `{config}`
    /// (the base config's file stem) or any key of the resolved config (`{algo}`,
    /// `{labeled}`, `{seed}`, `{bco.pre_demo_steps}`). Default:
    /// `{experiment}/{algo}-k{labeled}[-<key><value> per other axis]-seed{seed}`.
    pub run: Option<String>,
    /// Config keys set in every run of this experiment, dotted (`bco_star.max_iterations`).
    #[serde(default)]
    pub set: toml::Table,
    /// The axes: key (dotted, or `algo`, or `config`) to a list of values.
    #[serde(default)]
    pub axes: toml::Table,
}

/// Leaves of a table with dotted keys: `{a = {b = 1}, "c.d" = 2}` gives `a.b = 1`, `c.d = 2`.
/// A table value is walked into; anything else (arrays too) is a leaf.
pub(crate) fn leaves(table: &toml::Table) -> Vec<(String, toml::Value)> {
    let mut out = Vec::new();
    fn walk(prefix: &str, table: &toml::Table, out: &mut Vec<(String, toml::Value)>) {
        for (key, value) in table {
            let key = if prefix.is_empty() {
                key.clone()
            } else {
                format!("{prefix}.{key}")
            };
            match value {
                toml::Value::Table(t) => walk(&key, t, out),
                v => out.push((key, v.clone())),
            }
        }
    }
    walk("", table, &mut out);
    out
}
