//! Elementwise add, optionally fused with ReLU (residual connections).

use super::{check_len, groups, params};
use crate::gpu::{Dispatch, GpuError, ProgramBuilder, TensorId};
use crate::shader;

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
    let k = b.gpu().kernel(&shader!("elementwise.wgsl"), "add", &[])?;
    let p = params(&[n as u32, relu as u32, 0, 0]);
    b.step("add", k, &p, &[a, bt, y], dispatch);
    Ok(())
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
