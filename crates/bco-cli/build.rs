// Rpath to libmujoco (bco-envs' `mujoco` feature) for this package's binaries, tests,
// examples and benches: `$ORIGIN`-relative first, the clone's directory last (crates/bco-build).
// With the `python` feature, also to the libpython PyO3 links (an interpreter outside the
// system's library path, e.g. pyenv's, is then found without LD_LIBRARY_PATH).
fn main() {
    bco_build::link_mujoco_rpath();
    #[cfg(feature = "python")]
    if let Some(dir) = pyo3_build_config::get().lib_dir() {
        println!("cargo::rustc-link-arg=-Wl,-rpath,{dir}");
    }
}
