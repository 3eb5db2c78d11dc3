//! The IMM's weights as the model holds them: its configuration and the
//! inference network, loaded from a weight file or drawn at random. Both
//! the GPU recording ([`super::ImmGpuTensors`]) and the CPU reference
//! ([`super::ImmReference`]) read them.

use std::path::Path;

use super::call::ImmError;
use super::config::ImmConfig;
use super::layers::RandomSource;
use super::network::{IMM_SCOPE, ImmNetwork, module_names};
use crate::model::nn::SpecCollector;
use crate::model::weights::{TensorSelection, TensorSpec, WeightFile};

/// Section of the weight file's config that holds the [`ImmConfig`].
pub const IMM_CONFIG_SECTION: &str = "imm";

/// The weight-name table of `config`: every tensor inference reads, with
/// its shape, in registration order.
pub fn tensor_specs(config: &ImmConfig) -> Vec<TensorSpec> {
    let mut collector = SpecCollector::default();
    // The collector never fails, so the network is always built.
    let _ = ImmNetwork::load(&mut collector, config);
    collector.0
}

/// The tensors of a weight file that the IMM looks at: the `imm.` scope
/// without the training-only (and, for the MLP variant, unused) modules.
pub fn tensor_selection(config: &ImmConfig) -> TensorSelection {
    TensorSelection {
        scope: IMM_SCOPE.to_string(),
        ignored_prefixes: module_names(config.variant)
            .ignored
            .iter()
            .map(|p| p.to_string())
            .collect(),
        ignored_suffixes: Vec::new(),
    }
}

/// The IMM's configuration and weights.
#[derive(Clone)]
pub struct ImmWeights {
    config: ImmConfig,
    network: ImmNetwork,
}

impl ImmWeights {
    /// Opens a weight file and loads the IMM from it.
    pub fn from_file(path: impl AsRef<Path>) -> Result<Self, ImmError> {
        Self::from_weights(&WeightFile::open(path)?)
    }

    /// Loads the IMM from the `imm` config section and `imm.*` tensors.
    pub fn from_weights(file: &WeightFile) -> Result<Self, ImmError> {
        let config: ImmConfig = file.config_section(IMM_CONFIG_SECTION)?;
        config.validate().map_err(|source| ImmError::Config {
            path: file.path().display().to_string(),
            source,
        })?;
        let tensors = file.check(&tensor_specs(&config), &tensor_selection(&config))?;
        let network = ImmNetwork::load(&mut &tensors, &config)?;
        Ok(Self { config, network })
    }

    /// An IMM with random unit-scale weights, for timing and for tests at
    /// full widths: matrices U(±√(3/fan_in)), LayerNorm weights 1 ± 0.2,
    /// other vectors U(±0.2), and the sinusoidal `pe` buffers.
    pub fn random(config: ImmConfig, rng: &mut impl rand::Rng) -> Result<Self, ImmError> {
        Self::random_source(config, rng, false)
    }

    /// [`Self::random`] with every weight matrix on a coarse grid (k/8,
    /// |k| ≤ 2), for checking the f16 weight format: the matrices, and the
    /// products of two of them that the fused kernel composes for the
    /// embeddings, are then exact in f16 for `model_dim` ≤ 512, so the f16
    /// path must compute what the f32 path does, to f32 rounding.
    pub fn random_half_exact(
        config: ImmConfig,
        rng: &mut impl rand::Rng,
    ) -> Result<Self, ImmError> {
        Self::random_source(config, rng, true)
    }

    fn random_source(
        config: ImmConfig,
        rng: &mut impl rand::Rng,
        half_exact: bool,
    ) -> Result<Self, ImmError> {
        config.validate().map_err(|source| ImmError::Config {
            path: "random weights".into(),
            source,
        })?;
        let network = ImmNetwork::load(&mut RandomSource { rng, half_exact }, &config)?;
        Ok(Self { config, network })
    }

    /// The configuration read from the weight file.
    pub fn config(&self) -> &ImmConfig {
        &self.config
    }

    /// The loaded network.
    pub(crate) fn network(&self) -> &ImmNetwork {
        &self.network
    }
}
