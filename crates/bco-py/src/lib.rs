//! `bco._bco`, the native half of the Python package `bco` (distribution `bco-rl`): a thin
//! PyO3 layer over the Rust crates. The public API is the Python package
//! (`crates/bco-py/python/bco`), which wraps these classes; nothing here is meant to be used
//! directly.
//!
//! - [`env`]: one environment (`EnvCore`) and the vector environment (`VecEnvCore`), which
//!   steps its sub-environments in Rust with the GIL released;
//! - [`demos`]: demonstration datasets (Minari folders, NumPy episodes) and `collect`;
//! - [`policy`]: a trained network's `predict`;
//! - [`train`]: `bco train`'s dispatch, interruptible by Ctrl-C.
//!
//! Errors become the Python exceptions that fit ([`errors`]); a Rust panic never crosses into
//! Python: every entry point runs under [`guard`], which turns one into a `RuntimeError`.

use pyo3::prelude::*;

mod demos;
mod env;
mod errors;
mod policy;
mod train;
mod vec_env;

pub(crate) use errors::{guard, to_py};

#[pymodule]
fn _bco(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<env::EnvCore>()?;
    m.add_class::<vec_env::VecEnvCore>()?;
    m.add_class::<demos::DatasetCore>()?;
    m.add_class::<policy::PolicyCore>()?;
    m.add_function(wrap_pyfunction!(env::env_specs, m)?)?;
    m.add_function(wrap_pyfunction!(env::set_models_dir, m)?)?;
    m.add_function(wrap_pyfunction!(env::register_env, m)?)?;
    m.add_function(wrap_pyfunction!(env::builtin_env_ids, m)?)?;
    // `py:` ids nobody registered in this process (a run's config.toml naming one).
    bco_gym::install_resolver();
    m.add_function(wrap_pyfunction!(train::train, m)?)?;
    m.add_function(wrap_pyfunction!(train::algorithms, m)?)?;
    m.add_function(wrap_pyfunction!(train::read_config, m)?)?;
    m.add_function(wrap_pyfunction!(train::evaluate, m)?)?;
    m.add_function(wrap_pyfunction!(demos::collect, m)?)?;
    m.add_function(wrap_pyfunction!(demos::holds_dataset, m)?)?;
    m.add_function(wrap_pyfunction!(cache_dir, m)?)?;
    m.add_function(wrap_pyfunction!(cli, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}

/// The `bco` command line on `argv` (the program first), with the GIL released; returns its
/// exit status. `exe` is what job scripts call to run bco again (the entry point's absolute
/// path). A process entry point (see `bco_cli::run`): `_bco_cli.main` calls it.
#[pyfunction]
fn cli(py: Python<'_>, argv: Vec<std::ffi::OsString>, exe: std::path::PathBuf) -> PyResult<u8> {
    guard(|| Ok(py.detach(|| bco_cli::run(argv, Some(exe)))))
}

/// bco's cache directory (`$BCO_CACHE_DIR`, else `$XDG_CACHE_HOME/bco`, else `~/.cache/bco`),
/// or `None` without a home directory.
#[pyfunction]
fn cache_dir() -> Option<std::path::PathBuf> {
    bco::normalize::cache_dir()
}
