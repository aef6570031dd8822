//! With the `mujoco` feature: let this package's tests, examples and benches find
//! libmujoco.so.3.17.0 at run time without LD_LIBRARY_PATH, through an rpath to the directory
//! mujoco-rs links it from (`MUJOCO_DYNAMIC_LINK_DIR`, set by .cargo/config.toml to
//! third_party/mujoco/lib, which tools/setup_mujoco.sh fills).
//!
//! `cargo::rustc-link-arg` reaches only this package's own link targets: the crates that link
//! bco-envs (bco-demos, bco, bco-cli) add the same rpath in their own build.rs.
//! The directory is also baked in as `BCO_MUJOCO_LIB_DIR` for error messages.

use std::path::PathBuf;

fn main() {
    println!("cargo::rerun-if-changed=build.rs");
    println!("cargo::rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    if std::env::var_os("CARGO_FEATURE_MUJOCO").is_none() {
        return;
    }
    let dir = match std::env::var("MUJOCO_DYNAMIC_LINK_DIR") {
        Ok(d) => PathBuf::from(d),
        Err(_) => PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../third_party/mujoco/lib"),
    };
    if !dir.join("libmujoco.so").exists() {
        println!(
            "cargo::warning=no libmujoco.so in {}: run tools/setup_mujoco.sh",
            dir.display()
        );
    }
    println!("cargo::rustc-link-arg=-Wl,-rpath,{}", dir.display());
    println!("cargo::rustc-env=BCO_MUJOCO_LIB_DIR={}", dir.display());
}
