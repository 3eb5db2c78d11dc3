//! Linear layer: y = x·Wᵀ + b with W in PyTorch layout [out, in], optional ReLU.

use super::{check_len, groups, params};
use crate::gpu::{Dispatch, GpuError, ProgramBuilder, TensorId};
use crate::shader;

/// Shape of a linear layer applied to `rows` independent rows.
#[derive(Clone, Copy, Debug)]
pub struct LinearShape {
    /// Number of rows (batch × sequence).
    pub rows: usize,
    /// Input features.
    pub inp: usize,
    /// Output features.
    pub out: usize,
    /// Apply ReLU after the bias.
    pub relu: bool,
}

impl LinearShape {
    /// Floating-point operations of one application.
    pub fn flops(&self) -> f64 {
        2.0 * (self.rows * self.inp * self.out) as f64
    }
}

/// Appends `y = x·Wᵀ + bias` (then ReLU if asked).
pub fn linear(
    b: &mut ProgramBuilder,
    s: &LinearShape,
    x: TensorId,
    w: TensorId,
    bias: TensorId,
    y: TensorId,
) -> Result<(), GpuError> {
    check_len(b, x, s.rows * s.inp, "linear input")?;
    check_len(b, w, s.out * s.inp, "linear weight")?;
    check_len(b, bias, s.out, "linear bias")?;
    check_len(b, y, s.rows * s.out, "linear output")?;
    let k = b.gpu().kernel(&shader!("linear.wgsl"), "main", &[])?;
    let p = params(&[s.rows as u32, s.inp as u32, s.out as u32, s.relu as u32]);
    // 64 output lanes × 8 rows per workgroup (see linear.wgsl).
    let grid = [groups(s.out, 64), groups(s.rows, 8), 1];
    b.step("linear", k, &p, &[x, w, bias, y], Dispatch::Direct(grid));
    Ok(())
}

/// CPU reference of [`linear`], in f64.
pub fn linear_ref(s: &LinearShape, x: &[f32], w: &[f32], bias: &[f32]) -> Vec<f64> {
    let mut y = vec![0.0; s.rows * s.out];
    for r in 0..s.rows {
        for o in 0..s.out {
            let mut acc = bias[o] as f64;
            for i in 0..s.inp {
                acc += x[r * s.inp + i] as f64 * w[o * s.inp + i] as f64;
            }
            y[r * s.out + o] = if s.relu { acc.max(0.0) } else { acc };
        }
    }
    y
}
