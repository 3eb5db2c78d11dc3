//! KITTI tracking: `velodyne/SSSS/FFFFFF.bin`, `label_02/SSSS.txt`,
//! `calib/SSSS.txt` (docs/data-and-metrics.md §4). Boxes come out in each frame's velodyne frame.

mod calib;
mod label;
mod reader;
mod writer;

pub use calib::{KittiCalib, TR_VELO_CAM, VeloToCam, parse_calib};
pub use label::{LABEL_COLUMNS, LabelRow, format_label_line, parse_label_line, parse_labels};
pub use reader::{KittiTracking, SPLIT_NAMES, split_sequences};
pub use writer::{IDEAL_TR_VELO_CAM, KittiWriteOptions, write_dataset};
