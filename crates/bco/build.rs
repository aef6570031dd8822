// Rpath to libmujoco (bco-envs' `mujoco` feature) for this package's link targets; harmless unused.
fn main() {
    println!("cargo::rerun-if-changed=build.rs");
    println!("cargo::rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    let dir = std::env::var("MUJOCO_DYNAMIC_LINK_DIR").unwrap_or_else(|_| {
        concat!(env!("CARGO_MANIFEST_DIR"), "/../../third_party/mujoco/lib").into()
    });
    println!("cargo::rustc-link-arg=-Wl,-rpath,{dir}");
}
