// Rpath to libmujoco (bco-envs' `mujoco` feature) for this package's binaries, tests,
// examples and benches: `$ORIGIN`-relative first, the clone's directory last (crates/bco-build).
fn main() {
    bco_build::link_mujoco_rpath();
}
