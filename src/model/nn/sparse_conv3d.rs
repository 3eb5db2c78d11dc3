//! The 3×3×3 sparse convolution of Stage 1's backbone (submanifold or
//! stride 2, by the neighbour table it runs with): weights in spconv KRSC
//! layout [cout, 3, 3, 3, cin] (batch norm folded), packed for the kernel
//! when recorded, like the dense layers; then ReLU if `relu`.

use crate::gpu::{GpuError, ProgramBuilder, TensorId};
use crate::ops::sparse::ActiveSet;
use crate::ops::sparse_conv::{SparseConvShape, pack_weights, sparse_conv};

/// `SparseConv3d(cin → cout, 3)`.
#[derive(Clone, Debug)]
pub struct SparseConv3d {
    /// Input channels.
    pub cin: usize,
    /// Output channels.
    pub cout: usize,
    /// Weights KRSC [cout, 27, cin].
    pub w: Vec<f32>,
    /// Bias `[cout]`.
    pub b: Vec<f32>,
    /// ReLU last (after the bias and any residual).
    pub relu: bool,
}

impl SparseConv3d {
    /// The kernel's shape of the layer.
    pub fn shape(&self) -> SparseConvShape {
        SparseConvShape {
            cin: self.cin,
            cout: self.cout,
            relu: self.relu,
        }
    }

    /// Records the packed weights and the bias as constants `{name}.weight`
    /// and `{name}.bias`; fails when the weights do not hold cout·27·cin
    /// values.
    pub fn record(
        &self,
        b: &mut ProgramBuilder,
        name: &str,
    ) -> Result<SparseConv3dTensors, GpuError> {
        let shape = self.shape();
        let packed = pack_weights(&shape, &self.w).ok_or_else(|| GpuError::Shape {
            tensor: format!("{name}.weight"),
            message: format!(
                "{} values, a {}→{} sparse conv needs {}",
                self.w.len(),
                self.cin,
                self.cout,
                self.cout * 27 * self.cin
            ),
        })?;
        Ok(SparseConv3dTensors {
            w: b.constant(format!("{name}.weight"), &packed),
            b: b.constant(format!("{name}.bias"), &self.b),
            shape,
        })
    }
}

/// A [`SparseConv3d`] recorded into a program.
#[derive(Clone, Copy, Debug)]
pub struct SparseConv3dTensors {
    /// Packed weights [27, cin, cout rounded up to 4].
    pub w: TensorId,
    /// Bias `[cout]`.
    pub b: TensorId,
    /// The kernel's shape.
    pub shape: SparseConvShape,
}

impl SparseConv3dTensors {
    /// Appends y = relu?(conv(x) + bias (+ residual)) over the sites of
    /// `out` (see [`sparse_conv`]).
    #[allow(clippy::too_many_arguments)]
    pub fn apply(
        &self,
        b: &mut ProgramBuilder,
        input_cap: usize,
        (out, nbr): (&ActiveSet, TensorId),
        x: TensorId,
        residual: Option<TensorId>,
        y: TensorId,
    ) -> Result<(), GpuError> {
        sparse_conv(
            b,
            &self.shape,
            input_cap,
            out,
            nbr,
            x,
            self.w,
            self.b,
            residual,
            y,
        )
    }
}
