//! Random Stage 1 weights of any preset, for timing and for tests: the
//! backbone is built from random official-name tensors through the same
//! loader a weights file goes through (so folding is the real one), the
//! dense tail by [`DenseTailWeights::random`].

use super::config::Stage1Config;
use super::dense::DenseTailWeights;
use super::load::{Stage1Weights, backbone_weights};
use super::names::stage1_tensors;
use crate::model::nn::ParamSource;
use crate::model::weights::TensorSpec;
use rand::Rng;
use std::convert::Infallible;

/// A random official-name tensor of `spec`'s shape; `is_bn` says whether
/// it is a batch-norm parameter (one of four under a common prefix).
///
/// - batch-norm parameters are the identity (γ = 1, β = 0, μ = 0, σ² = 1),
///   so folding leaves the conv at its own scale;
/// - other vectors (biases) are U(±0.1);
/// - weights (rank ≥ 2, output channel first) are He-uniform,
///   U(±√(6 / fan_in)) with fan_in the product of all but the first
///   dimension, so activations stay bounded through the ReLU stacks.
fn random_tensor(spec: &TensorSpec, is_bn: bool, rng: &mut impl Rng) -> Vec<f32> {
    let n = spec.numel();
    let field = spec.name.rsplit('.').next().unwrap_or_default();
    match (spec.shape.len(), field) {
        (1, "weight" | "running_var") if is_bn => vec![1.0; n],
        (1, "bias" | "running_mean") if is_bn => vec![0.0; n],
        (1, _) => (0..n).map(|_| rng.random_range(-0.1..0.1)).collect(),
        _ => {
            let fan_in = (n / spec.shape[0].max(1)).max(1);
            let a = (6.0 / fan_in as f32).sqrt();
            (0..n).map(|_| rng.random_range(-a..a)).collect()
        }
    }
}

/// Random official-name tensors of a config's table ([`random_tensor`]).
struct RandomSource<'r, R> {
    specs: Vec<TensorSpec>,
    rng: &'r mut R,
}

impl<R: Rng> ParamSource<f32> for RandomSource<'_, R> {
    type Error = Infallible;

    fn take(&mut self, name: &str, _shape: &[usize]) -> Result<Vec<f32>, Infallible> {
        // The loader asks only for names of `stage1_tensors(config)`.
        let spec = self
            .specs
            .iter()
            .find(|s| s.name == name)
            .cloned()
            .unwrap_or_else(|| TensorSpec::new(name, &[0]));
        let prefix = name.rsplit_once('.').map_or(name, |(p, _)| p);
        let running_var = format!("{prefix}.running_var");
        let is_bn = self.specs.iter().any(|s| s.name == running_var);
        Ok(random_tensor(&spec, is_bn, self.rng))
    }
}

impl Stage1Weights {
    /// Random weights of the right shapes for `config` (see
    /// `random_tensor` for the scales of the backbone tensors and
    /// [`DenseTailWeights::random`] for the dense tail).
    pub fn random(config: &Stage1Config, rng: &mut impl Rng) -> Self {
        let mut src = RandomSource {
            specs: stage1_tensors(config),
            rng,
        };
        let backbone = match backbone_weights(config, &mut src) {
            Ok(b) => b,
            Err(never) => match never {},
        };
        let dense = DenseTailWeights::random(config, src.rng);
        Self {
            config: config.clone(),
            backbone,
            dense,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn random_weights_have_the_preset_shapes_and_bounded_values() {
        for preset in ["nuscenes-car", "lite-car", "nuscenes-pedestrian"] {
            let cfg = Stage1Config::preset(preset).unwrap();
            let w = Stage1Weights::random(&cfg, &mut ChaCha8Rng::seed_from_u64(7));
            let c = cfg.backbone_channels;
            assert_eq!(
                (w.backbone.conv_input.cin, w.backbone.conv_input.cout),
                (4, c[0])
            );
            assert_eq!(w.backbone.conv_input.w.len(), 27 * 4 * c[0]);
            for (i, stage) in w.backbone.stages.iter().enumerate() {
                assert_eq!(stage.down.is_some(), i > 0, "{preset} stage {i}");
                for blk in &stage.blocks {
                    assert_eq!(blk.conv1.w.len(), 27 * c[i + 1] * c[i + 1]);
                    // Identity BN folds to a scale of 1/√(1 + 1e-3); the
                    // block biases are U(±0.1).
                    assert!(blk.conv1.b.iter().all(|b| b.abs() <= 0.1));
                    let bound = (6.0 / (27 * c[i + 1]) as f32).sqrt();
                    assert!(blk.conv2.w.iter().all(|v| v.abs() <= bound));
                    assert!(blk.conv2.w.iter().any(|v| v.abs() > bound / 4.0));
                }
            }
            let down = w.backbone.stages[3].down.as_ref().unwrap();
            assert_eq!((down.cin, down.cout), (c[3], c[4]));
            // Entry convs have no bias: the folded bias is β − s·μ = 0.
            assert!(down.b.iter().all(|&b| b == 0.0));
            assert_eq!(w.dense.fuser.len(), 9);
            assert_eq!(w.dense.conv_out.cin, cfg.bev_in_channels());
        }
    }

    #[test]
    fn the_same_seed_gives_the_same_weights() {
        let cfg = Stage1Config::preset("lite-car").unwrap();
        let a = Stage1Weights::random(&cfg, &mut ChaCha8Rng::seed_from_u64(3));
        let b = Stage1Weights::random(&cfg, &mut ChaCha8Rng::seed_from_u64(3));
        let c = Stage1Weights::random(&cfg, &mut ChaCha8Rng::seed_from_u64(4));
        assert_eq!(
            a.backbone.stages[2].blocks[1].conv2.w,
            b.backbone.stages[2].blocks[1].conv2.w
        );
        assert_ne!(
            a.backbone.stages[2].blocks[1].conv2.w,
            c.backbone.stages[2].blocks[1].conv2.w
        );
        assert_eq!(a.dense.head[0].w, b.dense.head[0].w);
    }
}
