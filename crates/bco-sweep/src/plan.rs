//! A sweep file expanded into its runs: each run's coordinates, resolved config and folder.
//!
//! The expansion is deterministic: the same file gives the same runs, in the same order, with
//! the same folders, on every machine; a run's index is its place in that order (what a Slurm
//! array task is given).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use bco::experiment::{self, Algo, ExperimentConfig};
use bco::learner::{Budget, section_name};

use crate::SweepError;
use crate::spec::{Experiment, SweepFile, leaves};
use bco::collect::Collect;

/// The planned sweep.
#[derive(Clone, Debug)]
pub struct Plan {
    /// The sweep file, as given.
    pub file: PathBuf,
    pub root: PathBuf,
    pub title: Option<String>,
    pub inputs: Vec<PlannedInput>,
    pub runs: Vec<PlannedRun>,
}

/// An input: made once, before the runs.
#[derive(Clone, Debug)]
pub struct PlannedInput {
    pub name: String,
    /// Its folder (under the root).
    pub out: PathBuf,
    pub collect: Collect,
}

/// One run of the sweep.
#[derive(Clone, Debug)]
pub struct PlannedRun {
    /// Its place in the plan (a Slurm array task's index).
    pub index: usize,
    /// Its folder under the root (`bco-star-k1-seed0`).
    pub name: String,
    /// `root/name`.
    pub dir: PathBuf,
    pub experiment: String,
    /// The base config file.
    pub base: PathBuf,
    /// The axis values that make this run, in the order crossed.
    pub coordinates: Vec<(String, toml::Value)>,
    /// The resolved config it runs.
    pub config: ExperimentConfig,
}

impl PlannedRun {
    /// The learner's budget, for a person: `5 iterations`, `1000000 env steps`, `one fit`.
    pub fn budget(&self) -> String {
        let learner = self.config.learner();
        let budget = match learner.budget() {
            Some(Budget::Iterations(n)) => {
                format!("{n} iteration{}", if n == 1 { "" } else { "s" })
            }
            Some(Budget::EnvSteps(n)) => format!("{n} env steps"),
            None => "one fit".into(),
        };
        format!("{budget}, {} eval episodes", learner.eval_episodes())
    }

    /// The coordinates as `key=value` pairs.
    pub fn describe_coordinates(&self) -> String {
        self.coordinates
            .iter()
            .map(|(k, v)| format!("{k}={}", show(v)))
            .collect::<Vec<_>>()
            .join(" ")
    }
}

impl Plan {
    /// Read and expand a sweep file; every run's config is resolved and validated, so a bad
    /// key or value is refused before anything runs.
    pub fn load(path: &Path) -> Result<Self, SweepError> {
        let text = std::fs::read_to_string(path).map_err(|e| SweepError::Read {
            path: path.to_path_buf(),
            why: e.to_string(),
        })?;
        Self::from_toml(&text, path)
    }

    /// Expand a sweep file's text (`path` names it in errors).
    pub fn from_toml(text: &str, path: &Path) -> Result<Self, SweepError> {
        let file: SweepFile = toml::from_str(text)
            .map_err(|e| SweepError::invalid(path, format!("invalid sweep file: {e}")))?;
        expand(file, path)
    }

    /// The sweep's own folder (`root/sweep`).
    pub fn sweep_dir(&self) -> PathBuf {
        self.root.join(crate::SWEEP_DIR)
    }

    /// The run with this index, or an error naming the range.
    pub fn run(&self, index: usize) -> Result<&PlannedRun, SweepError> {
        self.runs.get(index).ok_or_else(|| {
            SweepError::invalid(
                &self.file,
                format!(
                    "has no run {index}: its runs are 0 to {} (`bco sweep plan` lists them)",
                    self.runs.len().saturating_sub(1)
                ),
            )
        })
    }

    /// The run directories, in plan order.
    pub fn dirs(&self) -> Vec<PathBuf> {
        self.runs.iter().map(|r| r.dir.clone()).collect()
    }
}

/// Keys an axis may have beside config keys.
const CONFIG_AXIS: &str = "config";
const ALGO: &str = "algo";

