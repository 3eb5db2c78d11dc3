//! Indirect-dispatch arguments computed on the GPU from a GPU-side count.

use super::{Kernel, check_len};
use crate::gpu::{Dispatch, GpuError, ProgramBuilder, TensorId};
use crate::shader;

wgsl_struct! {
    /// Parameters of `indirect.wgsl`.
    pub struct DispatchParams as "Params" {
        /// Items per workgroup (≥ 1).
        pub per_group: u32,
        /// Cap on the workgroup count.
        pub max_groups: u32,
    }
}

/// `indirect.wgsl`'s entry point.
pub const DISPATCH_ARGS: Kernel<DispatchParams, 2> = Kernel::new(
    shader!("indirect.wgsl", super::PRELUDE),
    "main",
    ["count", "args"],
);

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
    let p = DispatchParams {
        per_group: per_group.max(1) as u32,
        max_groups: max_groups as u32,
    };
    let one = Dispatch::Direct([1, 1, 1]);
    DISPATCH_ARGS.step(b, "dispatch_args", &[], &p, [count, args], one)?;
    Ok(Dispatch::Indirect { args, offset: 0 })
}

/// CPU reference: the workgroup count [`dispatch_args`] writes.
pub fn dispatch_args_ref(count: u32, per_group: usize, max_groups: usize) -> u32 {
    (count.div_ceil(per_group.max(1) as u32)).min(max_groups as u32)
}
