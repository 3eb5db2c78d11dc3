//! Softmax over the last dimension.

use super::{Kernel, check_len, groups};
use crate::gpu::{Dispatch, GpuError, ProgramBuilder, TensorId};
use crate::shader;

wgsl_struct! {
    /// Parameters of `softmax.wgsl`.
    pub struct SoftmaxParams as "Params" {
        /// Rows.
        pub rows: u32,
        /// Row width.
        pub d: u32,
    }
}

/// `softmax.wgsl`'s entry point.
pub const SOFTMAX: Kernel<SoftmaxParams, 2> =
    Kernel::new(shader!("softmax.wgsl", super::PRELUDE), "main", ["x", "y"]);

/// Appends a row-wise softmax of x[rows, d] into y.
pub fn softmax(
    b: &mut ProgramBuilder,
    rows: usize,
    d: usize,
    x: TensorId,
    y: TensorId,
) -> Result<(), GpuError> {
    check_len(b, x, rows * d, "softmax input")?;
    check_len(b, y, rows * d, "softmax output")?;
    let p = SoftmaxParams {
        rows: rows as u32,
        d: d as u32,
    };
    let grid = Dispatch::Direct([groups(rows, 64), 1, 1]);
    SOFTMAX.step(b, "softmax", &[], &p, [x, y], grid)
}

/// Softmax of one row in f64, stable against large inputs.
pub fn softmax_row_ref(row: &[f64]) -> Vec<f64> {
    let m = row.iter().fold(f64::NEG_INFINITY, |m, &v| m.max(v));
    let e: Vec<f64> = row.iter().map(|&v| (v - m).exp()).collect();
    let s: f64 = e.iter().sum();
    e.into_iter().map(|v| v / s).collect()
}

/// CPU reference of [`softmax`].
pub fn softmax_ref(rows: usize, d: usize, x: &[f32]) -> Vec<f64> {
    (0..rows)
        .flat_map(|r| {
            softmax_row_ref(
                &x[r * d..(r + 1) * d]
                    .iter()
                    .map(|&v| v as f64)
                    .collect::<Vec<_>>(),
            )
        })
        .collect()
}
