//! Stage 2: the Implicit Motion Model (TrajFormer CVAE), see
//! `docs/imm.md`. It predicts K future trajectories of a target from
//! its past box centres only.
//!
//! - [`ImmConfig`]: sizes, variant, sampler seed and history alignment, read
//!   from the `imm` section of the weight file's config.
//! - [`tensor_specs`] / [`tensor_selection`]: the official `imm.*` weight
//!   table checked by [`crate::model::weights`].
//! - [`ImmReference`]: the f64 CPU reference forward.
//! - [`record_imm`] / [`ImmGpu`]: the same forward as WGSL passes.

mod config;
mod gpu;
mod latent;
mod layers;
mod network;
mod reference;

pub use config::{HistoryAlignment, HistoryWindow, ImmConfig, ImmConfigError, ImmVariant};
pub use gpu::{ImmGpu, ImmGpuTensors, PreparedCall, record_imm};
pub use latent::{Latent, sample_eps};
pub use network::IMM_SCOPE;
pub use reference::{
    IMM_CONFIG_SECTION, ImmError, ImmReference, ImmTarget, METRES_PER_IMM_UNIT, Trajectories,
    tensor_selection, tensor_specs,
};
