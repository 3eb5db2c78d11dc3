//! Elementwise add, optionally fused with ReLU (residual connections).

use super::{Kernel, check_len, groups};
use crate::gpu::{Dispatch, GpuError, ProgramBuilder, TensorId};
use crate::shader;

wgsl_struct! {
    /// Parameters of `elementwise.wgsl`.
    pub struct AddParams as "Params" {
        /// Elements.
        pub n: u32,
        /// 1: ReLU after the add.
        pub relu: u32,
    }
}

/// `elementwise.wgsl`'s `add`.
pub const ADD: Kernel<AddParams, 3> = Kernel::new(
    shader!("elementwise.wgsl", super::PRELUDE),
    "add",
    ["a", "b", "y"],
);

/// Elements per workgroup of the elementwise kernels.
pub const PER_GROUP: usize = 64;

/// Appends `y = a + b` over `n` elements (then ReLU if asked).
pub fn add(
    b: &mut ProgramBuilder,
    n: usize,
    relu: bool,
    a: TensorId,
    bt: TensorId,
    y: TensorId,
) -> Result<(), GpuError> {
    add_dispatched(
        b,
        n,
        relu,
        a,
        bt,
        y,
        Dispatch::Direct([groups(n, PER_GROUP), 1, 1]),
    )
}

/// Like [`add`], with the workgroup count given by `dispatch` (e.g. written
/// on the GPU by [`super::indirect::dispatch_args`]). `n` is the capacity.
pub fn add_dispatched(
    b: &mut ProgramBuilder,
    n: usize,
    relu: bool,
    a: TensorId,
    bt: TensorId,
    y: TensorId,
    dispatch: Dispatch,
) -> Result<(), GpuError> {
    for (t, role) in [(a, "add input a"), (bt, "add input b"), (y, "add output")] {
        check_len(b, t, n, role)?;
    }
    let p = AddParams {
        n: n as u32,
        relu: relu as u32,
    };
    ADD.step(b, "add", &[], &p, [a, bt, y], dispatch)
}

/// CPU reference of [`add`].
pub fn add_ref(relu: bool, a: &[f32], b: &[f32]) -> Vec<f64> {
    a.iter()
        .zip(b)
        .map(|(&x, &y)| {
            let v = x as f64 + y as f64;
            if relu { v.max(0.0) } else { v }
        })
        .collect()
}
