//! `bco.train`: the experiment `bco train` runs, through the same dispatch
//! ([`bco::experiment::run`]), in a worker thread while the calling thread waits with the GIL
//! released and answers Ctrl-C.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::Duration;

use bco::experiment::{Algo, ExperimentConfig};
use bco::learner::Budget;
use bco_run::{Observer, Row};
use pyo3::exceptions::{PyKeyError, PyKeyboardInterrupt, PyValueError};
use pyo3::prelude::*;

use crate::errors::panic_error;
use crate::to_py;

/// The `--algo` names `bco train` takes.
#[pyfunction]
pub fn algorithms() -> Vec<&'static str> {
    Algo::ALL.iter().map(|a| a.name()).collect()
}

/// What `bco eval --policy NAME` prints: `(episodes, mean, std, min, max, steps)` of a named
/// policy (`random`, `scripted`) on `env`, its noise as `--epsilon` / `--noise-variance`.
/// The rollouts run with the GIL released (a Python env takes it for each call).
#[pyfunction]
#[pyo3(signature = (env, policy, episodes, seed, threads = None, epsilon = None, noise_variance = None))]
#[allow(clippy::too_many_arguments)]
pub fn evaluate(
    py: Python<'_>,
    env: &str,
    policy: &str,
    episodes: usize,
    seed: u64,
    threads: Option<usize>,
    epsilon: Option<f64>,
    noise_variance: Option<f64>,
) -> PyResult<(usize, f64, f64, f64, f64, usize)> {
    crate::guard(|| {
        if episodes == 0 {
            return Err(PyValueError::new_err("episodes must be at least 1"));
        }
        let noise = bco_demos::policy::ActionNoise::from_options(epsilon, noise_variance)
            .map_err(|e| PyValueError::new_err(e.to_string()))?;
        let (env, policy) = (env.to_string(), policy.to_string());
        let s = interruptible_rollouts(py, threads, move |on_episode| {
            bco::normalize::policy_return(&env, &policy, noise, episodes, seed, false, on_episode)
        })?;
        Ok((s.episodes, s.mean, s.std, s.min, s.max, s.steps))
    })
}

/// Rollouts `work` on a pool of `threads` workers (`None`: every core) with the GIL released
/// (see [`wait_interruptibly`]); `work` calls the callback it is given after each episode,
/// which Ctrl-C turns into a stop after the episodes in flight, raised as `KeyboardInterrupt`.
pub(crate) fn interruptible_rollouts<T: Send + 'static>(
    py: Python<'_>,
    threads: Option<usize>,
    work: impl FnOnce(&(dyn Fn(&bco_demos::Episode) + Sync)) -> Result<T, bco::Error> + Send + 'static,
) -> PyResult<T> {
    checked_threads(threads)?;
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    let (result, interrupt) = wait_interruptibly(py, &stop, move || {
        // Unwinds out of the rollouts after the episodes in flight (see `PyObserver::check`).
        let stop_after_episode = |_: &bco_demos::Episode| {
            if flag.load(Ordering::Relaxed) {
                std::panic::resume_unwind(Box::new(Stopped));
            }
        };
        bco_demos::threads::install(threads, || work(&stop_after_episode))
    })?;
    match result {
        Ok(Ok(value)) => Ok(value),
        _ if interrupt.is_some() => {
            Err(interrupt.unwrap_or_else(|| PyKeyboardInterrupt::new_err("interrupted")))
        }
        Ok(Err(e)) => Err(to_py(e)),
        Err(payload) => Err(panic_error(payload.as_ref())),
    }
}

/// `threads=` within [`bco_demos::threads::check`]'s bounds, or a `ValueError` that says them.
pub(crate) fn checked_threads(threads: Option<usize>) -> PyResult<()> {
    match threads {
        Some(n) => bco_demos::threads::check(n)
            .map(|_| ())
            .map_err(|e| PyValueError::new_err(format!("threads={n}: {e}"))),
        None => Ok(()),
    }
}

