//! Datasets: KITTI tracking and nuScenes v1.0 readers and writers, and the
//! tracklets of the 3D single-object-tracking protocol
//! (`docs/data-and-metrics.md` §3–4).
//!
//! # Reading
//!
//! - [`kitti::KittiTracking::tracklets`]: boxes in each frame's velodyne
//!   frame, clouds as stored (x, y, z, reflectance).
//! - [`nuscenes::NuScenes::open`] parses each JSON table once;
//!   [`nuscenes::NuScenes::tracklets`] gives boxes and clouds in the global
//!   frame. The official splits are embedded ([`nuscenes::split_scenes`]).
//!
//! [`Dataset::open`] opens either layout from its folder (nuScenes
//! dataroot, KITTI `training/` or the folder holding it), detecting the
//! format, and picks the split a simulated set names for validation.
//!
//! A [`Tracklet`] is the [`Frame`]s of one object; each frame holds the GT
//! box and loads its [`PointCloud`] on the first [`Frame::cloud`] call.
//!
//! # Writing (e.g. from a simulator)
//!
//! Fill one [`SceneInput`] per scene: its name and its [`FrameInput`]s in
//! time order. Each frame carries
//! - `points`: the sweep in the **sensor** frame ([`PointCloud`], N × (x, y,
//!   z, intensity));
//! - `sensor_to_ego` (calibration) and `ego_to_global` (ego pose), both
//!   [`crate::geometry::Pose`];
//! - `boxes`: [`AnnotatedBox`]es in the **global** frame, each with an
//!   `instance_id` (stable over frames within the scene), a [`Category`]
//!   and `num_lidar_pts`;
//! - `timestamp_us`, strictly increasing (2 Hz = 500 000 µs apart).
//!
//! Then call [`nuscenes::write_dataset`]`(root, "v1.0-trainval", &scenes)`
//! — name scenes after the split you will read (e.g. `val` scenes such as
//! `scene-0003`) — or [`kitti::write_dataset`]`(root, &scenes, &options)`,
//! which puts scene i in sequence `options.first_sequence + i` and converts
//! boxes into the sensor frame and then camera coordinates.
//!
//! Errors are [`DataError`]s naming the file and the line or record.

mod bin;
mod category;
mod error;
mod frame;
pub mod kitti;
pub mod nuscenes;
mod open;
mod scene;

pub use crate::geometry::PointCloud;
pub use bin::{
    KITTI_VALUES_PER_POINT, NUSCENES_VALUES_PER_POINT, encode_point_bin, parse_point_bin,
    read_point_bin, write_point_bin,
};
pub use category::Category;
pub use error::DataError;
pub use frame::{CloudSource, Frame, FrameMeta, Tracklet, total_frames};
pub use open::{Dataset, DatasetFormat, SIM_MANIFEST};
pub use scene::{AnnotatedBox, FrameInput, SceneInput};
