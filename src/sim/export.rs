//! Turning generated scenes into the writers' input ([`crate::data::SceneInput`]).
//!
//! Split membership is encoded the way the readers decide it: nuScenes scenes are named
//! after official scene names of the wanted split (`train_track` for training, `val` for
//! validation), KITTI scenes are numbered into the wanted split's sequences (0–16 train,
//! 19–20 test, where the SOT protocol evaluates).

use super::agents::AgentKind;
use super::scene::SimScene;
use crate::data::{AnnotatedBox, Category, FrameInput, SceneInput};
use crate::geometry::{Box3, PointCloud};
use crate::options::option_values;
use glam::DVec3;

/// The on-disk format to write.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OutputFormat {
    /// nuScenes v1.0 tables and `.pcd.bin` key frames.
    Nuscenes,
    /// KITTI tracking `velodyne/`, `label_02/`, `calib/`.
    Kitti,
}

option_values!(OutputFormat, "output format", {
    Nuscenes => "nuscenes",
    Kitti => "kitti",
});

/// The dataset category of an agent kind in `format`, or `None` if the format has no such
/// class (KITTI tracking labels only Car, Van, Pedestrian and Cyclist: trucks, buses and
/// trailers stay in the clouds unlabelled).
pub fn category(kind: AgentKind, format: OutputFormat) -> Option<Category> {
    match (kind, format) {
        (AgentKind::Car, _) => Some(Category::Car),
        (AgentKind::Pedestrian, _) => Some(Category::Pedestrian),
        (AgentKind::Cyclist, OutputFormat::Nuscenes) => Some(Category::Bicycle),
        (AgentKind::Cyclist, OutputFormat::Kitti) => Some(Category::Cyclist),
        (AgentKind::Truck, OutputFormat::Nuscenes) => Some(Category::Truck),
        (AgentKind::Bus, OutputFormat::Nuscenes) => Some(Category::Bus),
        (AgentKind::Trailer, OutputFormat::Nuscenes) => Some(Category::Trailer),
        (AgentKind::Truck | AgentKind::Bus | AgentKind::Trailer, OutputFormat::Kitti) => None,
    }
}

/// First timestamp of every scene, µs (an arbitrary epoch in 2018, like nuScenes').
const EPOCH_US: u64 = 1_533_000_000_000_000;

/// Converts `scene` into a writer scene called `name`. With `crop = Some(m)`, only points
/// within `m` metres (per axis) of an annotated box's axis-aligned bounds are kept.
pub fn scene_input(
    scene: &SimScene,
    name: String,
    format: OutputFormat,
    crop: Option<f64>,
) -> SceneInput {
    let sensor_to_ego = scene.sensor_to_ego;
    let frames = scene
        .frames
        .iter()
        .enumerate()
        .map(|(f, frame)| {
            let boxes: Vec<AnnotatedBox> = frame
                .objects
                .iter()
                .filter_map(|o| {
                    Some(AnnotatedBox {
                        instance_id: o.instance,
                        category: category(o.kind, format)?,
                        bbox: o.global_box,
                        num_lidar_pts: o.num_lidar_pts,
                    })
                })
                .collect();
            let points = match crop {
                None => frame.points.clone(),
                Some(margin) => {
                    let to_sensor = scene.sensor_to_global(f).inverse();
                    // Yaw-only poses keep boxes upright; a failure would only drop a crop region.
                    let local: Vec<Box3> = boxes
                        .iter()
                        .filter_map(|b| to_sensor.apply_box(&b.bbox).ok())
                        .collect();
                    crop_near_boxes(&frame.points, &local, margin)
                }
            };
            FrameInput {
                timestamp_us: EPOCH_US + (frame.time_s * 1e6).round() as u64,
                points,
                sensor_to_ego,
                ego_to_global: frame.ego_pose,
                boxes,
            }
        })
        .collect();
    SceneInput { name, frames }
}

/// Keeps the points within `margin` of the axis-aligned bounds of any of `boxes`.
fn crop_near_boxes(cloud: &PointCloud, boxes: &[Box3], margin: f64) -> PointCloud {
    let bounds: Vec<(DVec3, DVec3)> = boxes
        .iter()
        .map(|b| {
            let c = b.corners();
            let lo = c.iter().fold(DVec3::INFINITY, |a, p| a.min(*p)) - DVec3::splat(margin);
            let hi = c.iter().fold(DVec3::NEG_INFINITY, |a, p| a.max(*p)) + DVec3::splat(margin);
            (lo, hi)
        })
        .collect();
    cloud.filter(|p| {
        let q = DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64);
        bounds
            .iter()
            .any(|(lo, hi)| q.cmpge(*lo).all() && q.cmple(*hi).all())
    })
}
