//! Links Debian's `libmujoco.so` (package `libmujoco-dev`). The bindings themselves are committed in
//! `src/bindings.rs` (see `regenerate.sh`), so no libclang is needed to build.
fn main() {
    println!("cargo:rerun-if-env-changed=MUJOCO_LIB_DIR");
    if let Ok(dir) = std::env::var("MUJOCO_LIB_DIR") {
        println!("cargo:rustc-link-search=native={dir}");
    }
    println!("cargo:rustc-link-lib=dylib=mujoco");
    println!("cargo:rerun-if-changed=build.rs");
}
