//! The interpreter: started where bco embeds it, and attached to from any thread.

use pyo3::prelude::*;

/// Start the interpreter in a program that embeds it (the CLI), once; in the Python package
/// it is already running and this does nothing. Like `python -m`, the current folder comes
/// first on `sys.path`; an active virtual environment's packages are added.
pub fn embed() {
    static STARTED: std::sync::Once = std::sync::Once::new();
    STARTED.call_once(|| {
        // PyO3's `initialize` does nothing where Python is already running.
        let embedded = !python_running();
        Python::initialize();
        if embedded {
            attach(|py| {
                let _ = py.run(
                    c"import os, sys, site\n\
                      sys.path.insert(0, os.getcwd())\n\
                      venv = os.environ.get('VIRTUAL_ENV')\n\
                      if venv:\n    \
                          site.addsitedir(os.path.join(venv, 'lib', 'python%d.%d' % sys.version_info[:2], 'site-packages'))\n",
                    None,
                    None,
                );
            });
        }
    });
}

/// `Python::attach`, on a thread that keeps its Python thread state between calls.
///
/// A thread without one (a rollout worker) would otherwise get a new thread state at every
/// call and drop it after: CPython then maps and unmaps the state's frame stack each time,
/// some 15 us a step. So the first call makes the thread's state resident (GIL released at
/// once), and the thread's end drops it.
pub(crate) fn attach<R>(f: impl for<'py> FnOnce(Python<'py>) -> R) -> R {
    RESIDENT.with(|resident| {
        if resident.borrow().is_none() {
            // SAFETY: the interpreter runs (a GymEnv or a factory exists, or `embed` started
            // it). A thread without a thread state gets one, then releases the GIL it took.
            unsafe {
                if pyo3::ffi::PyGILState_GetThisThreadState().is_null() {
                    let gil = pyo3::ffi::PyGILState_Ensure();
                    let state = pyo3::ffi::PyEval_SaveThread();
                    *resident.borrow_mut() = Some(Resident { gil, state });
                }
            }
        }
    });
    Python::attach(f)
}

/// A thread's own Python thread state, kept by [`attach`] until the thread ends.
struct Resident {
    gil: pyo3::ffi::PyGILState_STATE,
    state: *mut pyo3::ffi::PyThreadState,
}

impl Drop for Resident {
    fn drop(&mut self) {
        // SAFETY: the state was made on this thread by `PyGILState_Ensure` and released by
        // `PyEval_SaveThread`; restored and released in the reverse order. After the
        // interpreter has finalized (its states freed) nothing may be touched.
        unsafe {
            if pyo3::ffi::Py_IsInitialized() != 0 {
                pyo3::ffi::PyEval_RestoreThread(self.state);
                pyo3::ffi::PyGILState_Release(self.gil);
            }
        }
    }
}

thread_local! {
    static RESIDENT: std::cell::RefCell<Option<Resident>> = const { std::cell::RefCell::new(None) };
}

/// Whether an interpreter is already running in this process.
fn python_running() -> bool {
    // SAFETY: `Py_IsInitialized` may be called at any time, with or without the GIL.
    unsafe { pyo3::ffi::Py_IsInitialized() != 0 }
}
