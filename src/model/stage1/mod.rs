//! Stage 1, the explicit motion proposal (P2P-voxel): configuration,
//! official tensor names, batch-norm folding and the dense BEV tail.

pub mod backbone;
pub mod config;
pub mod dense;
pub mod fold;
pub mod load;
pub mod names;
pub mod program;
pub mod random;
pub mod sweep;

pub use config::Stage1Config;
