//! The f64 CPU reference of IMM inference (docs/imm.md §2, §4–§6, §10), following
//! the literal schedule: 12 full decoder passes, each recomputing every
//! position (the self-attention has no causal mask). It reads the same
//! [`ImmWeights`] as the GPU path and stands beside it, as the check.

use super::call::{ImmError, ImmTarget, PreparedTarget, Trajectories, prepare_batch};
use super::config::ImmConfig;
use super::latent::Latent;
use super::network::Context;
use super::weights::ImmWeights;

/// The f64 CPU reference forward of the IMM over its weights.
#[derive(Clone)]
pub struct ImmReference {
    weights: ImmWeights,
}

impl ImmReference {
    /// The reference forward of `weights`.
    pub fn new(weights: ImmWeights) -> Self {
        Self { weights }
    }

    /// The weights it evaluates.
    pub fn weights(&self) -> &ImmWeights {
        &self.weights
    }

    /// The configuration of its weights.
    pub fn config(&self) -> &ImmConfig {
        self.weights.config()
    }

    /// Predicts trajectories for every target, each independently.
    pub fn predict(
        &self,
        targets: &[ImmTarget],
        latent: &Latent,
    ) -> Result<Vec<Trajectories>, ImmError> {
        let k = latent.sample_count(self.config());
        prepare_batch(self.config(), targets, latent)?
            .iter()
            .map(|(inputs, eps)| Ok(self.predict_one(inputs, eps, k)))
            .collect()
    }

    fn predict_one(&self, target: &PreparedTarget, eps: &[f64], samples: usize) -> Trajectories {
        let context = self.weights.network().encode(&target.features);
        let prior = self.weights.network().prior(&context);
        let (mu, logvar) = prior.split_at(self.config().nz);
        let mut scene_norm = Vec::with_capacity(samples * self.config().horizon * 2);
        for eps_k in eps.chunks_exact(self.config().nz) {
            let z: Vec<f64> = mu
                .iter()
                .zip(logvar)
                .zip(eps_k)
                .map(|((m, lv), e)| m + (0.5 * lv).exp() * e)
                .collect();
            scene_norm.extend(self.decode(&context, &z, target.heading_vec));
        }
        target.trajectories(samples, self.config().horizon, &scene_norm)
    }

    /// The autoregressive loop of docs/imm.md §6.1 for one sample: returns the
    /// scene-normalised output `[horizon, 2]` of the last pass.
    fn decode(&self, context: &Context, z: &[f64], heading_vec: [f64; 2]) -> Vec<f64> {
        let token = |position: &[f64]| -> Vec<f64> {
            position
                .iter()
                .chain(z)
                .chain(&heading_vec)
                .copied()
                .collect()
        };
        // The first position input is s_{H-1}, exactly zero.
        let mut inputs = token(&[0.0, 0.0]);
        let mut outputs = Vec::new();
        for step in 0..self.config().horizon {
            outputs = self.weights.network().decode_pass(&inputs, context);
            inputs.extend(token(&outputs[2 * step..2 * step + 2]));
        }
        outputs
    }
}
