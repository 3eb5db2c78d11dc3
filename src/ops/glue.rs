//! The IMM's glue kernels (`glue.wgsl`): a time mean, the latent
//! z = μ + σ·ε, the fed-back token, a row-broadcast add and a fused
//! residual add + layer norm. `model::imm::gpu` records them.

use super::Kernel;
use crate::shader;

/// ε of the fused residual add + layer norm (PyTorch's default; `LN_EPS`
/// of the WGSL prelude).
pub const LN_EPS: f32 = 1e-5;

wgsl_struct! {
    /// Parameters of every `glue.wgsl` entry: four sizes, whose meaning each
    /// entry's comment in the WGSL gives.
    pub struct GlueParams as "Params" {
        /// First size.
        pub a: u32,
        /// Second size.
        pub b: u32,
        /// Third size.
        pub c: u32,
        /// Fourth size.
        pub d: u32,
    }
}

/// y[g, c] = mean over t of x[g, t, c] (a = groups, b = len, c = width).
pub const MEAN_ROWS: Kernel<GlueParams, 2> = Kernel::new(
    shader!("glue.wgsl", super::PRELUDE),
    "mean_rows",
    ["mean_x", "mean_y"],
);

/// z = μ + σ·ε, then the heading (a = rows, b = nz).
pub const LATENT: Kernel<GlueParams, 4> = Kernel::new(
    shader!("glue.wgsl", super::PRELUDE),
    "latent",
    ["lat_prior", "lat_eps", "lat_heading", "lat_zh"],
);

/// Appends the fed-back token (a = rows, b = len, c = width, d = rows of y).
pub const APPEND_TOKEN: Kernel<GlueParams, 4> = Kernel::new(
    shader!("glue.wgsl", super::PRELUDE),
    "append_token",
    ["app_prev", "app_y", "app_zh", "app_tok"],
);

/// `y[row] = x[row] + t[(row / c) % d]` (a = rows, b = width).
pub const ADD_ROWS: Kernel<GlueParams, 3> = Kernel::new(
    shader!("glue.wgsl", super::PRELUDE),
    "add_rows",
    ["add_x", "add_t", "add_y"],
);

/// `LayerNorm(x[r·c + d] + u[r])` (a = rows, b = width).
pub const ADD_LAYER_NORM: Kernel<GlueParams, 5> = Kernel::new(
    shader!("glue.wgsl", super::PRELUDE),
    "add_layer_norm",
    ["ln_x", "ln_u", "ln_gamma", "ln_beta", "ln_y"],
);
