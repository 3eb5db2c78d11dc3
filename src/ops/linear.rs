//! Linear layer: y = x·Wᵀ + b with W in PyTorch layout [out, in], optional ReLU.

use super::{Kernel, check_len, groups};
use crate::gpu::{Dispatch, GpuError, ProgramBuilder, TensorId};
use crate::shader;

wgsl_struct! {
    /// Parameters of `linear.wgsl`.
    pub struct LinearParams as "Params" {
        /// Rows.
        pub rows: u32,
        /// Input features.
        pub inp: u32,
        /// Output features.
        pub outp: u32,
        /// 1: ReLU after the bias.
        pub relu: u32,
    }
}

/// `linear.wgsl`'s entry point.
pub const LINEAR: Kernel<LinearParams, 4> = Kernel::new(
    shader!("linear.wgsl", super::PRELUDE),
    "main",
    ["x", "w", "bias", "y"],
);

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
    let p = LinearParams {
        rows: s.rows as u32,
        inp: s.inp as u32,
        outp: s.out as u32,
        relu: s.relu as u32,
    };
    // 64 output lanes × 8 rows per workgroup (see linear.wgsl).
    let grid = [groups(s.out, 64), groups(s.rows, 8), 1];
    LINEAR.step(
        b,
        "linear",
        &[],
        &p,
        [x, w, bias, y],
        Dispatch::Direct(grid),
    )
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