/// Run `work` on a worker thread while this one waits with the GIL released, waking every
/// 100 ms to let Python run its signal handlers: Ctrl-C there sets `stop` (which `work`
/// answers by stopping soon) and is returned beside `work`'s outcome (a panic as its payload).
///
/// Returns only once the worker has ended, its thread-local destructors included: a worker
/// that made or stepped a Python env releases its Python thread state there (bco-gym's
/// interpreter), which takes the GIL. Returned before, a caller that then exits would
/// finalize the interpreter under that release, and the process dies of it at exit.
fn wait_interruptibly<T: Send + 'static>(
    py: Python<'_>,
    stop: &AtomicBool,
    work: impl FnOnce() -> T + Send + 'static,
) -> PyResult<(std::thread::Result<T>, Option<PyErr>)> {
    let done = Arc::new((Mutex::new(None), Condvar::new()));
    let worker = {
        let done = done.clone();
        std::thread::Builder::new()
            .name("bco-worker".into())
            .spawn(move || {
                let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(work));
                let (slot, signal) = &*done;
                *slot.lock().unwrap_or_else(|p| p.into_inner()) = Some(result);
                signal.notify_all();
            })
            .map_err(|e| PyValueError::new_err(format!("cannot start a thread: {e}")))?
    };
    let mut interrupt: Option<PyErr> = None;
    loop {
        let finished = py.detach(|| {
            let (slot, signal) = &*done;
            let guard = slot.lock().unwrap_or_else(|p| p.into_inner());
            let (mut guard, _) = signal
                .wait_timeout_while(guard, Duration::from_millis(100), |r| r.is_none())
                .unwrap_or_else(|p| p.into_inner());
            guard.take()
        });
        if let Some(result) = finished {
            // With the GIL released: the worker's last act may be to take it. Its outcome is
            // already in hand; `join` has nothing more to say.
            let _ = py.detach(|| worker.join());
            return Ok((result, interrupt));
        }
        if let Err(e) = py.check_signals() {
            stop.store(true, Ordering::Relaxed);
            interrupt.get_or_insert(e);
        }
    }
}

/// A run directory's `config.toml` as JSON text (for `bco.Run.config`).
#[pyfunction]
pub fn read_config(path: PathBuf) -> PyResult<String> {
    crate::guard(|| {
        let text = std::fs::read_to_string(&path).map_err(|e| {
            pyo3::exceptions::PyFileNotFoundError::new_err(format!(
                "{}: {e}; is this a bco run directory?",
                path.display()
            ))
        })?;
        let value: toml::Value = toml::from_str(&text)
            .map_err(|e| PyValueError::new_err(format!("{}: {e}", path.display())))?;
        serde_json::to_string(&value).map_err(|e| PyValueError::new_err(e.to_string()))
    })
}

/// Stops the run when Ctrl-C was pressed; prints each finished iteration when `verbose`.
struct PyObserver {
    stop: Arc<AtomicBool>,
    verbose: u8,
}

/// Unwound from an observer call to stop a learner between two of its commits.
struct Stopped;

impl PyObserver {
    /// Learners poll for interruption only when they commit an iteration, which can be
    /// minutes apart; the observer hears from them every network-fit epoch and at every phase
    /// of an iteration. Unwinding from there stops the run within about a second, and is as
    /// safe as the kill at any instant that the crash tests prove resumable (the run directory
    /// holds only committed state); the run directory's lock is released on the way out.
    fn check(&self) {
        if self.stop.load(Ordering::Relaxed) {
            std::panic::resume_unwind(Box::new(Stopped));
        }
    }
}

impl Observer for PyObserver {
    fn committed(&mut self, row: &dyn Row) -> Result<(), bco::Error> {
        if self.verbose > 0 {
            eprintln!("{}", row.describe());
        }
        if self.stop.load(Ordering::Relaxed) {
            return Err(bco::Error::Interrupted(row.env_steps()));
        }
        Ok(())
    }

    fn status(&mut self, message: &str) {
        if self.verbose > 1 {
            eprintln!("{message}");
        }
        self.check();
    }

    fn epoch(&mut self, _what: &str, _progress: &bco_nn::EpochProgress) {
        self.check();
    }

    fn interrupted(&mut self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }
}

/// Merge `user` into `base`, table by table.
fn merge(base: &mut toml::Table, user: toml::Table) {
    for (key, value) in user {
        match (base.get_mut(&key), value) {
            (Some(toml::Value::Table(b)), toml::Value::Table(u)) => merge(b, u),
            (_, value) => {
                base.insert(key, value);
            }
        }
    }
}

/// The first key of `user` that `resolved` does not have (a key the chosen learner ignores).
fn unused_key(user: &toml::Table, resolved: &toml::Table, prefix: &str) -> Option<String> {
    for (key, value) in user {
        let name = format!("{prefix}{key}");
        match (resolved.get(key), value) {
            (None, _) => return Some(name),
            (Some(toml::Value::Table(r)), toml::Value::Table(u)) => {
                if let Some(k) = unused_key(u, r, &format!("{name}.")) {
                    return Some(k);
                }
            }
            _ => {}
        }
    }
    None
}

