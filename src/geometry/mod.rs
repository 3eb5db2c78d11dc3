//! Box conventions and geometry (see `docs/data-and-metrics.md` §1–2).
//!
//! - [`Box3`]: upright box, (w, l, h), yaw; quaternions (w, x, y, z).
//! - [`Pose`]: rigid transforms with a general rotation (sensor/ego poses).
//! - [`PointCloud`]: N × (x, y, z, intensity) f32, non-finite rows dropped.
//! - Crops ([`crop_pc_in_range`], [`crop_pc_axis_aligned`], [`points_in_box`]).
//! - [`iou_3d`] in two flavours ([`IouMode`]) and [`center_distance`].

mod box3;
mod cloud;
mod crop;
mod iou;
mod pose;

pub use box3::{BOTTOM_CORNERS, Box3, yaw_of_quaternion};
pub use cloud::PointCloud;
pub use crop::{
    CropRange, count_points_in_box, crop_pc_axis_aligned, crop_pc_in_range, points_in_box,
};
pub use iou::{IouMode, bev_intersection_area, center_distance, iou_3d};
pub use pose::Pose;

/// Invalid geometric input.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum GeometryError {
    /// A box with a NaN or infinite field.
    #[error("box has a non-finite field: {0:?}")]
    NonFinite(Box3),
    /// A box with a negative size component.
    #[error("box has a negative size: {0:?}")]
    NegativeSize(Box3),
    /// A zero or non-finite quaternion.
    #[error("quaternion (w, x, y, z) = {0:?} is zero or not finite")]
    BadQuaternion([f64; 4]),
    /// A quaternion that is not a rotation about +z only.
    #[error("quaternion (w, x, y, z) = {0:?} is not a rotation about z (box not upright)")]
    NotUpright([f64; 4]),
    /// A pose with a non-finite translation or a bad quaternion.
    #[error(
        "pose with translation {translation:?} and rotation {q:?} is not finite or not a rotation"
    )]
    BadPose {
        /// The translation given.
        translation: [f64; 3],
        /// The (w, x, y, z) quaternion given.
        q: [f64; 4],
    },
}