/// The most runs one sweep file plans (each is a run directory and a line of its plan).
pub const MAX_RUNS: usize = 100_000;

fn expand(file: SweepFile, path: &Path) -> Result<Plan, SweepError> {
    let bad = |why: String| SweepError::invalid(path, why);
    if file.experiments.is_empty() {
        return Err(bad(
            "has no [[experiment]]: add at least one (name, config, axes)".into(),
        ));
    }
    if file.root.as_os_str().is_empty() {
        return Err(bad("`root` is empty: name the folder the runs go to".into()));
    }
    let mut inputs: Vec<PlannedInput> = Vec::new();
    for input in &file.inputs {
        if inputs.iter().any(|i| i.name == input.name) {
            return Err(bad(format!(
                "input `{}` is defined twice: give each [[input]] its own name",
                input.name
            )));
        }
        let rel = input
            .out
            .clone()
            .unwrap_or_else(|| PathBuf::from(&input.name));
        check_relative(&rel).map_err(|why| bad(format!("input `{}`: out {why}", input.name)))?;
        inputs.push(PlannedInput {
            name: input.name.clone(),
            out: file.root.join(rel),
            collect: input.collect.clone(),
        });
    }
    let mut names = std::collections::HashSet::new();
    let mut runs: Vec<PlannedRun> = Vec::new();
    let mut bases: BTreeMap<PathBuf, toml::Table> = BTreeMap::new();
    for exp in &file.experiments {
        if !names.insert(exp.name.clone()) {
            return Err(bad(format!(
                "experiment `{}` is defined twice: give each [[experiment]] its own name",
                exp.name
            )));
        }
        let ctx = |why: String| bad(format!("experiment `{}`: {why}", exp.name));
        let axes = axes_of(&file, exp).map_err(ctx)?;
        let set = set_of(&file, exp);
        let demos = match &exp.demos {
            None => None,
            Some(name) => match inputs.iter().find(|i| &i.name == name) {
                Some(i) => Some(i.out.clone()),
                None => {
                    return Err(ctx(format!(
                        "demos = \"{name}\" names no [[input]] (inputs: {})",
                        if inputs.is_empty() {
                            "none".to_string()
                        } else {
                            inputs
                                .iter()
                                .map(|i| i.name.as_str())
                                .collect::<Vec<_>>()
                                .join(", ")
                        }
                    )));
                }
            },
        };
        let has_config_axis = axes.iter().any(|(k, _)| k == CONFIG_AXIS);
        match (&exp.config, has_config_axis) {
            (None, false) => {
                return Err(ctx(
                    "has no base config: set `config = \"configs/NAME.toml\"` or a `config` axis"
                        .into(),
                ));
            }
            (Some(_), true) => {
                return Err(ctx("has both `config` and a `config` axis: keep one".into()));
            }
            _ => {}
        }
        let template = exp
            .run
            .clone()
            .or_else(|| file.run.clone())
            .unwrap_or_else(|| default_template(&axes));
        // Counted before the grid is made: a grid of millions is refused, not built.
        let count = axes
            .iter()
            .try_fold(1usize, |n, (_, values)| n.checked_mul(values.len()))
            .and_then(|n| n.checked_add(runs.len()))
            .filter(|&n| n <= MAX_RUNS);
        if count.is_none() {
            let sizes: Vec<String> = axes.iter().map(|(_, v)| v.len().to_string()).collect();
            return Err(ctx(format!(
                "its axes make {} runs, which with the sweep's other experiments is past the \
                 limit of {MAX_RUNS} runs one sweep plans; split the grid into several sweep files",
                sizes.join(" x ")
            )));
        }
        for coordinates in cross(&axes) {
            let base = match coordinates.iter().find(|(k, _)| k == CONFIG_AXIS) {
                Some((_, toml::Value::String(s))) => PathBuf::from(s),
                Some((_, other)) => {
                    return Err(ctx(format!(
                        "the `config` axis holds {other}: give config files as strings"
                    )));
                }
                None => exp.config.clone().unwrap_or_default(),
            };
            if !bases.contains_key(&base) {
                let text = std::fs::read_to_string(&base).map_err(|e| {
                    ctx(format!(
                        "cannot read the base config {} ({e}); paths are relative to the \
                         working directory",
                        base.display()
                    ))
                })?;
                let table: toml::Table = toml::from_str(&text)
                    .map_err(|e| ctx(format!("{}: invalid config: {e}", base.display())))?;
                bases.insert(base.clone(), table);
            }
            let config = configure(&bases[&base], &base, &set, &coordinates, demos.as_deref())
                .map_err(|why| {
                    ctx(format!(
                        "run {}: {why}",
                        if coordinates.is_empty() {
                            "without axes".to_string()
                        } else {
                            coordinates
                                .iter()
                                .map(|(k, v)| format!("{k}={}", show(v)))
                                .collect::<Vec<_>>()
                                .join(" ")
                        }
                    ))
                })?;
            let name = render(&template, exp, &base, &config).map_err(ctx)?;
            let coordinates: Vec<(String, toml::Value)> = coordinates.into_iter().collect();
            runs.push(PlannedRun {
                index: runs.len(),
                dir: file.root.join(&name),
                name,
                experiment: exp.name.clone(),
                base,
                coordinates,
                config,
            });
        }
    }
    for (i, a) in runs.iter().enumerate() {
        if let Some(b) = runs[..i].iter().find(|b| b.name == a.name) {
            return Err(bad(format!(
                "runs {} ({}: {}) and {} ({}: {}) both go to {}: put the axis that tells them \
                 apart into the `run` template (e.g. \"{{algo}}-k{{labeled}}-{{KEY}}-seed{{seed}}\")",
                b.index,
                b.experiment,
                b.describe_coordinates(),
                a.index,
                a.experiment,
                a.describe_coordinates(),
                a.dir.display()
            )));
        }
        if let Some(input) = inputs.iter().find(|inp| inp.out == a.dir) {
            return Err(bad(format!(
                "run {} goes to {}, the folder of input `{}`: rename one",
                a.index,
                a.dir.display(),
                input.name
            )));
        }
    }
    Ok(Plan {
        file: path.to_path_buf(),
        root: file.root,
        title: file.title,
        inputs,
        runs,
    })
}

