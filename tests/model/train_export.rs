//! The trainer's export (train/train.py `export`) loads in Rust and gives the
//! PyTorch outputs: fixtures from train/make_train_fixtures.py, a tiny Stage 1
//! and a tiny IMM trained a few steps and exported into ONE file.
//! Tolerances: Stage 1 relative L2 ≤ 1e-3 (f32 GPU chain vs f32 PyTorch, as
//! the Stage 1 golden step test), also for the output minus its bias; IMM max |Δ| ≤ 1e-6 m of the offsets from the
//! newest history point (f64 vs f64, same f32 weights).

use crate::common;

use common::{assert_close, gpu};
use glam::DVec3;
use trajtrack::geometry::{Box3, PointCloud};
use trajtrack::model::imm::{ImmReference, ImmTarget, ImmWeights, Latent};
use trajtrack::model::stage1::config::Stage1Config;
use trajtrack::model::stage1::load::load_stage1;
use trajtrack::model::stage1::program::{Stage1Spec, Stage1Tensors};
use trajtrack::model::step::Standalone;
use trajtrack::model::weights::{TensorSelection, TensorSpec, WeightFile};

const FIXTURES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/train");

fn open(name: &str) -> WeightFile {
    WeightFile::open(format!("{FIXTURES}/{name}")).unwrap_or_else(|e| panic!("{e}"))
}

/// One float tensor of the io fixture, shape-checked.
fn io_tensor(io: &WeightFile, name: &str, shape: &[usize]) -> Vec<f64> {
    let selection = TensorSelection {
        scope: name.to_string(),
        ..Default::default()
    };
    let set = io
        .check(&[TensorSpec::new(name, shape)], &selection)
        .unwrap_or_else(|e| panic!("{e}"));
    set.get(name).unwrap().to_f64()
}

/// A box-frame crop of the fixture put back into the global frame of `reference`.
fn global_cloud(io: &WeightFile, name: &str, rows: usize, reference: &Box3) -> PointCloud {
    let flat = io_tensor(io, name, &[rows, 4]);
    PointCloud::from_points(
        flat.chunks_exact(4)
            .map(|p| {
                let g = reference.to_parent(DVec3::new(p[0], p[1], p[2]));
                [g.x as f32, g.y as f32, g.z as f32, p[3] as f32]
            })
            .collect(),
    )
}

#[test]
fn exported_stage1_matches_pytorch() {
    let file = open("tiny_export.safetensors");
    let w = load_stage1(&file).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(w.config.name, "tiny-car");
    let io = open("tiny_export_io.safetensors");
    let counts = io_tensor(&io, "point_counts", &[2]);
    let wlh = io_tensor(&io, "wlh", &[1, 3]);
    let reference = Box3::new(
        DVec3::new(20.0, 5.0, 0.8),
        DVec3::new(wlh[0], wlh[1], wlh[2]),
        0.4,
    );
    let prev = global_cloud(&io, "points_prev", counts[0] as usize, &reference);
    let this = global_cloud(&io, "points_this", counts[1] as usize, &reference);
    let mut step = Standalone::<Stage1Tensors>::new(gpu(), Stage1Spec::new(&w, 1, 1024)).unwrap();
    let out = step.run_clouds(&prev, &this, &[reference]).unwrap();
    let expected = io_tensor(&io, "output", &[1, 6]);
    assert_close(
        "exported tiny Stage 1 step vs PyTorch",
        &out[0].raw,
        &expected,
        1e-3,
    );
    // The output sits close to the last layer's bias; the part the network
    // adds to it must match too.
    let bias = io_tensor(&file, "head.regression_head.9.bias", &[6]);
    let added: Vec<f32> = out[0]
        .raw
        .iter()
        .zip(&bias)
        .map(|(&o, &b)| (o as f64 - b) as f32)
        .collect();
    let expected_added: Vec<f64> = expected.iter().zip(&bias).map(|(e, b)| e - b).collect();
    assert_close(
        "exported tiny Stage 1 step minus the output bias",
        &added,
        &expected_added,
        1e-3,
    );
}

#[test]
fn exported_imm_matches_pytorch() {
    let file = open("tiny_export.safetensors");
    let model =
        ImmReference::new(ImmWeights::from_weights(&file).unwrap_or_else(|e| panic!("{e}")));
    let c = model.config().clone();
    let (b, h, k, t) = (2, c.history_len, c.num_samples, c.horizon);
    let io = open("tiny_export_io.safetensors");
    let history = io_tensor(&io, "history_m", &[b, h, 2]);
    let heading = io_tensor(&io, "heading", &[b]);
    let eps = io_tensor(&io, "eps", &[b, k, c.nz]);
    let expected = io_tensor(&io, "expected_f64", &[b, k, t, 2]);
    let targets: Vec<ImmTarget> = (0..b)
        .map(|i| ImmTarget {
            history: history[i * h * 2..(i + 1) * h * 2]
                .chunks_exact(2)
                .map(|p| [p[0], p[1]])
                .collect(),
            heading: heading[i],
            stream: i as u64,
        })
        .collect();
    let got = model
        .predict(
            &targets,
            &Latent::Injected {
                eps: &eps,
                samples: k,
            },
        )
        .unwrap();
    let mut max_diff: f64 = 0.0;
    let mut reach: f64 = 0.0;
    for (i, traj) in got.iter().enumerate() {
        let last = &history[(i * h + h - 1) * 2..(i * h + h) * 2];
        for s in 0..k {
            for j in 0..t {
                let p = traj.position(s, j).unwrap();
                let e = &expected[((i * k + s) * t + j) * 2..][..2];
                for d in 0..2 {
                    max_diff = max_diff.max((p[d] - e[d]).abs());
                    reach = reach.max((e[d] - last[d]).abs());
                }
            }
        }
    }
    eprintln!("exported tiny IMM vs PyTorch: max |Δ| {max_diff:.3e} m, reach {reach:.3} m");
    assert!(reach > 0.1, "the trajectories must move ({reach} m)");
    assert!(max_diff <= 1e-6, "max |Δ| {max_diff} m");
}

#[test]
fn shipped_lite_weights_load() {
    // assets/lite-{car,pedestrian,kitti-car}.safetensors: both parts from
    // one file, with the Rust lite presets and an IMM config that validates,
    // with the online alignment (history ends at t − 1).
    for category in ["car", "pedestrian", "kitti-car"] {
        let path = format!(
            "{}/assets/lite-{category}.safetensors",
            env!("CARGO_MANIFEST_DIR")
        );
        let file = WeightFile::open(&path).unwrap_or_else(|e| panic!("{e}"));
        let w = load_stage1(&file).unwrap_or_else(|e| panic!("{e}"));
        let name = format!("lite-{category}");
        assert_eq!(
            Some(w.config.clone()),
            Stage1Config::preset(&name),
            "{path}"
        );
        let imm = ImmWeights::from_weights(&file).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(imm.config().model_dim, 64, "{path}: the lite IMM");
        assert_eq!(
            imm.config().alignment.current_future_index,
            0,
            "{path}: the online alignment"
        );
    }
}
