//! Library tests without a GPU, one test binary: the dataset readers and
//! writers (KITTI, nuScenes, the devkit cross-check), geometry (boxes, IoU
//! against independent references), the metrics and plots, and the
//! simulator (ray casting, scenes, sparsity, round trips, rendering). Each
//! module was its own test crate (tests/README.md).

#[path = "../data_common/mod.rs"]
mod data_common;

mod data_kitti;
mod data_nuscenes;
mod data_nuscenes_devkit;
mod eval_plots;
mod eval_success;
mod geometry_box;
mod geometry_iou_random;
mod geometry_iou_shapely;
mod sim_raycast;
mod sim_render;
mod sim_roundtrip;
mod sim_scene;
mod sim_sparsity;
