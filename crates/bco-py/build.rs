fn main() {
    // The extension lives at site-packages/bco/_bco.abi3.so; the `mujoco` wheel (a dependency
    // in pyproject.toml) puts the same libmujoco.so.3.17.0 at site-packages/mujoco/. Searched
    // first, so that an installed package needs nothing of the clone; the workspace's paths
    // (bco-build) follow for a development build.
    if std::env::var("CARGO_CFG_TARGET_OS").as_deref() != Ok("windows") {
        let origin = if std::env::var("CARGO_CFG_TARGET_OS").as_deref() == Ok("macos") {
            "@loader_path"
        } else {
            "$ORIGIN"
        };
        println!("cargo::rustc-link-arg=-Wl,-rpath,{origin}/../mujoco");
    }
    bco_build::link_mujoco_rpath();
}
