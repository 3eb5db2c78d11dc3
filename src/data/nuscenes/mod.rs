//! nuScenes v1.0: JSON tables, LIDAR_TOP key-frame `.pcd.bin` clouds in
//! the global frame, the official splits, and a writer (docs/data-and-metrics.md §3).

mod reader;
mod splits;
mod tables;
mod writer;

pub use reader::NuScenes;
pub use splits::{SPLIT_NAMES, split_scenes, trajtrack_min_points};
pub use tables::{Annotation, InstanceEntry, LidarFrame, NuScenesIndex, TABLES};
pub use writer::{DEVKIT_TABLES, write_dataset};
