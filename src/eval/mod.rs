//! Evaluation: one-pass Success and Precision (docs/data-and-metrics.md §2.3).
//!
//! Feed each frame's [`crate::geometry::iou_3d`] (default
//! [`crate::geometry::IouMode::Open3dSot`]) and
//! [`crate::geometry::center_distance`] into one [`SuccessPrecision`] per
//! category; combine categories with [`frame_weighted_mean`]. Beside the
//! scores, [`travel::static_share`] says how many of a table's tracklets
//! hardly move.

#[cfg(feature = "render")]
pub mod estimates;
pub mod ope;
pub mod oracle;
#[cfg(feature = "render")]
pub mod plots;
mod success;
mod thresholds;
pub mod travel;

pub use success::{CategoryScore, SuccessPrecision, frame_weighted_mean};
pub use thresholds::{NUM_THRESHOLDS, precision_thresholds, success_thresholds};
