//! Puts `memory.x` on the linker search path for cortex-m-rt's `link.x`, and copies the replay
//! assets (the random model blob and the scripted wire frames) that `cargo xtask qemu` generated
//! into `OUT_DIR`, where `main.rs` includes them with `include_bytes!`.

use std::{env, fs, path::PathBuf};

/// Set by `cargo xtask qemu` to the folder holding the assets.
const ASSETS_ENV: &str = "CIVS_M4_ASSETS";
/// The files `main.rs` includes.
const ASSETS: [&str; 2] = ["random-blob.bin", "script.bin"];

fn main() {
    let out = PathBuf::from(env::var_os("OUT_DIR").expect("cargo sets OUT_DIR for build scripts"));
    fs::write(out.join("memory.x"), include_bytes!("memory.x"))
        .unwrap_or_else(|e| panic!("cannot write {}: {e}", out.join("memory.x").display()));
    println!("cargo:rustc-link-search={}", out.display());
    println!("cargo:rerun-if-changed=memory.x");
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rerun-if-env-changed={ASSETS_ENV}");

    let Some(assets) = env::var_os(ASSETS_ENV).map(PathBuf::from) else {
        panic!(
            "{ASSETS_ENV} is not set: build this image with `cargo xtask qemu` from the \
             repository root, which generates the model blob and the script first"
        );
    };
    for name in ASSETS {
        let from = assets.join(name);
        println!("cargo:rerun-if-changed={}", from.display());
        fs::copy(&from, out.join(name)).unwrap_or_else(|e| {
            panic!("cannot copy the asset {} into OUT_DIR: {e}", from.display())
        });
    }
}
