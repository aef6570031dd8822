//! The `bco` binary: the command line of [`bco_cli`].

use std::process::ExitCode;

fn main() -> ExitCode {
    // Job scripts (`sweep submit`) call this binary again by its absolute path.
    let exe = std::env::current_exe().ok();
    ExitCode::from(bco_cli::run(std::env::args_os().collect(), exe))
}