/// The experiment's axes (its own first, then the sweep's not overridden), each a non-empty
/// list.
fn axes_of(file: &SweepFile, exp: &Experiment) -> Result<Vec<(String, Vec<toml::Value>)>, String> {
    let own = leaves(&exp.axes);
    let mut all: Vec<(String, toml::Value)> = own.clone();
    for (k, v) in leaves(&file.axes) {
        if !own.iter().any(|(o, _)| *o == k) {
            all.push((k, v));
        }
    }
    all.into_iter()
        .map(|(key, value)| match value {
            toml::Value::Array(values) if values.is_empty() => Err(format!(
                "axis `{key}` is empty: give it at least one value, or remove it"
            )),
            toml::Value::Array(values) => {
                let mut seen: Vec<&toml::Value> = Vec::new();
                for v in &values {
                    if seen.contains(&v) {
                        return Err(format!(
                            "axis `{key}` has {} twice: each value once",
                            show(v)
                        ));
                    }
                    seen.push(v);
                }
                Ok((key, values))
            }
            other => Err(format!(
                "axis `{key}` is {}, not a list: write `{key} = [{}]`",
                other.type_str(),
                show(&other)
            )),
        })
        .collect()
}

/// The keys set in every run: the sweep's, then the experiment's (which win).
fn set_of(file: &SweepFile, exp: &Experiment) -> Vec<(String, toml::Value)> {
    let own = leaves(&exp.set);
    let mut all: Vec<(String, toml::Value)> = leaves(&file.set)
        .into_iter()
        .filter(|(k, _)| !own.iter().any(|(o, _)| o == k))
        .collect();
    all.extend(own);
    all
}

/// The cartesian product, the last axis varying fastest.
fn cross(axes: &[(String, Vec<toml::Value>)]) -> Vec<Vec<(String, toml::Value)>> {
    let mut out: Vec<Vec<(String, toml::Value)>> = vec![Vec::new()];
    for (key, values) in axes {
        out = out
            .into_iter()
            .flat_map(|prefix| {
                values.iter().map(move |v| {
                    let mut c = prefix.clone();
                    c.push((key.clone(), v.clone()));
                    c
                })
            })
            .collect();
    }
    out
}

