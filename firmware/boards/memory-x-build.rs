//! Puts the board's `memory.x` on the linker search path (cortex-m-rt's `link.x` includes it).
//!
//! The build script of every board crate (`build = "../memory-x-build.rs"` in each
//! `Cargo.toml`): cargo runs it in the board's own directory, so `memory.x` is that board's.
use std::{env, fs, path::PathBuf};

fn main() {
    let out = PathBuf::from(env::var_os("OUT_DIR").unwrap_or_default());
    let memory_x = fs::read("memory.x").unwrap_or_default();
    if let Err(e) = fs::write(out.join("memory.x"), memory_x) {
        println!("cargo:warning=cannot write memory.x: {e}");
    }
    println!("cargo:rustc-link-search={}", out.display());
    println!("cargo:rerun-if-changed=memory.x");
}
