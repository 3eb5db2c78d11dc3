//! Tracklets and their frames, with lazily loaded clouds.

use std::path::PathBuf;
use std::sync::{Arc, OnceLock};

use super::bin::{KITTI_VALUES_PER_POINT, NUSCENES_VALUES_PER_POINT, read_point_bin};
use super::{Category, DataError};
use crate::geometry::{Box3, PointCloud, Pose, crop_pc_axis_aligned};

/// Where a frame's cloud comes from.
#[derive(Clone, Debug)]
pub enum CloudSource {
    /// A KITTI velodyne `.bin`, kept in the velodyne frame. A missing file
    /// gives the one-point cloud (0, 0, 0, 0) (docs/data-and-metrics.md §4.2).
    KittiBin(PathBuf),
    /// A nuScenes LIDAR_TOP `.pcd.bin`, moved to the global frame with
    /// p_g = R_ego(R_cs·p + t_cs) + t_ego (docs/data-and-metrics.md §3.2).
    NuscenesBin {
        /// The `.pcd.bin` file.
        path: PathBuf,
        /// calibrated_sensor: sensor → ego.
        sensor_to_ego: Pose,
        /// ego_pose: ego → global.
        ego_to_global: Pose,
    },
    /// A cloud already in memory, shared by every tracklet of its frame.
    Memory(Arc<PointCloud>),
}

impl CloudSource {
    /// Loads the cloud from its source.
    fn load(&self) -> Result<PointCloud, DataError> {
        match self {
            CloudSource::KittiBin(path) => match read_point_bin(path, KITTI_VALUES_PER_POINT) {
                Err(DataError::Io { source, .. })
                    if source.kind() == std::io::ErrorKind::NotFound =>
                {
                    Ok(PointCloud::zero_point())
                }
                other => other,
            },
            CloudSource::NuscenesBin {
                path,
                sensor_to_ego,
                ego_to_global,
            } => {
                let mut cloud = read_point_bin(path, NUSCENES_VALUES_PER_POINT)?;
                cloud.transform(sensor_to_ego);
                cloud.transform(ego_to_global);
                Ok(cloud)
            }
            CloudSource::Memory(cloud) => Ok(PointCloud::clone(cloud)),
        }
    }
}

/// Extra facts about a frame, for reporting and debugging.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FrameMeta {
    /// nuScenes scene name or KITTI sequence ("0019").
    pub scene: String,
    /// Index of the frame in its scene (KITTI frame number; nuScenes sample
    /// order is not tracked, so this is the tracklet index there).
    pub frame_index: usize,
    /// nuScenes sample_annotation token; empty for KITTI.
    pub annotation_token: String,
    /// nuScenes `num_lidar_pts` of the annotation; `None` for KITTI.
    pub num_lidar_pts: Option<i64>,
}

/// One frame of a tracklet: the ground-truth box of the tracked object (in
/// the protocol's frame: global for nuScenes, velodyne for KITTI) and its
/// cloud, loaded on first use.
#[derive(Clone, Debug)]
pub struct Frame {
    /// Ground-truth box of the tracked object.
    pub gt: Box3,
    /// Scene, index, token.
    pub meta: FrameMeta,
    source: CloudSource,
    preload_offset: Option<f64>,
    cloud: OnceLock<PointCloud>,
}

impl Frame {
    /// A frame whose cloud comes from `source`. With `preload_offset =
    /// Some(o)`, the loaded cloud is cropped with
    /// `crop_pc_axis_aligned(pc, gt, o)` (TrajTrack's `preload_offset`,
    /// docs/data-and-metrics.md §3.5 **QUIRK**).
    pub fn new(
        gt: Box3,
        meta: FrameMeta,
        source: CloudSource,
        preload_offset: Option<f64>,
    ) -> Self {
        Self {
            gt,
            meta,
            source,
            preload_offset,
            cloud: OnceLock::new(),
        }
    }

    /// The frame's cloud, loading (and pre-cropping) it on the first call.
    pub fn cloud(&self) -> Result<&PointCloud, DataError> {
        if let Some(cloud) = self.cloud.get() {
            return Ok(cloud);
        }
        let mut cloud = self.source.load()?;
        if let Some(offset) = self.preload_offset {
            cloud = crop_pc_axis_aligned(&cloud, &self.gt, offset, 1.0);
        }
        Ok(self.cloud.get_or_init(|| cloud))
    }

    /// Frees the loaded cloud; the next [`Frame::cloud`] loads it again.
    pub fn release_cloud(&mut self) {
        self.cloud.take();
    }

    /// Where the cloud comes from.
    pub fn source(&self) -> &CloudSource {
        &self.source
    }
}

/// The frames of one object, in time order.
#[derive(Clone, Debug)]
pub struct Tracklet {
    /// nuScenes instance token, or "SSSS/track_id" for KITTI.
    pub id: String,
    /// The object's class.
    pub category: Category,
    /// Its frames, frame 0 first.
    pub frames: Vec<Frame>,
}

/// Total number of frames over `tracklets`, the N of the metrics (docs/data-and-metrics.md §3.6).
pub fn total_frames(tracklets: &[Tracklet]) -> usize {
    tracklets.iter().map(|t| t.frames.len()).sum()
}
