//! Errors of a Python env: what bco cannot use, and a Python exception raised inside it.

use bco_envs::{EnvError, ForeignError};
use pyo3::prelude::*;

use crate::interpreter::attach;

/// `id`'s env cannot be used by bco, and why.
pub(crate) fn unusable(id: &str, why: impl Into<String>) -> EnvError {
    EnvError::Unsupported {
        env: id.to_string(),
        what: "be used",
        why: why.into(),
    }
}

/// `repr(obj)`, for an error message.
pub(crate) fn repr(obj: &Bound<'_, PyAny>) -> String {
    obj.repr().map_or_else(|_| "?".into(), |r| r.to_string())
}

/// A Python exception inside `id`'s env, as an [`EnvError`].
pub(crate) fn foreign(id: &str, e: PyErr) -> EnvError {
    EnvError::Foreign {
        env: id.to_string(),
        error: ForeignError::new(PythonError::new(e)),
    }
}

/// A Python exception raised in a user's env: the exception itself (the Python package raises
/// it again, traceback and all) and its traceback as text (what the CLI prints).
#[derive(Debug)]
pub struct PythonError {
    pub exception: PyErr,
    traceback: String,
}

impl PythonError {
    fn new(exception: PyErr) -> Self {
        let traceback = attach(|py| {
            let format = py
                .import("traceback")
                .and_then(|t| t.getattr("format_exception"))?;
            // The three-argument form: Python 3.9 has no other.
            let args = (
                exception.get_type(py),
                exception.value(py),
                exception.traceback(py),
            );
            let lines: Vec<String> = format.call1(args)?.extract()?;
            Ok::<String, PyErr>(lines.concat())
        })
        .unwrap_or_default();
        Self {
            exception,
            traceback,
        }
    }
}

impl std::fmt::Display for PythonError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.traceback.is_empty() {
            self.exception.fmt(f)
        } else {
            // `Traceback (most recent call last): ...` down to `RuntimeError: ...`.
            write!(f, "{}", self.traceback.trim_end())
        }
    }
}

impl std::error::Error for PythonError {}
