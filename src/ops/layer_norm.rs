//! Layer-norm over the last dimension (PyTorch semantics, biased variance).

use super::{Kernel, check_len, groups};
use crate::gpu::{Dispatch, GpuError, ProgramBuilder, TensorId};
use crate::shader;

wgsl_struct! {
    /// Parameters of `layer_norm.wgsl`.
    pub struct LayerNormParams as "Params" {
        /// Rows.
        pub rows: u32,
        /// Row width.
        pub d: u32,
        /// Added to the variance.
        pub eps: f32,
    }
}

/// `layer_norm.wgsl`'s entry point.
pub const LAYER_NORM: Kernel<LayerNormParams, 4> = Kernel::new(
    shader!("layer_norm.wgsl", super::PRELUDE),
    "layer_norm",
    ["x", "gamma", "beta", "y"],
);

/// Appends `y = (x − mean)/sqrt(var + eps)·gamma + beta` for each of `rows` rows of width `d`.
#[allow(clippy::too_many_arguments)]
pub fn layer_norm(
    b: &mut ProgramBuilder,
    rows: usize,
    d: usize,
    eps: f32,
    x: TensorId,
    gamma: TensorId,
    beta: TensorId,
    y: TensorId,
) -> Result<(), GpuError> {
    check_len(b, x, rows * d, "layer-norm input")?;
    check_len(b, gamma, d, "layer-norm weight")?;
    check_len(b, beta, d, "layer-norm bias")?;
    check_len(b, y, rows * d, "layer-norm output")?;
    let p = LayerNormParams {
        rows: rows as u32,
        d: d as u32,
        eps,
    };
    let grid = Dispatch::Direct([groups(rows, 64), 1, 1]);
    LAYER_NORM.step(b, "layer_norm", &[], &p, [x, gamma, beta, y], grid)
}

/// CPU reference of [`layer_norm`], in f64.
pub fn layer_norm_ref(
    rows: usize,
    d: usize,
    eps: f32,
    x: &[f32],
    gamma: &[f32],
    beta: &[f32],
) -> Vec<f64> {
    let mut y = vec![0.0; rows * d];
    for r in 0..rows {
        let row = &x[r * d..(r + 1) * d];
        let mean = row.iter().map(|&v| v as f64).sum::<f64>() / d as f64;
        let var = row.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / d as f64;
        let inv = 1.0 / (var + eps as f64).sqrt();
        for k in 0..d {
            y[r * d + k] = (row[k] as f64 - mean) * inv * gamma[k] as f64 + beta[k] as f64;
        }
    }
    y
}
