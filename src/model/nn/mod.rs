//! The layer vocabulary both stages are built from: each layer is loaded
//! through one [`ParamSource`] (a weight file, a random draw or a name
//! collector) and recorded into a GPU program by the layer itself.

mod linear;
mod source;

pub use linear::{Linear, LinearTensors, Param};
pub use source::{ParamSource, SpecCollector};
