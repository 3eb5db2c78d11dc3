//! The Stage 1 golden fixtures (train/make_stage1_fixtures.py), shared by
//! the Stage 1 and frame-program tests.
#![allow(dead_code)]

use trajtrack::geometry::PointCloud;
use trajtrack::model::stage1::load::{Stage1Weights, load_stage1};
use trajtrack::model::weights::{TensorSelection, TensorSpec, WeightFile};

const FIXTURES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/stage1");

/// The tiny-car weights and the fixture's inputs/outputs.
pub fn fixture() -> (Stage1Weights, WeightFile) {
    let file = WeightFile::open(format!("{FIXTURES}/tiny_car.safetensors")).unwrap();
    let w = load_stage1(&file).unwrap();
    assert_eq!(w.config.name, "tiny-car");
    (
        w,
        WeightFile::open(format!("{FIXTURES}/tiny_car_io.safetensors")).unwrap(),
    )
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
