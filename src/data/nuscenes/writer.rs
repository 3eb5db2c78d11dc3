//! Writing a minimal, valid nuScenes v1.0 dataset from [`SceneInput`]s.

use std::collections::BTreeMap;
use std::path::Path;

use serde_json::{Value, json};

use super::tables::LIDAR_CHANNEL;
use crate::data::bin::{NUSCENES_VALUES_PER_POINT, encode_point_bin, write_file};
use crate::data::scene::validate_scenes;
use crate::data::{DataError, SceneInput};

/// The map mask the devkit needs: a 1 × 1 transparent RGBA PNG.
const MAP_MASK_PNG: [u8; 73] = [
    0x89, 0x50, 0x4e, 0x47, 0x0d, 0x0a, 0x1a, 0x0a, 0x00, 0x00, 0x00, 0x0d, 0x49, 0x48, 0x44, 0x52,
    0x00, 0x00, 0x00, 0x01, 0x00, 0x00, 0x00, 0x01, 0x08, 0x06, 0x00, 0x00, 0x00, 0x1f, 0x15, 0xc4,
    0x89, 0x00, 0x00, 0x00, 0x10, 0x49, 0x44, 0x41, 0x54, 0x78, 0x01, 0x01, 0x05, 0x00, 0xfa, 0xff,
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x05, 0x00, 0x01, 0x64, 0x78, 0x95, 0x38, 0x00, 0x00, 0x00,
    0x00, 0x49, 0x45, 0x4e, 0x44, 0xae, 0x42, 0x60, 0x82,
];

/// The 13 tables of a devkit dataset, all written by [`write_dataset`].
pub const DEVKIT_TABLES: [&str; 13] = [
    "attribute",
    "calibrated_sensor",
    "category",
    "ego_pose",
    "instance",
    "log",
    "map",
    "sample",
    "sample_annotation",
    "sample_data",
    "scene",
    "sensor",
    "visibility",
];

/// Token kinds, the first byte of every generated token.
#[derive(Clone, Copy)]
enum Kind {
    Log = 1,
    Scene,
    Sample,
    SampleData,
    EgoPose,
    CalibratedSensor,
    Sensor,
    Category,
    Instance,
    Annotation,
    Map,
}

/// A deterministic 32-hex-digit token.
fn token(kind: Kind, n: usize) -> String {
    format!("{:02x}{n:030x}", kind as u8)
}

/// `tokens[i]` or "" past either end (the devkit's prev/next convention).
fn link(tokens: &[String], i: Option<usize>) -> String {
    i.and_then(|i| tokens.get(i)).cloned().unwrap_or_default()
}

/// One instance being collected: its category name and annotation numbers.
struct InstanceAcc {
    category: &'static str,
    annotations: Vec<usize>,
}

