//! Test-only kill points: a crash test stops a process at every step of a write in turn.
//!
//! Every step of a write that changes what is on disk (a dataset save, every atomic file
//! write of a run directory, an expert checkpoint's swap: a file written, a rename, a
//! removal) is followed by [`hit`]`("name")`. Normally that is one environment lookup and
//! nothing else. With `BCO_FAILPOINT=N` in the environment, each point crossed prints
//! `bco failpoint K: NAME` on stderr (K counting from 1 in this process), and the `N`-th
//! one kills the process with `SIGKILL`: no destructor, no `atexit` handler (HDF5's included)
//! and no buffered write runs, exactly as with `kill -9` at that instant. `N = 0` only prints,
//! which lists the points a run passes. The crash tests (`bco-demos/tests/crash.rs`,
//! `bco-cli/tests/crash.rs`) run a child process once per point and check what a load or a
//! rerun finds afterwards; nothing else sets the variable.

use std::sync::atomic::{AtomicU64, Ordering};

/// The environment variable that arms the kill points.
pub const ENV: &str = "BCO_FAILPOINT";

static CROSSED: AtomicU64 = AtomicU64::new(0);

/// A kill point named `point` (see the module's documentation).
pub fn hit(point: &str) {
    let Some(value) = std::env::var_os(ENV) else {
        return;
    };
    let Some(n) = value.to_str().and_then(|v| v.trim().parse::<u64>().ok()) else {
        return;
    };
    let k = CROSSED.fetch_add(1, Ordering::SeqCst) + 1;
    eprintln!("bco failpoint {k}: {point}");
    if k == n {
        kill_self();
    }
}

#[cfg(unix)]
fn kill_self() -> ! {
    unsafe extern "C" {
        safe fn kill(pid: i32, sig: i32) -> i32;
    }
    const SIGKILL: i32 = 9;
    kill(std::process::id() as i32, SIGKILL);
    std::process::abort()
}

#[cfg(not(unix))]
fn kill_self() -> ! {
    std::process::abort()
}
