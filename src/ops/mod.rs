//! One host wrapper per kernel family, each with its plain CPU reference.
//!
//! A wrapper checks tensor sizes, fetches its (cached) pipeline and appends
//! one step to a [`ProgramBuilder`](crate::gpu::ProgramBuilder). The `*_ref`
//! functions compute the same result on the CPU in f64.

pub mod attention;
pub mod conv2d;
pub mod elementwise;
pub mod indirect;
pub mod layer_norm;
pub mod linear;
pub mod pool;
pub mod softmax;
pub mod sparse;
pub mod sparse_conv;
pub mod voxelize;

use crate::gpu::{GpuError, ProgramBuilder, TensorId};

/// Workgroups needed to cover `n` items, `per` per workgroup.
pub(crate) fn groups(n: usize, per: usize) -> u32 {
    n.div_ceil(per).max(1) as u32
}

/// Fails unless tensor `t` holds at least `need` elements.
pub(crate) fn check_len(
    b: &ProgramBuilder,
    t: TensorId,
    need: usize,
    role: &str,
) -> Result<(), GpuError> {
    if b.len(t) < need {
        return Err(GpuError::Shape {
            tensor: b.label(t).to_string(),
            message: format!("as {role} it needs {need} elements, has {}", b.len(t)),
        });
    }
    Ok(())
}

/// Packs u32 parameters into the bytes of a step's parameter slot.
pub(crate) fn params(words: &[u32]) -> Vec<u8> {
    bytemuck::cast_slice(words).to_vec()
}
