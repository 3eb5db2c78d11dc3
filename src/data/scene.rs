//! The writers' input: scenes of frames with sensor-frame points, poses and
//! global boxes. A simulator fills these and hands them to
//! [`crate::data::kitti::write_dataset`] or [`crate::data::nuscenes::write_dataset`].

use super::{Category, DataError};
use crate::geometry::{Box3, PointCloud, Pose};

/// One annotated object in one frame.
#[derive(Clone, Debug, PartialEq)]
pub struct AnnotatedBox {
    /// Identity of the object, unique within its scene and stable over
    /// frames (KITTI track_id; one nuScenes instance per scene and id).
    pub instance_id: u32,
    /// The object's class.
    pub category: Category,
    /// The box in the **global** frame.
    pub bbox: Box3,
    /// LiDAR points inside the box (nuScenes `num_lidar_pts`; KITTI ignores it).
    pub num_lidar_pts: u32,
}

/// One LiDAR sweep with its poses and annotations.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameInput {
    /// Microseconds; strictly increasing within a scene (nuScenes key
    /// frames come at 2 Hz, i.e. 500 000 µs apart).
    pub timestamp_us: u64,
    /// Points in the **sensor** (LiDAR) frame.
    pub points: PointCloud,
    /// Sensor → ego (nuScenes calibrated_sensor).
    pub sensor_to_ego: Pose,
    /// Ego → global (nuScenes ego_pose).
    pub ego_to_global: Pose,
    /// The objects annotated in this frame, boxes in the global frame.
    pub boxes: Vec<AnnotatedBox>,
}

impl FrameInput {
    /// Sensor → global, the composition of both poses.
    pub fn sensor_to_global(&self) -> Pose {
        self.ego_to_global.compose(&self.sensor_to_ego)
    }
}

/// One scene (nuScenes scene, KITTI sequence): a name and its frames in time
/// order.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneInput {
    /// nuScenes scene name, e.g. `scene-0003` (pick names of the split you
    /// want to read back, see [`crate::data::nuscenes::split_scenes`]).
    /// KITTI ignores it and numbers sequences instead.
    pub name: String,
    /// Frames in time order; at least one.
    pub frames: Vec<FrameInput>,
}

/// Checks what both writers need: non-empty scenes, unique names,
/// increasing timestamps, valid boxes, no instance twice in one frame.
pub(crate) fn validate_scenes(scenes: &[SceneInput]) -> Result<(), DataError> {
    let bad = |msg: String| Err(DataError::InvalidInput(msg));
    let mut names = std::collections::HashSet::new();
    for scene in scenes {
        if !names.insert(scene.name.as_str()) {
            return bad(format!("scene name {:?} appears twice", scene.name));
        }
        if scene.frames.is_empty() {
            return bad(format!("scene {:?} has no frames", scene.name));
        }
        for (i, pair) in scene.frames.windows(2).enumerate() {
            if pair[1].timestamp_us <= pair[0].timestamp_us {
                return bad(format!(
                    "scene {:?}: frame {} timestamp does not increase",
                    scene.name,
                    i + 1
                ));
            }
        }
        for (i, frame) in scene.frames.iter().enumerate() {
            for pose in [frame.sensor_to_ego, frame.ego_to_global] {
                if !pose.translation.is_finite() || !pose.rotation.is_finite() {
                    return bad(format!(
                        "scene {:?} frame {i}: pose is not finite",
                        scene.name
                    ));
                }
            }
            let mut ids = std::collections::HashSet::new();
            for b in &frame.boxes {
                let location = format!(
                    "scene {:?} frame {i} instance {}",
                    scene.name, b.instance_id
                );
                b.bbox.validated().map_err(|source| DataError::BadBox {
                    location: location.clone(),
                    source,
                })?;
                if !ids.insert(b.instance_id) {
                    return bad(format!("{location} appears twice in the frame"));
                }
            }
        }
    }
    Ok(())
}