/// Writes `scenes` under `root` as a nuScenes dataset of version `version`
/// (e.g. `v1.0-trainval`): all 13 tables in `<root>/<version>/` and one
/// LIDAR_TOP key frame per frame in `samples/LIDAR_TOP/*.pcd.bin` (5 f32 a
/// point, ring index 0). Every frame is a sample; every (scene,
/// instance_id) an instance, whose annotations chain through `next` in frame
/// order. Boxes are written as given (global). Van and Cyclist cannot be
/// written (nuScenes has no such class).
pub fn write_dataset(root: &Path, version: &str, scenes: &[SceneInput]) -> Result<(), DataError> {
    validate_scenes(scenes)?;
    let mut t: BTreeMap<&str, Vec<Value>> = BTreeMap::new();
    let sensor_token = token(Kind::Sensor, 0);
    t.entry("sensor").or_default().push(json!({
        "token": sensor_token, "channel": LIDAR_CHANNEL, "modality": "lidar"
    }));
    t.insert("attribute", vec![]);
    t.insert(
        "visibility",
        ["v0-40", "v40-60", "v60-80", "v80-100"]
            .iter()
            .enumerate()
            .map(|(i, level)| json!({"token": (i + 1).to_string(), "level": level, "description": "visibility"}))
            .collect(),
    );
    let mut categories: BTreeMap<&'static str, String> = BTreeMap::new();
    let (mut n_sample, mut n_ann, mut n_inst) = (0, 0, 0);
    let mut log_tokens = Vec::new();

    for (s, scene) in scenes.iter().enumerate() {
        let log = token(Kind::Log, s);
        log_tokens.push(log.clone());
        t.entry("log").or_default().push(json!({
            "token": log, "logfile": format!("trajtrack-{}", scene.name), "vehicle": "sim",
            "date_captured": "2026-01-01", "location": "singapore-onenorth"
        }));
        let base = n_sample;
        let samples: Vec<String> = (0..scene.frames.len())
            .map(|i| token(Kind::Sample, base + i))
            .collect();
        n_sample += samples.len();
        let scene_token = token(Kind::Scene, s);
        t.entry("scene").or_default().push(json!({
            "token": scene_token, "log_token": log, "nbr_samples": samples.len(),
            "first_sample_token": samples[0], "last_sample_token": samples[samples.len() - 1],
            "name": scene.name, "description": "written by trajtrack"
        }));

        // Annotation tokens per frame, and the instances of this scene in
        // order of first appearance.
        let mut instances: Vec<(u32, InstanceAcc)> = Vec::new();
        let mut frame_ann: Vec<Vec<usize>> = Vec::new();
        for frame in &scene.frames {
            let mut here = Vec::new();
            for b in &frame.boxes {
                let category =
                    *b.category
                        .nuscenes_names()
                        .first()
                        .ok_or(DataError::UnsupportedCategory {
                            format: "nuScenes",
                            category: b.category,
                        })?;
                let k = match instances.iter().position(|(id, _)| *id == b.instance_id) {
                    Some(k) => k,
                    None => {
                        instances.push((
                            b.instance_id,
                            InstanceAcc {
                                category,
                                annotations: vec![],
                            },
                        ));
                        instances.len() - 1
                    }
                };
                if instances[k].1.category != category {
                    return Err(DataError::InvalidInput(format!(
                        "scene {:?} instance {} changes category",
                        scene.name, b.instance_id
                    )));
                }
                instances[k].1.annotations.push(n_ann);
                here.push(n_ann);
                n_ann += 1;
            }
            frame_ann.push(here);
        }
        // Which instance each annotation number belongs to, and its place
        // in that instance's chain.
        let mut ann_inst: BTreeMap<usize, (usize, usize)> = BTreeMap::new();
        for (k, (_, acc)) in instances.iter().enumerate() {
            for (pos, &a) in acc.annotations.iter().enumerate() {
                ann_inst.insert(a, (k, pos));
            }
        }
        let inst_tokens: Vec<String> = (0..instances.len())
            .map(|k| token(Kind::Instance, n_inst + k))
            .collect();
        n_inst += instances.len();

        for (f, frame) in scene.frames.iter().enumerate() {
            let n = samples.len();
            let prev = f.checked_sub(1);
            t.entry("sample").or_default().push(json!({
                "token": samples[f], "timestamp": frame.timestamp_us, "scene_token": scene_token,
                "prev": link(&samples, prev), "next": link(&samples, (f + 1 < n).then_some(f + 1))
            }));
            let ego = token(Kind::EgoPose, base + f);
            let cs = token(Kind::CalibratedSensor, base + f);
            let sd_tokens: Vec<String> =
                (0..n).map(|i| token(Kind::SampleData, base + i)).collect();
            let sd = sd_tokens[f].clone();
            let sd_prev = link(&sd_tokens, prev);
            let sd_next = link(&sd_tokens, (f + 1 < n).then_some(f + 1));
            let ego_pose = frame.ego_to_global;
            t.entry("ego_pose").or_default().push(json!({
                "token": ego, "timestamp": frame.timestamp_us,
                "rotation": ego_pose.wxyz(), "translation": ego_pose.translation.to_array()
            }));
            t.entry("calibrated_sensor").or_default().push(json!({
                "token": cs, "sensor_token": sensor_token,
                "translation": frame.sensor_to_ego.translation.to_array(),
                "rotation": frame.sensor_to_ego.wxyz(), "camera_intrinsic": []
            }));
            let filename = format!(
                "samples/{LIDAR_CHANNEL}/{}__{LIDAR_CHANNEL}__{}.pcd.bin",
                scene.name, frame.timestamp_us
            );
            write_file(
                &root.join(&filename),
                &encode_point_bin(&frame.points, NUSCENES_VALUES_PER_POINT),
            )?;
            t.entry("sample_data").or_default().push(json!({
                "token": sd, "sample_token": samples[f], "ego_pose_token": ego,
                "calibrated_sensor_token": cs, "timestamp": frame.timestamp_us, "fileformat": "pcd",
                "is_key_frame": true, "height": 0, "width": 0, "filename": filename,
                "prev": sd_prev, "next": sd_next
            }));
            for (b, &a) in frame.boxes.iter().zip(&frame_ann[f]) {
                let (k, pos) = ann_inst[&a];
                let chain = &instances[k].1.annotations;
                let ann_link = |p: Option<usize>| {
                    p.and_then(|p| chain.get(p))
                        .map(|&x| token(Kind::Annotation, x))
                        .unwrap_or_default()
                };
                t.entry("sample_annotation").or_default().push(json!({
                    "token": token(Kind::Annotation, a), "sample_token": samples[f],
                    "instance_token": inst_tokens[k], "visibility_token": "4", "attribute_tokens": [],
                    "translation": b.bbox.center.to_array(), "size": b.bbox.size.to_array(),
                    "rotation": b.bbox.quaternion(), "prev": ann_link(pos.checked_sub(1)),
                    "next": ann_link(Some(pos + 1)), "num_lidar_pts": b.num_lidar_pts, "num_radar_pts": 0
                }));
            }
        }
        for (k, (_, acc)) in instances.iter().enumerate() {
            let n_cat = categories.len();
            let cat = categories
                .entry(acc.category)
                .or_insert_with(|| token(Kind::Category, n_cat))
                .clone();
            t.entry("instance").or_default().push(json!({
                "token": inst_tokens[k], "category_token": cat, "nbr_annotations": acc.annotations.len(),
                "first_annotation_token": token(Kind::Annotation, acc.annotations[0]),
                "last_annotation_token": token(Kind::Annotation, acc.annotations[acc.annotations.len() - 1])
            }));
        }
    }
    t.insert(
        "category",
        categories
            .iter()
            .enumerate()
            .map(|(i, (name, tok))| json!({"token": tok, "name": name, "description": name, "index": i}))
            .collect(),
    );
    // The devkit checks at load time that each map's mask image exists.
    let map_file = "maps/trajtrack.png";
    write_file(&root.join(map_file), &MAP_MASK_PNG)?;
    t.insert(
        "map",
        vec![json!({"token": token(Kind::Map, 0), "log_tokens": log_tokens, "category": "semantic_prior", "filename": map_file})],
    );
    for name in DEVKIT_TABLES {
        let records = t.remove(name).unwrap_or_default();
        let bytes = serde_json::to_vec_pretty(&Value::Array(records))
            .map_err(|e| DataError::InvalidInput(format!("table {name}: {e}")))?;
        write_file(&root.join(version).join(format!("{name}.json")), &bytes)?;
    }
    Ok(())
}

#[cfg(all(test, feature = "render"))]
mod tests {
    use super::MAP_MASK_PNG;

    #[test]
    fn map_mask_is_the_encoding_of_one_transparent_pixel() {
        let pixel = tiny_skia::Pixmap::new(1, 1).expect("1 x 1 pixmap");
        assert_eq!(pixel.encode_png().expect("encodes"), MAP_MASK_PNG);
    }
}
