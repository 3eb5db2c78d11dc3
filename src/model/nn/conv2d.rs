//! The dense 2-D convolution of Stage 1's BEV tail: weights in PyTorch
//! layout [cout, cin, k, k] (batch norm folded), packed for the kernel when
//! recorded, then ReLU if `relu`.

use crate::gpu::{GpuError, ProgramBuilder, TensorId};
use crate::ops::conv2d::{Conv2dShape, conv2d, pack_weights};

/// `Conv2d(cin → cout, k, stride)` with padding k / 2.
#[derive(Clone, Debug)]
pub struct Conv2d {
    /// Input channels.
    pub cin: usize,
    /// Output channels.
    pub cout: usize,
    /// Kernel size (1 or 3).
    pub ksize: usize,
    /// Stride (1 or 2).
    pub stride: usize,
    /// Weights [cout, cin, k, k].
    pub w: Vec<f32>,
    /// Bias `[cout]`.
    pub b: Vec<f32>,
    /// ReLU after the bias.
    pub relu: bool,
}

impl Conv2d {
    /// The layer over a batch of `batch` square maps of side `hw`.
    pub fn shape(&self, batch: usize, hw: usize) -> Conv2dShape {
        Conv2dShape {
            batch,
            cin: self.cin,
            h: hw,
            w: hw,
            cout: self.cout,
            ksize: self.ksize,
            stride: self.stride,
            relu: self.relu,
        }
    }

    /// Records the packed weights and the bias as constants `{name}.weight`
    /// and `{name}.bias`, for `batch` maps of side `hw`.
    pub fn record(
        &self,
        b: &mut ProgramBuilder,
        name: &str,
        batch: usize,
        hw: usize,
    ) -> Conv2dTensors {
        let shape = self.shape(batch, hw);
        Conv2dTensors {
            w: b.constant(format!("{name}.weight"), &pack_weights(&shape, &self.w)),
            b: b.constant(format!("{name}.bias"), &self.b),
            shape,
        }
    }
}

/// A [`Conv2d`] recorded into a program for one input size.
#[derive(Clone, Copy, Debug)]
pub struct Conv2dTensors {
    /// Packed weights.
    pub w: TensorId,
    /// Bias `[cout]`.
    pub b: TensorId,
    /// The shape it was recorded for.
    pub shape: Conv2dShape,
}

impl Conv2dTensors {
    /// Appends y = conv(x).
    pub fn apply(&self, b: &mut ProgramBuilder, x: TensorId, y: TensorId) -> Result<(), GpuError> {
        conv2d(b, &self.shape, x, self.w, self.b, y)
    }
}