/// serde's "unknown field `x`, expected one of `a`, `b`" for the config merged from `user`,
/// said of the user's own dotted key (`bco_star.max_iteratons`), not of a line of the merged
/// TOML text, which the caller never wrote.
fn named_unknown_key(e: &bco::Error, user: &toml::Table) -> Option<PyErr> {
    let why = e.to_string();
    let (_, rest) = why.split_once("unknown field `")?;
    let (field, rest) = rest.split_once('`')?;
    let expected = rest
        .split_once("expected ")
        .map(|(_, x)| x.lines().next().unwrap_or_default().trim().to_string());
    let key = key_named(user, field, "")?;
    let section = key.rsplit_once('.').map_or("the top level", |(s, _)| s);
    Some(PyKeyError::new_err(match expected {
        Some(x) => format!("config key `{key}` is not a key of {section}: expected {x}"),
        None => format!("config key `{key}` is not a key of {section}"),
    }))
}

/// A `config` the learner cannot read: another learner's section is a key it does not take
/// (`KeyError`), anything else a bad value or type (`ValueError`); never the
/// `FileNotFoundError` of a config file, which a dict is not.
fn config_error(e: bco::Error) -> PyErr {
    match e {
        bco::Error::Run { why, .. } if why.contains(" section, but algo") => {
            PyKeyError::new_err(format!("config: {why}"))
        }
        bco::Error::Run { why, .. } => PyValueError::new_err(format!("config: {why}")),
        e => to_py(e),
    }
}

/// The dotted path of a key of `table` named `name`, at any depth: a value's, or a section's
/// (`bco_star.semi_supervised.mixmatch = {}`).
fn key_named(table: &toml::Table, name: &str, prefix: &str) -> Option<String> {
    table.iter().find_map(|(key, value)| {
        let path = format!("{prefix}{key}");
        match value {
            _ if key == name => Some(path),
            toml::Value::Table(t) => key_named(t, name, &format!("{path}.")),
            _ => None,
        }
    })
}

/// The experiment `bco train` would run with these flags, then `config` (the TOML layout of
/// `bco run`'s files, as a JSON object) merged over it.
#[allow(clippy::too_many_arguments)]
fn experiment(
    algo: &str,
    env: &str,
    demos: &Path,
    labeled: usize,
    seed: u64,
    config: Option<&str>,
    budget: (Option<usize>, Option<usize>),
    demonstrations: Option<usize>,
    expert: &str,
    expert_epsilon: Option<f64>,
    eval_episodes: Option<usize>,
    threads: Option<usize>,
) -> PyResult<ExperimentConfig> {
    let algo: Algo = algo.parse().map_err(to_py)?;
    bco::setup::check_seed(seed).map_err(to_py)?;
    let mut c = ExperimentConfig::new(algo, env, demos, labeled, seed);
    c.demonstrations = demonstrations;
    c.threads = threads;
    c.normalization.expert = expert.to_string();
    c.normalization.epsilon = expert_epsilon;
    if let Some(n) = eval_episodes {
        c.learner_mut().set_eval_episodes(n);
    }
    let (steps, max_iterations) = budget;
    if let Some(n) = steps {
        c.learner_mut()
            .set_budget(Budget::EnvSteps(n))
            .map_err(to_py)?;
    }
    if let Some(n) = max_iterations {
        c.learner_mut()
            .set_budget(Budget::Iterations(n))
            .map_err(to_py)?;
    }
    let Some(json) = config else {
        return Ok(c);
    };
    let user: serde_json::Value = serde_json::from_str(json)
        .map_err(|e| PyValueError::new_err(format!("config is not a JSON object: {e}")))?;
    let user: toml::Table = toml::Table::try_from(user).map_err(|e| {
        PyValueError::new_err(format!(
            "config must be a dict of TOML values (no None): {e}"
        ))
    })?;
    let mut merged: toml::Table = toml::from_str(&c.to_toml())
        .map_err(|e| PyValueError::new_err(format!("internal: {e}")))?;
    merge(&mut merged, user.clone());
    let text = toml::to_string(&merged).map_err(|e| PyValueError::new_err(e.to_string()))?;
    let c = ExperimentConfig::from_toml(&text, Path::new("config"))
        .map_err(|e| named_unknown_key(&e, &user).unwrap_or_else(|| config_error(e)))?;
    // A keyword and `config` that set the same thing must agree: neither wins in silence.
    let disagree = |keyword: String, config: String| {
        Err(PyValueError::new_err(format!(
            "{keyword} and config's {config} disagree: give the value once, as the keyword or \
             in config"
        )))
    };
    let budget = c.learner().budget();
    let in_config = match budget {
        Some(Budget::Iterations(n)) => format!("max_iterations = {n}"),
        Some(Budget::EnvSteps(n)) => format!("total_steps = {n}"),
        None => "budget (none: one iteration)".to_string(),
    };
    if let Some(n) = steps
        && budget != Some(Budget::EnvSteps(n))
    {
        return disagree(format!("steps={n}"), in_config);
    }
    if let Some(n) = max_iterations
        && budget != Some(Budget::Iterations(n))
    {
        return disagree(format!("max_iterations={n}"), in_config);
    }
    if let Some(n) = eval_episodes
        && c.learner().eval_episodes() != n
    {
        let got = c.learner().eval_episodes();
        return disagree(
            format!("eval_episodes={n}"),
            format!("eval_episodes = {got}"),
        );
    }
    if demonstrations.is_some() && c.demonstrations != demonstrations {
        return disagree(
            format!("demonstrations={demonstrations:?}"),
            format!("demonstrations = {:?}", c.demonstrations),
        );
    }
    if threads.is_some() && c.threads != threads {
        return disagree(
            format!("threads={threads:?}"),
            format!("threads = {:?}", c.threads),
        );
    }
    if expert_epsilon.is_some() && c.normalization.epsilon != expert_epsilon {
        return disagree(
            format!("expert_epsilon={expert_epsilon:?}"),
            format!("normalization.epsilon = {:?}", c.normalization.epsilon),
        );
    }
    let resolved: toml::Table = toml::from_str(&c.to_toml())
        .map_err(|e| PyValueError::new_err(format!("internal: {e}")))?;
    if let Some(key) = unused_key(&user, &resolved, "") {
        return Err(PyKeyError::new_err(format!(
            "config key `{key}` is not used by {}: see the config.toml of a {} run (or bco train \
             --algo {} --dry-run) for the keys it takes",
            c.algo, c.algo, c.algo
        )));
    }
    Ok(c)
}

