//! trajtrack: the TrajTrack LiDAR 3D single-object tracker on WGSL compute
//! shaders through wgpu.
//!
//! Data flows one way: `data` / `sim` → tracker → model → `ops` → `gpu`.
//! Nothing lower imports anything higher.

pub mod data;
pub mod eval;
pub mod geometry;
pub mod gpu;
pub mod model;
pub mod ops;
pub mod render;
pub mod sim;
pub mod tracker;
