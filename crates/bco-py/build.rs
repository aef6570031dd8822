// The extension finds libmujoco.so.3.17.0 in `site-packages/bco_rl.libs/`, where a wheel
// carries it (grafted by auditwheel in tools/build_wheel.sh, by python/_bco_build.py in a
// build from the source distribution), and in a development build (`pip install
// ./crates/bco-py`) through bco-build's rpaths to the clone's third_party/mujoco/lib.
fn main() {
    if std::env::var("CARGO_CFG_TARGET_OS").as_deref() == Ok("linux") {
        println!("cargo::rustc-link-arg=-Wl,-rpath,$ORIGIN/../bco_rl.libs");
    }
    bco_build::link_mujoco_rpath();
}