/// Run (or resume) one experiment in `out` and return the run directory; see `bco.train`.
#[pyfunction]
#[pyo3(signature = (algo, env, demos, out, labeled = 1, seed = 0, config = None, *,
    demonstrations = None, expert = "demos", expert_epsilon = None, eval_episodes = None,
    steps = None, max_iterations = None, threads = None, tensorboard = true, verbose = 1,
    dry_run = false))]
#[allow(clippy::too_many_arguments)]
pub fn train(
    py: Python<'_>,
    algo: &str,
    env: &str,
    demos: PathBuf,
    out: PathBuf,
    labeled: usize,
    seed: u64,
    config: Option<&str>,
    demonstrations: Option<usize>,
    expert: &str,
    expert_epsilon: Option<f64>,
    eval_episodes: Option<usize>,
    steps: Option<usize>,
    max_iterations: Option<usize>,
    threads: Option<usize>,
    tensorboard: bool,
    verbose: u8,
    dry_run: bool,
) -> PyResult<(PathBuf, Option<String>, String)> {
    crate::guard(|| {
        let mut config = experiment(
            algo,
            env,
            &demos,
            labeled,
            seed,
            config,
            (steps, max_iterations),
            demonstrations,
            expert,
            expert_epsilon,
            eval_episodes,
            threads,
        )?;
        // Off where either the keyword or `config` turns it off.
        config.tensorboard &= tensorboard;
        let note = config.rounding_note();
        let text = config.to_toml();
        if dry_run {
            return Ok((out, note, text));
        }
        config.validate().map_err(to_py)?;
        let stop = Arc::new(AtomicBool::new(false));
        let (flag, run_dir) = (stop.clone(), out.clone());
        let (result, interrupt) = wait_interruptibly(py, &stop, move || {
            let mut observer = PyObserver {
                stop: flag,
                verbose,
            };
            bco::experiment::run(&config, &run_dir, &mut observer).map(|_| ())
        })?;
        match result {
            Ok(Ok(())) => Ok((out, note, text)),
            Ok(Err(bco::Error::Interrupted(_))) | Err(_) if interrupt.is_some() => {
                Err(interrupt.unwrap_or_else(|| PyKeyboardInterrupt::new_err("interrupted")))
            }
            Ok(Err(e)) => Err(to_py(e)),
            Err(payload) if payload.is::<Stopped>() => {
                Err(PyKeyboardInterrupt::new_err("interrupted"))
            }
            Err(payload) => Err(panic_error(payload.as_ref())),
        }
    })
}
