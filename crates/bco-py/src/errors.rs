//! bco's errors as the Python exceptions that fit, each carrying the CLI's message; and the
//! guard that keeps Rust panics out of Python.

use std::panic::AssertUnwindSafe;

use bco::Error;
use bco_demos::DataError;
use bco_envs::EnvError;
use bco_nn::NnError;
use pyo3::PyErr;
use pyo3::exceptions::{
    PyFileNotFoundError, PyKeyError, PyKeyboardInterrupt, PyOSError, PyRuntimeError, PyValueError,
};

/// Run `f`; a panic inside becomes a `RuntimeError` saying it is a bug, instead of PyO3's
/// `PanicException` (a `BaseException`, which `except Exception` would not catch).
pub fn guard<T>(f: impl FnOnce() -> pyo3::PyResult<T>) -> pyo3::PyResult<T> {
    match std::panic::catch_unwind(AssertUnwindSafe(f)) {
        Ok(result) => result,
        Err(payload) => Err(panic_error(payload.as_ref())),
    }
}

/// The `RuntimeError` for a caught panic.
pub fn panic_error(payload: &(dyn std::any::Any + Send)) -> PyErr {
    let what = payload
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "a panic without a message".into());
    PyRuntimeError::new_err(format!(
        "internal error in bco (a bug; please report it with the call that caused it): {what}"
    ))
}

/// Any of bco's errors as a Python exception.
pub fn to_py(e: impl Into<Error>) -> PyErr {
    let e = e.into();
    let message = e.to_string();
    match &e {
        Error::Interrupted(_) => PyKeyboardInterrupt::new_err(message),
        Error::Config(why) if unknown_key(why) => PyKeyError::new_err(message),
        Error::Config(_) => PyValueError::new_err(message),
        Error::Run { why, .. } if unknown_key(why) => PyKeyError::new_err(message),
        // Another process holds the run directory: not the caller's argument's fault.
        Error::Run { why, .. } if why.contains("is in use by") => PyRuntimeError::new_err(message),
        Error::Run { path, .. } if !path.exists() => PyFileNotFoundError::new_err(message),
        Error::Run { .. } => PyValueError::new_err(message),
        Error::Env(env) => env_error(env, message),
        Error::Data(data) => data_error(data, message),
        Error::Nn(nn) => nn_error(nn, message),
        Error::Policy(_) => PyValueError::new_err(message),
    }
}

/// serde's words for a key a config does not have.
fn unknown_key(why: &str) -> bool {
    why.contains("unknown field") || why.contains("unknown variant")
}

fn env_error(e: &EnvError, message: String) -> PyErr {
    match e {
        // The user's env raised: that exception, traceback and all.
        EnvError::Foreign { error, .. } => match error.0.downcast_ref::<bco_gym::PythonError>() {
            Some(raised) => pyo3::Python::attach(|py| raised.exception.clone_ref(py)),
            None => PyRuntimeError::new_err(message),
        },
        // A model XML or libmujoco is missing.
        EnvError::Unavailable { .. } => PyFileNotFoundError::new_err(message),
        _ => PyValueError::new_err(message),
    }
}

fn data_error(e: &DataError, message: String) -> PyErr {
    match e {
        DataError::NotFound { .. } => PyFileNotFoundError::new_err(message),
        DataError::Write { .. } => PyOSError::new_err(message),
        DataError::Env(env) => env_error(env, message),
        _ => PyValueError::new_err(message),
    }
}

fn nn_error(e: &NnError, message: String) -> PyErr {
    match e {
        NnError::Read { path, .. } if !path.exists() => PyFileNotFoundError::new_err(message),
        NnError::Write { .. } => PyOSError::new_err(message),
        NnError::Backend(_) => PyRuntimeError::new_err(message),
        _ => PyValueError::new_err(message),
    }
}
