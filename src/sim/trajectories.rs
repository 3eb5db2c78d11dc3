//! Box trajectories of a generated scene, in the frame its dataset format
//! stores boxes in, for training a motion model without point clouds.

use super::export::{OutputFormat, category};
use super::scene::SimScene;
use crate::data::Category;
use crate::geometry::Box3;
use std::collections::BTreeMap;

/// One annotated instance's boxes over the frames it is annotated in.
#[derive(Clone, Debug, PartialEq)]
pub struct SimTrajectory {
    /// Instance id within the scene.
    pub instance: u32,
    /// Dataset category.
    pub category: Category,
    /// Frame index of each box, increasing.
    pub frames: Vec<usize>,
    /// The boxes: global frame for nuScenes, each frame's sensor (velodyne)
    /// frame for KITTI, as the writers of those formats store them.
    pub boxes: Vec<Box3>,
}

/// The trajectories of `categories` in `scene`, in order of first appearance.
pub fn scene_trajectories(
    scene: &SimScene,
    format: OutputFormat,
    categories: &[Category],
) -> Vec<SimTrajectory> {
    let mut order = Vec::new();
    let mut by_instance: BTreeMap<u32, SimTrajectory> = BTreeMap::new();
    for (f, frame) in scene.frames.iter().enumerate() {
        let to_sensor = scene.sensor_to_global(f).inverse();
        for o in &frame.objects {
            let Some(c) = category(o.kind, format).filter(|c| categories.contains(c)) else {
                continue;
            };
            let b = match format {
                OutputFormat::Nuscenes => o.global_box,
                // Yaw-only poses keep boxes upright; a failure would only drop a box.
                OutputFormat::Kitti => match to_sensor.apply_box(&o.global_box) {
                    Ok(b) => b,
                    Err(_) => continue,
                },
            };
            let t = by_instance.entry(o.instance).or_insert_with(|| {
                order.push(o.instance);
                SimTrajectory {
                    instance: o.instance,
                    category: c,
                    frames: Vec::new(),
                    boxes: Vec::new(),
                }
            });
            t.frames.push(f);
            t.boxes.push(b);
        }
    }
    order
        .into_iter()
        .filter_map(|i| by_instance.remove(&i))
        .collect()
}
