//! Raw bindings to MuJoCo 2.2.2 as shipped by Debian's `libmujoco-dev`.
//!
//! Only bindings live here; the safe layer is the `mujoco` crate. Regenerate with `regenerate.sh`.
#![allow(
    non_upper_case_globals,
    non_camel_case_types,
    non_snake_case,
    dead_code
)]
#![allow(clippy::all)]

include!("bindings.rs");

/// The version these bindings were generated from, as `mj_version()` reports it (major·100 + minor·10 + patch).
pub const BINDINGS_VERSION: i32 = 222;
