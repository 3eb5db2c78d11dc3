//! Shared helpers of the IMM tests: the golden fixtures and the relative
//! error of trajectories.
#![allow(dead_code)]

use std::path::PathBuf;

use trajtrack::model::imm::{ImmReference, ImmTarget, ImmWeights, Trajectories};
use trajtrack::model::weights::{TensorSelection, TensorSpec, WeightFile};

/// Targets in each fixture.
pub const FIXTURE_TARGETS: usize = 3;

/// A fixture: small-width weights, inputs, injected ε and PyTorch outputs
/// (`[targets, samples, horizon, 2]` metres).
pub struct Fixture {
    pub model: ImmReference,
    pub targets: Vec<ImmTarget>,
    pub eps: Vec<f64>,
    pub expected_f32: Vec<f64>,
    pub expected_f64: Vec<f64>,
    pub expected_mean_f64: Vec<f64>,
}

/// Path of a file under tests/fixtures/imm.
fn fixture_path(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/imm")
        .join(name)
}

/// Loads the fixture of `variant` (`trajformer` or `mlp`).
pub fn load(variant: &str) -> Fixture {
    let weights = ImmWeights::from_file(fixture_path(&format!("{variant}_small.safetensors")))
        .unwrap_or_else(|e| panic!("{e}"));
    let model = ImmReference::new(weights);
    let c = model.config().clone();
    let (b, h, k, t) = (FIXTURE_TARGETS, c.history_len, c.num_samples, c.horizon);
    let io = WeightFile::open(fixture_path(&format!("{variant}_small_io.safetensors"))).unwrap();
    let specs = [
        TensorSpec::new("history_m", &[b, h, 2]),
        TensorSpec::new("heading", &[b]),
        TensorSpec::new("eps", &[b, k, c.nz]),
        TensorSpec::new("expected_f32", &[b, k, t, 2]),
        TensorSpec::new("expected_f64", &[b, k, t, 2]),
        TensorSpec::new("expected_mean_f64", &[b, 1, t, 2]),
    ];
    let set = io
        .check(&specs, &TensorSelection::default())
        .unwrap_or_else(|e| panic!("{e}"));
    let get = |name: &str| set.get(name).unwrap().to_f64();
    let history = get("history_m");
    let targets = get("heading")
        .iter()
        .enumerate()
        .map(|(i, &heading)| ImmTarget {
            history: history[i * h * 2..(i + 1) * h * 2]
                .chunks_exact(2)
                .map(|p| [p[0], p[1]])
                .collect(),
            heading,
            stream: i as u64,
        })
        .collect();
    Fixture {
        model,
        targets,
        eps: get("eps"),
        expected_f32: get("expected_f32"),
        expected_f64: get("expected_f64"),
        expected_mean_f64: get("expected_mean_f64"),
    }
}

/// Relative error of `got` against the flat golden `[B, K, T, 2]` metres.
pub fn relative_error(got: &[Trajectories], expected: &[f64]) -> f64 {
    let mut max_diff: f64 = 0.0;
    let mut extent: f64 = 0.0;
    let mut golden = expected.chunks_exact(2);
    for traj in got {
        for k in 0..traj.samples {
            for step in 0..traj.horizon {
                let p = traj.position(k, step).unwrap();
                let g = golden.next().expect("golden too short");
                for c in 0..2 {
                    max_diff = max_diff.max((p[c] - g[c]).abs());
                    extent = extent.max((g[c] - traj.origin[c]).abs());
                }
            }
        }
    }
    assert!(golden.next().is_none(), "golden too long");
    assert!(extent > 0.1, "degenerate golden trajectories");
    max_diff / extent
}

/// All positions of `trajs`, flattened like the golden tensors.
pub fn flatten(trajs: &[Trajectories]) -> Vec<f64> {
    trajs
        .iter()
        .flat_map(|t| {
            (0..t.samples)
                .flat_map(move |k| (0..t.horizon).flat_map(move |j| t.position(k, j).unwrap()))
        })
        .collect()
}

/// A few plausible targets: moving and turning boxes in global metres.
pub fn synthetic_targets(n: usize, history_len: usize) -> Vec<ImmTarget> {
    (0..n)
        .map(|i| {
            let (x0, y0) = (300.0 + 97.3 * i as f64, -120.0 + 41.9 * i as f64);
            let (vx, vy) = (1.5 + 0.4 * i as f64, -0.7 + 0.3 * i as f64);
            ImmTarget {
                history: (0..history_len)
                    .map(|t| {
                        let t = t as f64;
                        [x0 + vx * t + 0.05 * t * t, y0 + vy * t]
                    })
                    .collect(),
                heading: vy.atan2(vx),
                stream: 100 + i as u64,
            }
        })
        .collect()
}
