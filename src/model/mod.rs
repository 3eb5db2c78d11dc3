//! Models: Stage 1 (P2P-voxel), the IMM (TrajFormer CVAE), the TrajTrack
//! model that holds both, and weight loading.

pub mod imm;
pub mod nn;
pub mod stage1;
pub mod step;
pub mod trajtrack;
pub mod weights;