/// `{experiment}/{algo}-k{labeled}`, a `-<last key segment>{key}` per other axis,
/// `-{config}` for a config axis, then `-seed{seed}`.
fn default_template(axes: &[(String, Vec<toml::Value>)]) -> String {
    let mut t = "{experiment}/{algo}-k{labeled}".to_string();
    for (key, _) in axes {
        match key.as_str() {
            "algo" | "labeled" | "seed" => {}
            CONFIG_AXIS => t.push_str("-{config}"),
            k => {
                let last = k.rsplit('.').next().unwrap_or(k);
                t.push_str(&format!("-{last}{{{k}}}"));
            }
        }
    }
    t.push_str("-seed{seed}");
    t
}

/// The base config with `algo` (if given), resolved, then with the inputs, the set keys and
/// the coordinates; resolved and validated again. Every key given must be in the result: a
/// key of another learner's section (dropped on resolving) is an error, not a no-op.
fn configure(
    base: &toml::Table,
    base_path: &Path,
    set: &[(String, toml::Value)],
    coordinates: &[(String, toml::Value)],
    demos: Option<&Path>,
) -> Result<ExperimentConfig, String> {
    let given: Vec<&(String, toml::Value)> = set
        .iter()
        .filter(|(k, _)| !coordinates.iter().any(|(c, _)| c == k))
        .chain(coordinates.iter())
        .filter(|(k, _)| k != CONFIG_AXIS)
        .collect();
    let mut table = base.clone();
    if let Some((_, algo)) = given.iter().find(|(k, _)| k == ALGO) {
        table.insert(ALGO.into(), algo.clone());
        // The base config's learner section is for the learner the sweep's `algo` replaces:
        // dropped, where `bco run` refuses a section of another learner.
        if let Some(new) = algo.as_str().and_then(|a| a.parse::<Algo>().ok()) {
            for other in Algo::ALL.iter().filter(|a| **a != new) {
                table.remove(&section_name(other.name()));
            }
        }
    }
    let parse = |table: &toml::Table| -> Result<ExperimentConfig, String> {
        let text = toml::to_string(table).map_err(|e| e.to_string())?;
        ExperimentConfig::from_toml(&text, base_path).map_err(|e| e.to_string())
    };
    let resolved = parse(&table)?;
    let mut table: toml::Table = toml::from_str(&resolved.to_toml()).map_err(|e| e.to_string())?;
    if let Some(demos) = demos {
        table.insert(
            "demos".into(),
            toml::Value::String(demos.display().to_string()),
        );
    }
    let not_a_key = |key: &str, algo: Algo| {
        format!(
            "`{key}` is not a key of the resolved {algo} config (a section of another learner, \
             or a misspelling): see `bco train --algo {algo} --dry-run` for its keys"
        )
    };
    for (key, value) in &given {
        if key == ALGO {
            continue;
        }
        let section = key.split('.').next().unwrap_or(key);
        let others = Algo::ALL.iter().filter(|a| **a != resolved.algo);
        if others.map(|a| section_name(a.name())).any(|s| s == section) {
            return Err(not_a_key(key, resolved.algo));
        }
        set_dotted(&mut table, key, value.clone())?;
    }
    let config = parse(&table)?;
    let back: toml::Table = toml::from_str(&config.to_toml()).map_err(|e| e.to_string())?;
    for (key, _) in &given {
        if get_dotted(&back, key).is_none() {
            return Err(not_a_key(key, config.algo));
        }
    }
    config.validate().map_err(|e| e.to_string())?;
    Ok(config)
}

