//! `bco replay`: step an env from an exact state through given actions, for cross-checks
//! against Gymnasium.

use std::io::{BufRead, Write};
use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use bco_envs::{Action, PhysicalState};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Gymnasium env id.
    #[arg(long)]
    env: String,
    /// JSON file: `{"state": [...]}` (classic control, Gymnasium's `env.unwrapped.state`) or
    /// `{"qpos": [...], "qvel": [...]}` (MuJoCo).
    #[arg(long)]
    state: PathBuf,
    /// JSON Lines file: one action per line, an integer (Discrete) or a list of numbers (Box).
    /// Actions after the step that ends the episode are an error naming their line.
    #[arg(long)]
    actions: PathBuf,
}

pub fn run(args: Args) -> Result<()> {
    let mut env = bco_envs::make(&args.env)?;
    let state = read_state(&args.state)?;
    env.set_state(&state).with_context(|| {
        format!(
            "cannot set {} to the state in {}",
            args.env,
            args.state.display()
        )
    })?;
    let file = std::fs::File::open(&args.actions)
        .with_context(|| format!("cannot open the actions file {}", args.actions.display()))?;
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    // The line whose step ended the episode, and how it ended.
    let mut ended: Option<(usize, &str)> = None;
    for (i, line) in std::io::BufReader::new(file).lines().enumerate() {
        let line = line
            .with_context(|| format!("{}: cannot read line {}", args.actions.display(), i + 1))?;
        if line.trim().is_empty() {
            continue;
        }
        if let Some((end, how)) = ended {
            // Stepping on would be stepping a finished episode (Gymnasium warns, and what it
            // returns is undefined): refuse, after the steps that were replayed.
            out.flush()?;
            bail!(
                "{}, line {}: the episode ended ({how}) at the action on line {end}; the \
                 actions from line {} on were not replayed: remove them, or replay them from \
                 a new state",
                args.actions.display(),
                i + 1,
                i + 1
            );
        }
        let action = parse_action(&line)
            .with_context(|| format!("{}, line {}", args.actions.display(), i + 1))?;
        let step = env
            .step(&action)
            .with_context(|| format!("{}, line {}", args.actions.display(), i + 1))?;
        // Observations are float32; printed as the float64 of the same value, every reader
        // (Python's float, NumPy, Rust) gets the exact bits back.
        let obs: Vec<f64> = step.obs.iter().map(|&x| f64::from(x)).collect();
        let record = serde_json::json!({
            "obs": obs,
            "reward": step.reward,
            "terminated": step.terminated,
            "truncated": step.truncated,
        });
        writeln!(out, "{record}")?;
        if step.done() {
            ended = Some((
                i + 1,
                if step.terminated {
                    "terminated"
                } else {
                    "truncated"
                },
            ));
        }
    }
    out.flush()?;
    Ok(())
}

/// Read `{"state": [...]}` or `{"qpos": [...], "qvel": [...]}`, with errors that say which.
pub fn read_state(path: &std::path::Path) -> Result<PhysicalState> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read the state file {}", path.display()))?;
    let value: serde_json::Value = serde_json::from_str(&text)
        .with_context(|| format!("{} is not valid JSON", path.display()))?;
    let numbers = |key: &str| -> Result<Option<Vec<f64>>> {
        match value.get(key) {
            None => Ok(None),
            Some(v) => serde_json::from_value::<Vec<f64>>(v.clone())
                .map(Some)
                .with_context(|| format!("{}: `{key}` must be a list of numbers", path.display())),
        }
    };
    let Some(obj) = value.as_object() else {
        bail!(
            "{}: expected a JSON object such as {{\"state\": [...]}}",
            path.display()
        );
    };
    if let Some(k) = obj
        .keys()
        .find(|k| !["state", "qpos", "qvel"].contains(&k.as_str()))
    {
        bail!(
            "{}: unknown key `{k}`; use {{\"state\": [...]}} or {{\"qpos\": [...], \"qvel\": [...]}}",
            path.display()
        );
    }
    match (numbers("state")?, numbers("qpos")?, numbers("qvel")?) {
        (Some(state), None, None) => Ok(PhysicalState::Classic { state }),
        (None, Some(qpos), Some(qvel)) => Ok(PhysicalState::Mujoco { qpos, qvel }),
        _ => bail!(
            "{}: give either `state` (classic control) or both `qpos` and `qvel` (MuJoCo)",
            path.display()
        ),
    }
}

/// An integer is a discrete action, a list of numbers a continuous one.
pub fn parse_action(line: &str) -> Result<Action> {
    let value: serde_json::Value =
        serde_json::from_str(line).with_context(|| format!("`{line}` is not valid JSON"))?;
    if let Some(a) = value.as_u64() {
        return Ok(Action::Discrete(a as usize));
    }
    if let Some(a) = value.as_i64() {
        bail!("discrete action {a} is negative: use an integer in 0..n");
    }
    if let Some(list) = value.as_array() {
        let values: Option<Vec<f32>> = list.iter().map(|x| x.as_f64().map(|x| x as f32)).collect();
        if let Some(values) = values {
            return Ok(Action::Continuous(values));
        }
    }
    bail!("`{line}` is not an action: write an integer (Discrete) or a list of numbers (Box)")
}
