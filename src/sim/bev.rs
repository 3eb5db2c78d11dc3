//! Bird's-eye views of generated scenes (global frame), for people to look at.

use super::agents::AgentKind;
use super::scene::SimScene;
use crate::render::{BevBox, BevContent, BevTrack, category_colour};
use glam::DVec2;
use std::collections::BTreeMap;

/// Display name of a kind, used to pick its colour.
fn kind_name(kind: AgentKind) -> &'static str {
    match kind {
        AgentKind::Car => "car",
        AgentKind::Truck => "truck",
        AgentKind::Bus => "bus",
        AgentKind::Trailer => "trailer",
        AgentKind::Pedestrian => "pedestrian",
        AgentKind::Cyclist => "bicycle",
    }
}

/// Frame `f` of `scene` in the global frame: its points, its boxes, and the trajectories of
/// its objects over frames `0..=f`.
pub fn frame_bev(scene: &SimScene, f: usize) -> BevContent {
    let to_global = scene.sensor_to_global(f);
    let frame = &scene.frames[f];
    let points = (0..frame.points.len())
        .map(|i| to_global.apply(frame.points.xyz(i)))
        .collect();
    let boxes = frame
        .objects
        .iter()
        .map(|o| BevBox {
            bbox: o.global_box,
            rgb: category_colour(kind_name(o.kind)),
            highlight: false,
        })
        .collect();
    let mut paths: BTreeMap<u32, (AgentKind, Vec<DVec2>)> = BTreeMap::new();
    for fr in &scene.frames[..=f] {
        for o in &fr.objects {
            paths
                .entry(o.instance)
                .or_insert((o.kind, Vec::new()))
                .1
                .push(o.global_box.center.truncate());
        }
    }
    let mut tracks: Vec<BevTrack> = paths
        .into_values()
        .filter(|(_, c)| c.len() > 1)
        .map(|(kind, centers)| BevTrack {
            centers,
            rgb: category_colour(kind_name(kind)),
        })
        .collect();
    let ego: Vec<DVec2> = scene.frames[..=f]
        .iter()
        .map(|fr| fr.ego_pose.translation.truncate())
        .collect();
    tracks.push(BevTrack {
        centers: ego,
        rgb: [90, 200, 255],
    });
    BevContent {
        points,
        boxes,
        tracks,
    }
}
