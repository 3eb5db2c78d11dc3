//! How the latent z of each trajectory sample is chosen (docs/imm.md §5).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use super::config::ImmConfig;

/// The latent of each sample: z = μ + σ ⊙ ε.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Latent<'a> {
    /// z = μ (ε = 0): one deterministic sample per target.
    PriorMean,
    /// `num_samples` samples per target with ε from [`sample_eps`].
    Sampled,
    /// `1 + num_samples` per target: first z = μ, then the samples of
    /// [`Latent::Sampled`] (a point estimate and the spread around it).
    PriorMeanAndSampled,
    /// Caller-given ε, `[targets, samples, nz]` row-major.
    Injected {
        /// The ε values.
        eps: &'a [f64],
        /// Samples per target.
        samples: usize,
    },
}

impl Latent<'_> {
    /// Number of samples K each target gets.
    pub fn sample_count(&self, config: &ImmConfig) -> usize {
        match self {
            Latent::PriorMean => 1,
            Latent::Sampled => config.num_samples,
            Latent::PriorMeanAndSampled => 1 + config.num_samples,
            Latent::Injected { samples, .. } => *samples,
        }
    }
}

/// The ε `[num_samples, nz]` of one target: standard normals from a
/// ChaCha8 generator seeded with `config.seed` on stream `stream`, so the
/// draw depends only on the seed and the target's stream, not on the batch.
pub fn sample_eps(config: &ImmConfig, stream: u64) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    rng.set_stream(stream);
    (0..config.num_samples * config.nz)
        .map(|_| rng.sample::<f64, _>(StandardNormal))
        .collect()
}
