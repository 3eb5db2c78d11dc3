//! The shipped nuScenes car weights predict no motion for parked cars: on
//! ground-truth pairs (reference = the previous ground-truth box, as the
//! trainer's candidate 0) of simulated parked cars, the mean predicted
//! offset is near zero on every axis. This is the test that would have
//! caught the z sink of the first shipped models (mean z step −0.053 m for
//! cars: BatchNorm running statistics that trailed the weights).
//!
//! Data: simulator seed 77 (no training or evaluation seed), override with
//! `TRAJTRACK_PARKED_SEED`; pairs whose current crop holds more than 5
//! points (the sampler's threshold). Tolerance: |mean| ≤ 0.05 m per axis,
//! and at least 20 pairs. (`lite-kitti-car.safetensors` does not pass yet:
//! mean x +0.131 m on the KITTI preset's 93 parked pairs; it joins this test
//! when it is retrained.)

use crate::common;

use common::gpu;
use std::collections::BTreeMap;
use trajtrack::data::Category;
use trajtrack::geometry::Box3;
use trajtrack::model::stage1::load::load_stage1;
use trajtrack::model::stage1::program::{Stage1Spec, Stage1Tensors};
use trajtrack::model::step::Standalone;
use trajtrack::model::weights::WeightFile;
use trajtrack::sim::{Difficulty, SensorPreset, SimConfig, generate_scene, scene_tracklets};

/// Largest GT step, m, of a parked pair.
const PARKED_STEP: f64 = 0.05;
/// Largest |mean offset| per axis, m.
const TOLERANCE: f64 = 0.05;
/// Point rows the program holds, shared by every pair of a frame and both
/// of its crops: enough that no crop is cut.
const MAX_POINTS: usize = 1 << 21;
/// Frames per scene: pairs (t − 1, t) for t = 1..FRAMES.
const FRAMES: usize = 5;

fn seed() -> u64 {
    let seed = std::env::var("TRAJTRACK_PARKED_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(77);
    eprintln!("simulator seed {seed} (replay with TRAJTRACK_PARKED_SEED={seed})");
    seed
}

/// Mean predicted (dx, dy, dz) and the number of pairs, over the parked
/// cars of scene 0 of `preset`.
fn parked_mean_offset(weights: &str, preset: SensorPreset) -> ([f64; 3], usize) {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/assets/").to_string() + weights;
    let file = WeightFile::open(&path).unwrap_or_else(|e| panic!("{e}"));
    let w = load_stage1(&file).unwrap_or_else(|e| panic!("{e}"));
    let config = SimConfig {
        preset,
        difficulty: Difficulty::Standard,
        frames: FRAMES,
        seed: seed(),
    };
    let scene = generate_scene(&config, 0);
    let tracklets = scene_tracklets(&scene, "parked", &[Category::Car], 0);
    // Parked references per current frame.
    let mut by_frame: BTreeMap<usize, Vec<Box3>> = BTreeMap::new();
    for t in &tracklets {
        for pair in t.frames.windows(2) {
            let (a, b) = (&pair[0], &pair[1]);
            let f = b.meta.frame_index;
            let parked = (b.gt.center - a.gt.center).length() < PARKED_STEP;
            if a.meta.frame_index + 1 == f && parked {
                by_frame.entry(f).or_default().push(a.gt);
            }
        }
    }
    let capacity = by_frame.values().map(Vec::len).max().unwrap_or(1);
    let mut program =
        Standalone::<Stage1Tensors>::new(gpu(), Stage1Spec::new(&w, capacity, MAX_POINTS))
            .unwrap_or_else(|e| panic!("{e}"));
    let (mut sum, mut n) = ([0.0; 3], 0usize);
    for (f, refs) in &by_frame {
        let cloud = |g: usize| {
            let t = tracklets
                .iter()
                .flat_map(|t| &t.frames)
                .find(|fr| fr.meta.frame_index == g)
                .expect("a frame of the scene");
            t.cloud().unwrap_or_else(|e| panic!("{e}")).clone()
        };
        let out = program
            .run_clouds(&cloud(f - 1), &cloud(*f), refs)
            .unwrap_or_else(|e| panic!("{e}"));
        for o in out.iter().filter(|o| o.crop_points[1] > 5) {
            for (s, v) in sum.iter_mut().zip(&o.raw[..3]) {
                *s += f64::from(*v);
            }
            n += 1;
        }
    }
    (sum.map(|s| s / n.max(1) as f64), n)
}

fn check(weights: &str, preset: SensorPreset) {
    let (mean, n) = parked_mean_offset(weights, preset);
    eprintln!("{weights}: {n} parked pairs, mean offset {mean:?} m");
    assert!(n >= 20, "{weights}: only {n} parked pairs");
    for (axis, m) in ["x", "y", "z"].iter().zip(mean) {
        assert!(
            m.abs() <= TOLERANCE,
            "{weights}: mean {axis} offset {m:.4} m on {n} parked pairs (tolerance {TOLERANCE} m)"
        );
    }
}

#[test]
fn nuscenes_car_predicts_no_motion_for_parked_cars() {
    check("lite-car.safetensors", SensorPreset::Nuscenes);
}

#[test]
fn kitti_car_predicts_no_motion_for_parked_cars() {
    check("lite-kitti-car.safetensors", SensorPreset::Kitti);
}
