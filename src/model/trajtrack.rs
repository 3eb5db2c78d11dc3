//! The TrajTrack model: the weights of both stages, loaded from one file
//! or drawn at random.

use std::path::Path;

use crate::model::imm::{ImmConfig, ImmError, ImmWeights};
use crate::model::stage1::Stage1Config;
use crate::model::stage1::load::{Stage1Weights, load_stage1};
use crate::model::weights::{WeightFile, WeightsError};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// What went wrong while loading or drawing a [`TrajTrackModel`].
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// The weight file is unreadable or does not match the model.
    #[error(transparent)]
    Weights(#[from] WeightsError),
    /// The IMM's configuration or tensors are unusable.
    #[error(transparent)]
    Imm(#[from] ImmError),
}

/// The weights of both stages.
pub struct TrajTrackModel {
    /// Stage 1, BN folded.
    pub stage1: Stage1Weights,
    /// The IMM.
    pub imm: ImmWeights,
    /// FNV-1a 64 hash of the weight file(s), for reports.
    pub weights_hash: String,
}

/// FNV-1a, 64 bits, as 16 hex digits: a stable fingerprint (not a
/// cryptographic hash) of a weight file.
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

impl TrajTrackModel {
    /// Loads a file holding both Stage 1 (`stage1` config section) and the
    /// IMM (`imm.*` tensors, `imm` config section).
    pub fn load(path: impl AsRef<Path>) -> Result<Self, ModelError> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|source| WeightsError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let file = WeightFile::from_bytes(path.to_path_buf(), &bytes)?;
        Ok(Self {
            stage1: load_stage1(&file)?,
            imm: ImmWeights::from_weights(&file)?,
            weights_hash: format!("fnv1a64:{:016x}", fnv1a64(&bytes)),
        })
    }

    /// Random weights, for timing: Stage 1 of `stage1` (see
    /// [`Stage1Weights::random`]) and an IMM of `imm` (see
    /// [`ImmWeights::random`]), both from `seed`.
    pub fn random(stage1: &Stage1Config, imm: ImmConfig, seed: u64) -> Result<Self, ModelError> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        Ok(Self {
            stage1: Stage1Weights::random(stage1, &mut rng),
            imm: ImmWeights::random(imm, &mut rng)?,
            weights_hash: format!("random:{}:seed{seed}", stage1.name),
        })
    }
}
