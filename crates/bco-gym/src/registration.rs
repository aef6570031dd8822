//! Python env makers as bco registrations, and the resolver of `py:` ids.

use bco_envs::{Env, EnvError, EnvFactory, PYTHON_PREFIX, Registration};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::env::GymEnv;
use crate::error::{foreign, repr, unusable};
use crate::interpreter::{attach, embed};

/// Makes [`GymEnv`]s by calling a Python callable (`gymnasium.make` of an id, or the user's own
/// function).
pub struct GymFactory {
    id: String,
    make: Py<PyAny>,
    kwargs: String,
}

impl EnvFactory for GymFactory {
    fn make(&self) -> Result<Box<dyn Env>, EnvError> {
        attach(|py| {
            let env = self
                .make
                .bind(py)
                .call0()
                .map_err(|e| foreign(&self.id, e))?;
            Ok(Box::new(GymEnv::new(&self.id, &env)?) as Box<dyn Env>)
        })
    }

    fn kwargs(&self) -> String {
        self.kwargs.clone()
    }
}

/// The registration of the envs `make()` makes, as `id` (`None`: `py:` and the env's spec
/// id). One env is made and closed to read its spaces and spec (time limit, reward
/// threshold, entry point, kwargs). An env without a time limit is refused (bco's rollouts run
/// episodes to their end), and with it one without a spec, whose limit nothing records.
pub fn registration(
    py: Python<'_>,
    id: Option<&str>,
    make: &Bound<'_, PyAny>,
) -> Result<Registration, EnvError> {
    let probe = make
        .call0()
        .map_err(|e| foreign(id.unwrap_or("your env"), e))?;
    let spec = probe
        .getattr("spec")
        .map_err(|e| foreign(id.unwrap_or("your env"), e))?;
    let spec_id = (!spec.is_none())
        .then(|| spec.getattr("id").and_then(|i| i.extract::<String>()).ok())
        .flatten();
    let id = match (id, spec_id) {
        (Some(id), _) => id.to_string(),
        (None, Some(spec_id)) => format!("{PYTHON_PREFIX}{spec_id}"),
        (None, None) => {
            return Err(unusable(
                &repr(&probe),
                "it has no spec (env.spec is None): register it with gymnasium.register and \
                 make it with gymnasium.make, so that bco can record which env ran",
            ));
        }
    };
    let id = id.as_str();
    let err = |e| foreign(id, e);
    let gym = GymEnv::new(id, &probe)?;
    // `max_episode_steps` is the spec's: with one, there is a spec.
    let Some(max_episode_steps) = gym.max_episode_steps else {
        return Err(unusable(
            id,
            "it has no time limit (env.spec.max_episode_steps is None): register it with \
             max_episode_steps=..., or make it with gymnasium.make(..., max_episode_steps=N)",
        ));
    };
    let reward_threshold: Option<f64> = spec
        .getattr("reward_threshold")
        .and_then(|t| t.extract())
        .map_err(err)?;
    let entry = spec.getattr("entry_point").map_err(err)?;
    let entry_point = if entry.is_instance_of::<pyo3::types::PyString>() {
        entry.extract::<String>().map_err(err)?
    } else {
        entry
            .getattr("__module__")
            .and_then(|m| m.extract::<String>())
            .unwrap_or_default()
    };
    let kwargs = kwargs_json(py, &spec.getattr("kwargs").map_err(err)?).map_err(err)?;
    // A probe that cannot be closed is the env's own business.
    let _ = probe.call_method0("close");
    Ok(Registration {
        id: id.to_string(),
        max_episode_steps,
        reward_threshold,
        gym_entry_point: entry_point,
        factory: Box::new(GymFactory {
            id: id.to_string(),
            make: make.clone().unbind(),
            kwargs,
        }),
    })
}

/// `json.dumps(kwargs, sort_keys=True, default=repr)`: what a run directory records.
fn kwargs_json(py: Python<'_>, kwargs: &Bound<'_, PyAny>) -> PyResult<String> {
    let json = py.import("json")?;
    let options = PyDict::new(py);
    options.set_item("sort_keys", true)?;
    options.set_item("default", py.import("builtins")?.getattr("repr")?)?;
    json.call_method("dumps", (kwargs,), Some(&options))?
        .extract()
}

/// The Gymnasium id inside a `py:` id: `py:ID` is `ID`, `py:MODULE:ID` is `MODULE:ID` (which
/// `gymnasium.make` imports).
pub fn gym_id(id: &str) -> &str {
    id.strip_prefix(PYTHON_PREFIX).unwrap_or(id)
}

/// The registration of a `py:` id: its envs are `gymnasium.make(gym_id(id))`.
pub fn resolve(id: &str) -> Result<Registration, EnvError> {
    embed();
    attach(|py| {
        let err = |e| foreign(id, e);
        let make = py
            .import("gymnasium")
            .and_then(|g| g.getattr("make"))
            .map_err(err)?;
        let partial = py
            .import("functools")
            .and_then(|f| f.getattr("partial"))
            .map_err(err)?;
        let maker = partial.call1((make, gym_id(id))).map_err(err)?;
        registration(py, Some(id), &maker)
    })
}

/// Let `bco_envs` resolve `py:` ids through [`resolve`].
pub fn install_resolver() {
    bco_envs::set_resolver(PYTHON_PREFIX, resolve);
}
