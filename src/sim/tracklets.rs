//! Tracklets straight from generated scenes, without writing a dataset:
//! the same tracklets the nuScenes reader forms from the simulator's files
//! (every instance of a category, its annotated frames in order, the first
//! one holding at least `min_points` points), with clouds in the global
//! frame shared in memory by all tracklets of a frame.

use std::collections::BTreeMap;
use std::sync::Arc;

use super::export::{OutputFormat, category};
use super::scene::SimScene;
use crate::data::{Category, CloudSource, Frame, FrameMeta, Tracklet};

/// The tracklets of `categories` in `scene` (called `name` in ids and frame
/// metadata), in order of first appearance.
pub fn scene_tracklets(
    scene: &SimScene,
    name: &str,
    categories: &[Category],
    min_points: u32,
) -> Vec<Tracklet> {
    let clouds: Vec<Arc<_>> = (0..scene.frames.len())
        .map(|f| {
            let mut cloud = scene.frames[f].points.clone();
            cloud.transform(&scene.sensor_to_global(f));
            Arc::new(cloud)
        })
        .collect();
    let mut order = Vec::new();
    let mut by_instance: BTreeMap<u32, Tracklet> = BTreeMap::new();
    for (f, frame) in scene.frames.iter().enumerate() {
        for o in &frame.objects {
            let Some(c) = category(o.kind, OutputFormat::Nuscenes) else {
                continue;
            };
            if !categories.contains(&c) {
                continue;
            }
            let t = by_instance.entry(o.instance).or_insert_with(|| {
                order.push(o.instance);
                Tracklet {
                    id: format!("{name}/{}", o.instance),
                    category: c,
                    frames: Vec::new(),
                }
            });
            let meta = FrameMeta {
                scene: name.to_string(),
                frame_index: f,
                annotation_token: String::new(),
                num_lidar_pts: Some(i64::from(o.num_lidar_pts)),
            };
            let source = CloudSource::Memory(Arc::clone(&clouds[f]));
            t.frames.push(Frame::new(o.global_box, meta, source, None));
        }
    }
    order
        .into_iter()
        .filter_map(|i| by_instance.remove(&i))
        .filter(|t| {
            t.frames
                .first()
                .and_then(|f| f.meta.num_lidar_pts)
                .is_some_and(|n| n >= i64::from(min_points))
        })
        .collect()
}
