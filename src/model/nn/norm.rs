//! Layer norm over the last axis with affine weight and bias, held in f64
//! (the IMM's CPU reference) and recorded as f32 constants.

use super::linear::Param;
use super::source::ParamSource;
use crate::gpu::{ProgramBuilder, TensorId};

/// PyTorch's default LayerNorm epsilon, of the f64 reference.
const LAYER_NORM_EPS: f64 = 1e-5;

/// `LayerNorm(d)`.
#[derive(Clone, Debug)]
pub struct LayerNorm<T = f64> {
    /// γ `[d]`.
    pub w: Vec<T>,
    /// β `[d]`.
    pub b: Vec<T>,
}

impl<T: Param> LayerNorm<T> {
    /// Loads `{prefix}.weight` and `{prefix}.bias`, both `[d]`.
    pub fn load<E>(
        src: &mut impl ParamSource<T, Error = E>,
        prefix: &str,
        d: usize,
    ) -> Result<Self, E> {
        Ok(Self {
            w: src.take(&format!("{prefix}.weight"), &[d])?,
            b: src.take(&format!("{prefix}.bias"), &[d])?,
        })
    }

    /// Records γ and β as constants `{name}.weight` and `{name}.bias`.
    pub fn record(&self, b: &mut ProgramBuilder, name: &str) -> LayerNormTensors {
        let f32s = |v: &[T]| v.iter().map(|x| x.gpu()).collect::<Vec<f32>>();
        LayerNormTensors {
            w: b.constant(format!("{name}.weight"), &f32s(&self.w)),
            b: b.constant(format!("{name}.bias"), &f32s(&self.b)),
        }
    }
}

impl LayerNorm<f64> {
    /// The CPU reference in f64: every row of `x` normalised.
    pub fn apply(&self, mut x: Vec<f64>) -> Vec<f64> {
        let d = self.w.len();
        for row in x.chunks_exact_mut(d) {
            let mean = row.iter().sum::<f64>() / d as f64;
            let var = row.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / d as f64;
            let inv = 1.0 / (var + LAYER_NORM_EPS).sqrt();
            for ((v, w), b) in row.iter_mut().zip(&self.w).zip(&self.b) {
                *v = (*v - mean) * inv * w + b;
            }
        }
        x
    }
}

/// A [`LayerNorm`] recorded into a program: γ and β.
#[derive(Clone, Copy, Debug)]
pub struct LayerNormTensors {
    /// γ `[d]`.
    pub w: TensorId,
    /// β `[d]`.
    pub b: TensorId,
}
