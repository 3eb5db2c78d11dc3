//! The Stage 1 golden fixtures (train/make_stage1_fixtures.py), shared by
//! the Stage 1 and frame-program tests.
#![allow(dead_code)]

use std::path::PathBuf;

use glam::DVec3;
use trajtrack::geometry::{Box3, PointCloud};
use trajtrack::model::stage1::load::{Stage1Weights, load_stage1};
use trajtrack::model::weights::{TensorSelection, TensorSpec, WeightFile};

/// The committed tiny-car fixtures.
const FIXTURES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/stage1");

/// Names another fixture directory, e.g. the full-width one that
/// `train/make_stage1_fixtures.py --preset nuscenes-car --out DIR` writes.
pub const FIXTURES_ENV: &str = "TRAJTRACK_STAGE1_FIXTURES";

/// The fixture's weights and io files: the one `<stem>_io.safetensors` of
/// the directory (`$TRAJTRACK_STAGE1_FIXTURES`, else the committed one) and
/// its `<stem>.safetensors`.
pub fn fixture_paths() -> (PathBuf, PathBuf) {
    let dir = PathBuf::from(std::env::var(FIXTURES_ENV).unwrap_or_else(|_| FIXTURES.to_string()));
    let io: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("fixture directory {}: {e}", dir.display()))
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| p.to_string_lossy().ends_with("_io.safetensors"))
        .collect();
    let [io] = io.as_slice() else {
        panic!(
            "{} must hold one *_io.safetensors, found {io:?}",
            dir.display()
        );
    };
    let weights = io
        .to_string_lossy()
        .replace("_io.safetensors", ".safetensors");
    eprintln!("Stage 1 fixture: {weights}");
    (PathBuf::from(weights), io.clone())
}

/// The dense-crop fixture next to the io file (`<stem>_dense.safetensors`):
/// a current crop of more than 8,192 points under the same weights.
pub fn dense_fixture() -> WeightFile {
    let (_, io) = fixture_paths();
    let dense = io
        .to_string_lossy()
        .replace("_io.safetensors", "_dense.safetensors");
    WeightFile::open(dense).unwrap()
}

/// The fixture's weights and inputs/outputs.
pub fn fixture() -> (Stage1Weights, WeightFile) {
    let (weights, io) = fixture_paths();
    let file = WeightFile::open(weights).unwrap();
    let w = load_stage1(&file).unwrap();
    eprintln!("Stage 1 config: {}", w.config.name);
    (w, WeightFile::open(io).unwrap())
}

/// One of the fixture's tensors, read (and shape-checked) through the loader.
pub fn io_tensor(io: &WeightFile, name: &str, shape: &[usize]) -> Vec<f32> {
    let selection = TensorSelection {
        scope: name.to_string(),
        ..Default::default()
    };
    let set = io
        .check(&[TensorSpec::new(name, shape)], &selection)
        .unwrap();
    set.get(name).unwrap().to_f32()
}

/// The (previous, current) crops, in the reference box frame.
pub fn clouds(io: &WeightFile) -> (PointCloud, PointCloud) {
    let n = io_tensor(io, "point_counts", &[2]);
    let cloud = |name: &str, rows: f32| {
        let flat = io_tensor(io, name, &[rows as usize, 4]);
        PointCloud::from_points(
            flat.chunks_exact(4)
                .map(|p| [p[0], p[1], p[2], p[3]])
                .collect(),
        )
    };
    (cloud("points_prev", n[0]), cloud("points_this", n[1]))
}

/// Box-frame points of `reference` back in the global frame.
pub fn to_global(reference: &Box3, pts: PointCloud) -> PointCloud {
    let v: Vec<[f32; 4]> = pts
        .points()
        .iter()
        .map(|p| {
            let g = reference.to_parent(DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64));
            [g.x as f32, g.y as f32, g.z as f32, p[3]]
        })
        .collect();
    PointCloud::from_points(v)
}
