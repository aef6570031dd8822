//! The keyword arguments a run's env is made with, recorded in its config: an env registered
//! at run time (a Gymnasium env in Python) is not said by its id alone.

use crate::Error;

/// The kwargs to record for `env` (JSON text), given the ones a config holds: none for bco's
/// own envs (which take none: kwargs given are an error), the env's own for one registered at
/// run time (kwargs given that differ are an error: that is another env).
pub fn env_kwargs(env: &str, given: Option<&str>) -> Result<Option<String>, Error> {
    let spec = bco_envs::spec(env)?;
    if spec.is_builtin() {
        return match given {
            Some(k) if json(k) != json("{}") => Err(Error::Config(format!(
                "env_kwargs = {k}, but {env} is one of bco's own environments, which take none: remove env_kwargs"
            ))),
            _ => Ok(None),
        };
    }
    let made = spec.kwargs();
    match given {
        Some(k) if json(k) != json(&made) => Err(Error::Config(format!(
            "env_kwargs = {k}, but {env} is made with {made}: this is another env (make it with \
             the kwargs the config records, or use another run directory)"
        ))),
        _ => Ok(Some(made)),
    }
}

/// JSON text as a value (text that is not JSON: as a string), so that spacing and key order
/// do not count.
fn json(text: &str) -> serde_json::Value {
    serde_json::from_str(text).unwrap_or_else(|_| serde_json::Value::String(text.to_string()))
}
