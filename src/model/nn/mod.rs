//! The layer vocabulary both stages are built from: each layer is loaded
//! through one [`ParamSource`] (a weight file, a random draw or a name
//! collector) and recorded into a GPU program by the layer itself.

mod attention;
mod conv2d;
mod linear;
mod norm;
mod source;
mod sparse_conv3d;

pub use attention::{Attention, AttentionTensors};
pub use conv2d::{Conv2d, Conv2dTensors};
pub use linear::{Linear, LinearTensors, Param};
pub use norm::{LayerNorm, LayerNormTensors};
pub use source::{ParamSource, SpecCollector};
pub use sparse_conv3d::{SparseConv3d, SparseConv3dTensors};
