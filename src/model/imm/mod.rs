//! Stage 2: the Implicit Motion Model (TrajFormer CVAE), see
//! `docs/imm.md`. It predicts K future trajectories of a target from
//! its past box centres only.
//!
//! - [`ImmConfig`]: sizes, variant, sampler seed and history alignment, read
//!   from the `imm` section of the weight file's config.
//! - [`tensor_specs`] / [`tensor_selection`]: the official `imm.*` weight
//!   table checked by [`crate::model::weights`].
//! - [`ImmWeights`]: the configuration and weights the model holds, which
//!   both forwards read.
//! - [`ImmGpuTensors`]: the forward as WGSL passes, a
//!   [`GpuStep`](crate::model::step::GpuStep) recorded from an [`ImmSpec`].
//! - [`ImmReference`]: the f64 CPU reference forward, beside the GPU path.
//! - [`ImmTarget`] / [`Trajectories`]: one call's inputs and outputs.

mod call;
mod config;
mod gpu;
mod latent;
mod layers;
mod network;
mod reference;
mod weights;

pub use call::{ImmError, ImmTarget, METRES_PER_IMM_UNIT, Trajectories};
pub use config::{
    HistoryAlignment, HistoryWindow, ImmConfig, ImmConfigError, ImmFrame, ImmVariant,
};
pub use gpu::{ImmGpuTensors, ImmSpec, PreparedCall};
pub use latent::{Latent, sample_eps};
pub use network::IMM_SCOPE;
pub use reference::ImmReference;
pub use weights::{IMM_CONFIG_SECTION, ImmWeights, tensor_selection, tensor_specs};