fn set_dotted(table: &mut toml::Table, key: &str, value: toml::Value) -> Result<(), String> {
    let mut parts: Vec<&str> = key.split('.').collect();
    let last = parts.pop().unwrap_or(key);
    let mut at = table;
    let mut walked = String::new();
    for part in parts {
        if !walked.is_empty() {
            walked.push('.');
        }
        walked.push_str(part);
        let entry = at
            .entry(part.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        at = match entry {
            toml::Value::Table(t) => t,
            other => {
                return Err(format!(
                    "cannot set `{key}`: `{walked}` is {}, not a section",
                    other.type_str()
                ));
            }
        };
    }
    at.insert(last.to_string(), value);
    Ok(())
}

fn get_dotted<'a>(table: &'a toml::Table, key: &str) -> Option<&'a toml::Value> {
    let mut parts = key.split('.');
    let mut value = table.get(parts.next()?)?;
    for part in parts {
        value = value.as_table()?.get(part)?;
    }
    Some(value)
}

/// A value as a person (and a folder name) reads it: strings bare, lists joined by `x`.
pub(crate) fn show(value: &toml::Value) -> String {
    match value {
        toml::Value::String(s) => s.clone(),
        toml::Value::Array(a) => a.iter().map(show).collect::<Vec<_>>().join("x"),
        other => other.to_string(),
    }
}

/// The run template with its `{key}`s filled in from the resolved config.
fn render(
    template: &str,
    exp: &Experiment,
    base: &Path,
    config: &ExperimentConfig,
) -> Result<String, String> {
    let table: toml::Table = toml::from_str(&config.to_toml()).map_err(|e| e.to_string())?;
    let mut out = String::new();
    let mut rest = template;
    while let Some(open) = rest.find('{') {
        out.push_str(&rest[..open]);
        let close = rest[open..]
            .find('}')
            .ok_or_else(|| format!("run template `{template}` has a `{{` without its `}}`"))?
            + open;
        let key = &rest[open + 1..close];
        let value = match key {
            "experiment" => exp.name.clone(),
            CONFIG_AXIS => base
                .file_stem()
                .map_or_else(String::new, |s| s.to_string_lossy().into_owned()),
            k => show(get_dotted(&table, k).ok_or_else(|| {
                format!(
                    "run template `{template}` names `{{{k}}}`, which the resolved {} config \
                     lacks: use `{{experiment}}`, `{{config}}` or one of its keys",
                    config.algo
                )
            })?),
        };
        out.extend(value.chars().map(|c| {
            if c.is_ascii_alphanumeric() || "._-+".contains(c) {
                c
            } else {
                '_'
            }
        }));
        rest = &rest[close + 1..];
    }
    out.push_str(rest);
    check_relative(Path::new(&out)).map_err(|why| format!("run folder `{out}` {why}"))?;
    Ok(out)
}

/// A folder under the root: relative, no `..`, not empty.
fn check_relative(path: &Path) -> Result<(), String> {
    use std::path::Component;
    if path.as_os_str().is_empty() {
        return Err("is empty".into());
    }
    if path
        .components()
        .any(|c| !matches!(c, Component::Normal(_)))
    {
        return Err(
            "must be a plain relative path under the root (no `/` at the start, no `..`)".into(),
        );
    }
    Ok(())
}

/// The comparable text of a config: what `bco run` compares on resume (not `threads`).
pub fn comparable(config: &ExperimentConfig) -> String {
    experiment::comparable(config)
}

#[cfg(test)]
mod size_tests {
    use super::*;

    /// A grid past [`MAX_RUNS`] is refused by its size before it is built (once, a 10^6-run
    /// grid took minutes and 2.4 GB to plan), naming the axes' sizes.
    #[test]
    fn a_grid_past_the_run_limit_is_refused_before_it_is_built() {
        let seeds: Vec<String> = (0..1000).map(|s| s.to_string()).collect();
        let text = format!(
            "root = \"runs/huge\"\n[axes]\nseed = [{0}]\nbco_star.eval_episodes = [{0}]\n\
             [[experiment]]\nname = \"e\"\nconfig = \"configs/mountaincar-demo.toml\"\n",
            seeds.join(", ")
        );
        let e = Plan::from_toml(&text, Path::new("huge.toml"))
            .expect_err("refused")
            .to_string();
        assert!(
            e.contains("1000 x 1000") && e.contains("limit of 100000 runs"),
            "{e}"
        );
    }
}
