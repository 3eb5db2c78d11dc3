//! The linear layer of both stages: y = x·Wᵀ + b, W in PyTorch layout
//! [out, inp], optionally followed by ReLU. Stage 1 holds it in f32 (batch
//! norm folded), the IMM in f64 (its CPU reference runs in f64); both record
//! it the same way, as f32 constants.

use super::source::ParamSource;
use crate::gpu::{GpuError, ProgramBuilder, TensorId};
use crate::ops::linear::{LinearShape, linear};
use crate::ops::rowwise::Arena;

/// An element type layers may hold: f32 or f64, recorded as f32.
pub trait Param: Copy + Default + 'static {
    /// The value the GPU computes with.
    fn gpu(self) -> f32;
}

impl Param for f32 {
    fn gpu(self) -> f32 {
        self
    }
}

impl Param for f64 {
    fn gpu(self) -> f32 {
        self as f32
    }
}

/// `Linear(inp → out)`, then ReLU if `relu`.
#[derive(Clone, Debug)]
pub struct Linear<T = f32> {
    /// Input features.
    pub inp: usize,
    /// Output features.
    pub out: usize,
    /// Weights [out, inp].
    pub w: Vec<T>,
    /// Bias `[out]`.
    pub b: Vec<T>,
    /// ReLU after the bias.
    pub relu: bool,
}

/// The values as the GPU holds them (f32).
fn f32s<T: Param>(v: &[T]) -> Vec<f32> {
    v.iter().map(|x| x.gpu()).collect()
}

impl<T: Param> Linear<T> {
    /// Loads `{prefix}.weight` `[out, inp]` and `{prefix}.bias` `[out]`.
    pub fn load<E>(
        src: &mut impl ParamSource<T, Error = E>,
        prefix: &str,
        (inp, out): (usize, usize),
        relu: bool,
    ) -> Result<Self, E> {
        Ok(Self {
            inp,
            out,
            w: src.take(&format!("{prefix}.weight"), &[out, inp])?,
            b: src.take(&format!("{prefix}.bias"), &[out])?,
            relu,
        })
    }

    /// The layer applied to `rows` rows.
    pub fn shape(&self, rows: usize) -> LinearShape {
        LinearShape {
            rows,
            inp: self.inp,
            out: self.out,
            relu: self.relu,
        }
    }

    /// Columns `cols` of the weight, with the bias (zeros unless
    /// `with_bias`): the part of the layer that reads those inputs.
    pub fn columns(&self, cols: std::ops::Range<usize>, with_bias: bool) -> Self {
        let w = self
            .w
            .chunks_exact(self.inp)
            .flat_map(|row| row[cols.clone()].iter().copied())
            .collect();
        let b = if with_bias {
            self.b.clone()
        } else {
            vec![T::default(); self.out]
        };
        Self {
            inp: cols.len(),
            out: self.out,
            w,
            b,
            relu: self.relu,
        }
    }

    /// Layers of one input width stacked into one (a fused projection);
    /// the first one's ReLU.
    pub fn stacked(layers: &[&Self]) -> Self {
        Self {
            inp: layers[0].inp,
            out: layers.iter().map(|l| l.out).sum(),
            w: layers.iter().flat_map(|l| l.w.iter().copied()).collect(),
            b: layers.iter().flat_map(|l| l.b.iter().copied()).collect(),
            relu: layers[0].relu,
        }
    }

    /// Adds the layer to a row-wise kernel's weight arena and returns its
    /// record's index.
    pub fn pack(&self, a: &mut Arena) -> u32 {
        a.linear(
            (self.inp, self.out),
            &f32s(&self.w),
            &f32s(&self.b),
            self.relu,
        )
    }

    /// Records the weights as constants `{name}.weight` and `{name}.bias`.
    pub fn record(&self, b: &mut ProgramBuilder, name: &str) -> LinearTensors {
        LinearTensors {
            w: b.constant(format!("{name}.weight"), &f32s(&self.w)),
            b: b.constant(format!("{name}.bias"), &f32s(&self.b)),
            inp: self.inp,
            out: self.out,
            relu: self.relu,
        }
    }
}

impl Linear<f64> {
    /// The CPU reference in f64: the layer applied to every row of `x`
    /// (`[rows, inp]`).
    pub fn apply(&self, x: &[f64]) -> Vec<f64> {
        let mut y = Vec::with_capacity(x.len() / self.inp * self.out);
        for row in x.chunks_exact(self.inp) {
            for (w, b) in self.w.chunks_exact(self.inp).zip(&self.b) {
                let v = b + w.iter().zip(row).map(|(w, x)| w * x).sum::<f64>();
                y.push(if self.relu { v.max(0.0) } else { v });
            }
        }
        y
    }
}

/// A [`Linear`] recorded into a program: its weight constants and shape.
#[derive(Clone, Copy, Debug)]
pub struct LinearTensors {
    /// Weights [out, inp].
    pub w: TensorId,
    /// Bias `[out]`.
    pub b: TensorId,
    /// Input features.
    pub inp: usize,
    /// Output features.
    pub out: usize,
    /// ReLU after the bias.
    pub relu: bool,
}

impl LinearTensors {
    /// Appends y = layer(x) over `rows` rows of `x` into `y`.
    pub fn apply(
        &self,
        b: &mut ProgramBuilder,
        rows: usize,
        x: TensorId,
        y: TensorId,
    ) -> Result<(), GpuError> {
        let shape = LinearShape {
            rows,
            inp: self.inp,
            out: self.out,
            relu: self.relu,
        };
        linear(b, &shape, x, self.w, self.b, y)
    }
}
