//! Indirect-dispatch arguments computed on the GPU from a GPU-side count.

use super::{check_len, params};
use crate::gpu::{Dispatch, GpuError, ProgramBuilder, TensorId};
use crate::shader;

/// Appends a step writing `args[0..3] = (min(ceil(count[0]/per_group), max_groups), 1, 1)`
/// and returns the [`Dispatch`] that later steps use to size themselves by it.
pub fn dispatch_args(
    b: &mut ProgramBuilder,
    count: TensorId,
    args: TensorId,
    per_group: usize,
    max_groups: usize,
) -> Result<Dispatch, GpuError> {
    check_len(b, count, 1, "dispatch count")?;
    check_len(b, args, 3, "dispatch arguments")?;
    let k = b.gpu().kernel(&shader!("dispatch.wgsl"), "main", &[])?;
    let p = params(&[per_group.max(1) as u32, max_groups as u32, 0, 0]);
    b.step(
        "dispatch_args",
        k,
        &p,
        &[count, args],
        Dispatch::Direct([1, 1, 1]),
    );
    Ok(Dispatch::Indirect { args, offset: 0 })
}

/// CPU reference: the workgroup count [`dispatch_args`] writes.
pub fn dispatch_args_ref(count: u32, per_group: usize, max_groups: usize) -> u32 {
    (count.div_ceil(per_group.max(1) as u32)).min(max_groups as u32)
}
