//! A TrajTrack weight file for tests: the tiny-car Stage 1 fixture and the
//! small TrajFormer IMM fixture joined into one file, as the shipped
//! weights are (one `config` with `stage1` and `imm` sections), and clouds
//! of moving cars.
#![allow(dead_code)]

use glam::DVec3;
use safetensors::{SafeTensors, serialize_to_file};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use trajtrack::geometry::{Box3, PointCloud};

const FIXTURES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures");

/// Writes the joined weight file into `dir` and returns its path.
pub fn joined_weights(dir: &Path) -> PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    let stage1 = std::fs::read(format!("{FIXTURES}/stage1/tiny_car.safetensors")).unwrap();
    let imm = std::fs::read(format!("{FIXTURES}/imm/trajformer_small.safetensors")).unwrap();
    let mut config = serde_json::Map::new();
    let mut tensors = Vec::new();
    for bytes in [&stage1, &imm] {
        let (_, meta) = SafeTensors::read_metadata(bytes).unwrap();
        let text = &meta.metadata().as_ref().unwrap()["config"];
        let section: serde_json::Map<String, serde_json::Value> =
            serde_json::from_str(text).unwrap();
        config.extend(section);
        let st = SafeTensors::deserialize(bytes).unwrap();
        for (name, view) in st.tensors() {
            tensors.push((
                name,
                view.dtype(),
                view.shape().to_vec(),
                view.data().to_vec(),
            ));
        }
    }
    let views: Vec<(String, safetensors::tensor::TensorView)> = tensors
        .iter()
        .map(|(n, d, s, b)| {
            (
                n.clone(),
                safetensors::tensor::TensorView::new(*d, s.clone(), b).unwrap(),
            )
        })
        .collect();
    let meta = HashMap::from([(
        "config".to_string(),
        serde_json::Value::Object(config).to_string(),
    )]);
    let path = dir.join("tiny-trajtrack.safetensors");
    serialize_to_file(views, Some(meta), &path).unwrap();
    path
}

/// A car-sized box at (x, y), heading +x.
pub fn car(x: f64, y: f64) -> Box3 {
    Box3::new(DVec3::new(x, y, 0.8), DVec3::new(1.9, 4.5, 1.6), 0.0)
}

/// Points on the two visible sides of `b`.
pub fn surface(b: &Box3) -> Vec<[f32; 4]> {
    let mut pts = Vec::new();
    for i in 0..12 {
        for k in 0..4 {
            let (u, v) = (i as f64 / 11.0 - 0.5, k as f64 / 3.0 - 0.5);
            for local in [
                DVec3::new(u * b.l(), -b.w() / 2.0, v * b.h()),
                DVec3::new(-b.l() / 2.0, u * b.w(), v * b.h()),
            ] {
                let p = b.to_parent(local);
                pts.push([p.x as f32, p.y as f32, p.z as f32, 50.0]);
            }
        }
    }
    pts
}

/// One frame with every box's surface points.
pub fn frame(boxes: &[Box3]) -> PointCloud {
    PointCloud::from_points(boxes.iter().flat_map(surface).collect())
}
