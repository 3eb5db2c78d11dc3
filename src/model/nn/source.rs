//! Where a layer's parameters come from: one trait for both stages, read
//! from a checked weight file, drawn at random, or only collected as a
//! name table.

use super::linear::Param;
use crate::model::weights::{TensorSet, TensorSpec, WeightsError};

/// A source of named parameters in element type `T`.
pub trait ParamSource<T> {
    /// What may go wrong (a missing tensor; [`std::convert::Infallible`]
    /// for a source that always answers).
    type Error;

    /// The values of tensor `name` with shape `shape`, row-major.
    fn take(&mut self, name: &str, shape: &[usize]) -> Result<Vec<T>, Self::Error>;
}

/// A checked tensor set, read in f64 (f32 values widened).
impl ParamSource<f64> for &TensorSet {
    type Error = WeightsError;

    fn take(&mut self, name: &str, _shape: &[usize]) -> Result<Vec<f64>, WeightsError> {
        Ok(self.get(name)?.to_f64())
    }
}

/// A checked tensor set, read in f32 (f64 values rounded).
impl ParamSource<f32> for &TensorSet {
    type Error = WeightsError;

    fn take(&mut self, name: &str, _shape: &[usize]) -> Result<Vec<f32>, WeightsError> {
        Ok(self.get(name)?.to_f32())
    }
}

/// Records every requested tensor and returns zeros: a loader run over it
/// gives the loader's name table.
#[derive(Default)]
pub struct SpecCollector(pub Vec<TensorSpec>);

impl<T: Param> ParamSource<T> for SpecCollector {
    type Error = WeightsError;

    fn take(&mut self, name: &str, shape: &[usize]) -> Result<Vec<T>, WeightsError> {
        let spec = TensorSpec::new(name, shape);
        let zeros = vec![T::default(); spec.numel()];
        self.0.push(spec);
        Ok(zeros)
    }
}
