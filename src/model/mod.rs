//! Models: Stage 1 (P2P-voxel), the IMM (TrajFormer CVAE) and weight loading.

pub mod imm;
pub mod stage1;
pub mod weights;
