//! Indirect-dispatch arguments computed on the GPU from a GPU-side count.
//!
//! Every indirect dispatch in trajtrack reads arguments written here, and
//! they never exceed the device's dispatch limit: the x count is capped at
//! `max_groups`, which [`dispatch_args`] checks against
//! `max_compute_workgroups_per_dimension`, for any u32 count (the ceiling
//! cannot overflow), and y = z = 1. That is what lets the device skip wgpu's
//! own check of indirect arguments ([`crate::gpu::instance_descriptor`]).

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
/// A `max_groups` over the device's `max_compute_workgroups_per_dimension`
/// is [`GpuError::Dispatch`]: the arguments must stay valid without wgpu's check.
pub fn dispatch_args(
    b: &mut ProgramBuilder,
    count: TensorId,
    args: TensorId,
    per_group: usize,
    max_groups: usize,
) -> Result<Dispatch, GpuError> {
    check_len(b, count, 1, "dispatch count")?;
    check_len(b, args, 3, "dispatch arguments")?;
    let limit = b.gpu().device.limits().max_compute_workgroups_per_dimension;
    let max_groups = u32::try_from(max_groups).unwrap_or(u32::MAX);
    if max_groups > limit {
        return Err(GpuError::Dispatch {
            step: "dispatch_args",
            groups: [max_groups, 1, 1],
            limit,
        });
    }
    let p = DispatchParams {
        per_group: u32::try_from(per_group.max(1)).unwrap_or(u32::MAX),
        max_groups,
    };
    let one = Dispatch::Direct([1, 1, 1]);
    DISPATCH_ARGS.step(b, "dispatch_args", &[], &p, [count, args], one)?;
    Ok(Dispatch::Indirect { args, offset: 0 })
}

/// CPU reference: the workgroup count [`dispatch_args`] writes.
pub fn dispatch_args_ref(count: u32, per_group: usize, max_groups: usize) -> u32 {
    let per_group = u32::try_from(per_group.max(1)).unwrap_or(u32::MAX);
    count
        .div_ceil(per_group)
        .min(u32::try_from(max_groups).unwrap_or(u32::MAX))
}
