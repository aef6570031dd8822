//! The workspace's one build-script helper: how the binaries, tests, examples and benches of
//! every package that links bco-envs' `mujoco` feature find `libmujoco.so.3.17.0` at run time
//! without `LD_LIBRARY_PATH`. Each such package has `bco-build` as a build-dependency and the
//! one-line `build.rs`
//!
//! ```text
//! fn main() {
//!     bco_build::link_mujoco_rpath();
//! }
//! ```
//!
//! Why build scripts and not `rustflags` in `.cargo/config.toml`: a user's `RUSTFLAGS`
//! (`RUSTFLAGS=-Dwarnings`, `-Ctarget-cpu=native`) *replaces* config rustflags, which would
//! silently drop the rpath; changing rustflags rebuilds every crate; and a rustflag cannot name
//! the clone's absolute directory (`relative = true` exists for `[env]` only), which the
//! fallback below needs when `CARGO_TARGET_DIR` is outside the clone. `cargo::rustc-link-arg`
//! reaches only the link targets of the package whose build script prints it, hence one call
//! per linking package; on a package that ends up not linking libmujoco the rpath is unused.

use std::path::{Path, PathBuf};

/// The rpath entries, searched in this order (`$ORIGIN` is the directory of the binary):
/// 1. `$ORIGIN/../lib`: an installed layout, `PREFIX/bin/bco` beside
///    `PREFIX/lib/libmujoco.so.3.17.0` (`tools/install.sh`), so that an installed `bco` uses
///    its own copy and does not need the clone;
/// 2. `$ORIGIN/../../third_party/mujoco/lib`: `<workspace>/target/<profile>/` (binaries);
/// 3. `$ORIGIN/../../../third_party/mujoco/lib`: `target/<profile>/deps/` (tests, benches) and
///    `target/<profile>/examples/`;
/// 4. the absolute directory mujoco-rs links from (see [`mujoco_lib_dir`]): a
///    `CARGO_TARGET_DIR` outside the clone, or a `--target` layout.
///
/// Entries 2 and 3 are left out when `MUJOCO_DYNAMIC_LINK_DIR` points somewhere other than the
/// clone's `third_party/mujoco/lib`, so that a library chosen that way is the one found.
pub fn rpaths(lib_dir: &Path, workspace_lib_dir: &Path, target_os: &str) -> Vec<String> {
    let origin = match target_os {
        "macos" | "ios" => "@loader_path",
        _ => "$ORIGIN",
    };
    let mut paths = vec![format!("{origin}/../lib")];
    if same_dir(lib_dir, workspace_lib_dir) {
        paths.push(format!("{origin}/../../third_party/mujoco/lib"));
        paths.push(format!("{origin}/../../../third_party/mujoco/lib"));
    }
    paths.push(lib_dir.display().to_string());
    paths
}

/// The directory mujoco-rs's build script links libmujoco from: `MUJOCO_DYNAMIC_LINK_DIR`
/// (which `.cargo/config.toml` sets to the clone's `third_party/mujoco/lib`), else that
/// directory itself.
pub fn mujoco_lib_dir() -> PathBuf {
    match std::env::var_os("MUJOCO_DYNAMIC_LINK_DIR") {
        Some(dir) => PathBuf::from(dir),
        None => workspace_lib_dir(),
    }
}

/// `<workspace>/third_party/mujoco/lib`, where `tools/setup_mujoco.sh` puts the library.
pub fn workspace_lib_dir() -> PathBuf {
    lexical(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../../third_party/mujoco/lib"))
}

/// `path` with its `.` and `..` components resolved as written (no file system access).
fn lexical(path: &Path) -> PathBuf {
    use std::path::Component;
    let mut out = PathBuf::new();
    for c in path.components() {
        match c {
            Component::CurDir => {}
            Component::ParentDir => {
                out.pop();
            }
            c => out.push(c),
        }
    }
    out
}

fn same_dir(a: &Path, b: &Path) -> bool {
    match (a.canonicalize(), b.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        // Not there yet (tools/setup_mujoco.sh not run): compare as written.
        _ => lexical(a) == lexical(b),
    }
}

/// Print the build-script instructions: the rpath entries of [`rpaths`] for this package's
/// link targets, `BCO_MUJOCO_LIB_DIR` (the absolute directory, entry 4) for its code to name in
/// messages, and a warning when the package's `mujoco` feature is on and the library is not
/// there yet. Call it from `build.rs`.
pub fn link_mujoco_rpath() {
    println!("cargo::rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    let dir = mujoco_lib_dir();
    let target_os = std::env::var("CARGO_CFG_TARGET_OS").unwrap_or_default();
    if std::env::var_os("CARGO_FEATURE_MUJOCO").is_some() && !dir.join("libmujoco.so").exists() {
        println!(
            "cargo::warning=no libmujoco.so in {}: run tools/setup_mujoco.sh",
            dir.display()
        );
    }
    if target_os != "windows" {
        for rpath in rpaths(&dir, &workspace_lib_dir(), &target_os) {
            // No shell runs between rustc and the linker: `$ORIGIN` reaches it literally.
            println!("cargo::rustc-link-arg=-Wl,-rpath,{rpath}");
        }
    }
    println!("cargo::rustc-env=BCO_MUJOCO_LIB_DIR={}", dir.display());
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_installed_copy_comes_first_and_the_clone_last() {
        let ws = workspace_lib_dir();
        assert_eq!(
            rpaths(&ws, &ws, "linux"),
            [
                "$ORIGIN/../lib".to_string(),
                "$ORIGIN/../../third_party/mujoco/lib".to_string(),
                "$ORIGIN/../../../third_party/mujoco/lib".to_string(),
                ws.display().to_string(),
            ]
        );
    }

    #[test]
    fn a_dir_not_there_yet_compares_as_written() {
        let a = Path::new("/no/such/crates/bco-build/../../third_party/mujoco/lib");
        assert!(same_dir(a, Path::new("/no/such/third_party/mujoco/lib")));
        assert!(!same_dir(a, Path::new("/no/other/third_party/mujoco/lib")));
    }

    #[test]
    fn another_link_dir_is_not_shadowed_by_the_clone() {
        let ws = workspace_lib_dir();
        let other = Path::new("/opt/mujoco/lib");
        assert_eq!(
            rpaths(other, &ws, "linux"),
            ["$ORIGIN/../lib".to_string(), "/opt/mujoco/lib".to_string()]
        );
    }
}
