//! trajtrack: the TrajTrack LiDAR 3D single-object tracker on WGSL compute
//! shaders through wgpu.
//!
//! Data flows one way: `data` / `sim` → tracker → model → `ops` → `gpu`.
//! Nothing lower imports anything higher.
//!
//! Built with `default-features = false` it is the tracker alone (data
//! readers and writers, geometry, model, ops, gpu, tracker, metrics); the
//! features `sim` (the simulator), `render` (bird's-eye views and plots)
//! and `cli` (the `trajtrack` binary, which turns on both) add the tools.

// Every public item carries a doc comment; the test `repo` denies the
// warning (`cargo clippy -D warnings`, `cargo doc` with `-D warnings`).
#![warn(missing_docs)]

pub mod data;
pub mod eval;
pub mod geometry;
pub mod gpu;
pub mod model;
pub mod ops;
pub mod options;
#[cfg(feature = "render")]
pub mod render;
#[cfg(feature = "sim")]
pub mod sim;
pub mod tracker;
