//! Training and inference build the same Stage 1 input for the same pair.
//!
//! `train/make_input_fixture.py` ran the trainer's sampler (candidate 0: the
//! reference box is the previous frame's ground truth, unperturbed; no
//! flip) on the first pairs (frames 0 → 1) of the car tracklets of a small
//! simulated nuScenes-preset set, with the crop range of the tiny test
//! weights. Here the same set is simulated again, opened with the library's
//! dataset opener, and each pair goes through the tracker's Stage 1 path
//! (`Standalone::run_clouds`: the tracker's cut, upload and GPU crop) with the
//! first box as the reference, as the tracker's first step has it; the
//! crops are read back from the GPU. Any difference in which frame enters
//! as "previous", the crop range, the box frame, the yaw sign, the point
//! features (intensity) or the box size input shows here.
//!
//! Tolerances: the same points are kept (equal counts), each pair of
//! partners agreeing to 1e-5 m on every coordinate and exactly in
//! intensity; the sizes agree to 1e-6 m. This test found the trainer's
//! nuScenes reader transforming clouds in f64 while the tracker's reader
//! (and the devkit) rounds to f32 after each step: 1.1e-4 m apart on most
//! points at the simulated scenes' 700–1,400 m global coordinates.
//! (Stage 1's outputs are not compared: with the random test weights they
//! swing by 1e-3 relative for 5e-7 m of input difference.)

use crate::cli_common;
use crate::common;
use crate::stage1_common;

use std::path::{Path, PathBuf};

use common::gpu;
use stage1_common::io_tensor;
use trajtrack::data::Category;
use trajtrack::data::Dataset;
use trajtrack::model::stage1::load::load_stage1;
use trajtrack::model::stage1::program::{Stage1Spec, Stage1Tensors};
use trajtrack::model::step::Standalone;
use trajtrack::model::weights::WeightFile;

const FIXTURE: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/fixtures/train/pair_input.safetensors"
);
const WEIGHTS: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/fixtures/stage1/tiny_car.safetensors"
);

/// Tolerance on a kept point's box-frame coordinates, m: the GPU's f32
/// rotation against the trainer's f64 one (as in `tests/kernels/sparse_ops.rs`).
const POINT_TOL_M: f32 = 1e-5;

/// The fixture's `pairs` metadata (see train/make_input_fixture.py).
#[derive(serde::Deserialize)]
struct Pairs {
    simulate: Vec<String>,
    tokens: Vec<String>,
    cloud_points: Vec<[usize; 2]>,
}

/// The fixture's tensor `name`, as f32, in the shape the file gives it.
fn tensor(fixture: &WeightFile, name: &str) -> Vec<f32> {
    let shape = fixture
        .shape(name)
        .unwrap_or_else(|| panic!("no tensor {name}"))
        .to_vec();
    io_tensor(fixture, name, &shape)
}

/// A [N, 4] crop of the fixture, as points.
fn points(fixture: &WeightFile, name: &str) -> Vec<[f32; 4]> {
    tensor(fixture, name)
        .chunks_exact(4)
        .map(|p| [p[0], p[1], p[2], p[3]])
        .collect()
}

/// Asserts that two crops hold the same points (see the tolerances above):
/// the same number, and a one-to-one matching that pairs each tracker
/// point with a trainer point within [`POINT_TOL_M`] on every coordinate
/// and of the same intensity.
fn assert_same_crop(what: &str, tracker: &[[f32; 4]], trainer: &[[f32; 4]]) {
    assert_eq!(tracker.len(), trainer.len(), "{what}: kept points");
    let mut used = vec![false; trainer.len()];
    let mut worst = 0.0f32;
    for a in tracker {
        let distance = |b: &[f32; 4]| (0..3).map(|k| (a[k] - b[k]).abs()).fold(0.0, f32::max);
        let nearest = trainer
            .iter()
            .enumerate()
            .filter(|(j, b)| !used[*j] && b[3] == a[3])
            .map(|(j, b)| (j, distance(b)))
            .min_by(|x, y| x.1.total_cmp(&y.1))
            .filter(|&(_, d)| d <= POINT_TOL_M);
        let Some((j, d)) = nearest else {
            panic!("{what}: tracker point {a:?} has no trainer point within {POINT_TOL_M:.0e} m");
        };
        used[j] = true;
        worst = worst.max(d);
    }
    eprintln!(
        "{what}: {} points, max coordinate difference {worst:.2e} m (tolerance {POINT_TOL_M:.0e} m)",
        trainer.len()
    );
}

/// Simulates the fixture's data set into a scratch folder.
fn simulate(args: &[String]) -> PathBuf {
    let dir = cli_common::scratch("train-inference-input");
    let out = dir.to_str().expect("utf-8 temp dir").to_string();
    let mut all: Vec<&str> = vec!["simulate", "--quiet"];
    all.extend(args.iter().map(String::as_str));
    all.extend(["--out", &out]);
    cli_common::ok(&cli_common::trajtrack(&all));
    dir
}

#[test]
fn the_tracker_builds_the_trainers_input_for_the_same_pair() {
    let fixture = WeightFile::open(FIXTURE).unwrap();
    let pairs: Pairs = fixture.config_section("pairs").unwrap();
    let dir = simulate(&pairs.simulate);

    let data = Dataset::open(Path::new(&dir), None, "v1.0-trainval").unwrap();
    let tracklets = data
        .tracklets(data.default_split(), &[Category::Car], 0)
        .unwrap();
    let weights = load_stage1(&WeightFile::open(WEIGHTS).unwrap()).unwrap();
    let mut program =
        Standalone::<Stage1Tensors>::new(gpu(), Stage1Spec::new(&weights, 1, 1 << 16)).unwrap();

    for (i, token) in pairs.tokens.iter().enumerate() {
        let tracklet = tracklets
            .iter()
            .find(|t| &t.id == token)
            .unwrap_or_else(|| {
                panic!("tracklet {token} of the fixture is not in the simulated set")
            });
        let prev = tracklet.frames[0].cloud().unwrap();
        let this = tracklet.frames[1].cloud().unwrap();
        assert_eq!(
            [prev.len(), this.len()],
            pairs.cloud_points[i],
            "pair {i}: the raw clouds differ from the fixture's, so the simulator changed; \
             regenerate the fixture (train/make_input_fixture.py)"
        );
        let reference = tracklet.frames[0].gt;
        let wlh = tensor(&fixture, &format!("wlh.{i}"));
        let size = [reference.size.x, reference.size.y, reference.size.z];
        for (a, b) in size.iter().zip(&wlh) {
            assert!(
                (a - f64::from(*b)).abs() < 1e-6,
                "pair {i}: box size {size:?} vs the trainer's {wlh:?}"
            );
        }

        program.run_clouds(prev, this, &[reference]).unwrap();
        let [tracker_prev, tracker_this] = program.crops().swap_remove(0);
        for (frame, got) in [("prev", tracker_prev), ("this", tracker_this)] {
            let what = format!("pair {i} ({token}) {frame}");
            assert_same_crop(&what, &got, &points(&fixture, &format!("{frame}.{i}")));
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}
