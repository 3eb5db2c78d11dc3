//! The IMM's glue kernels (`glue.wgsl`): a time mean, the latent
//! z = μ + σ·ε, the fed-back token ([`append_token`]), a row-broadcast add and a fused
//! residual add + layer norm. `model::imm::gpu` records them.

use super::{Kernel, Optional, check_len, groups};
use crate::gpu::{Dispatch, GpuError, ProgramBuilder, TensorId};
use crate::shader;

/// ε of the fused residual add + layer norm (PyTorch's default; `LN_EPS`
/// of the WGSL prelude).
pub const LN_EPS: f32 = 1e-5;

wgsl_struct! {
    /// Parameters of every `glue.wgsl` entry but `append_token`: four sizes, whose meaning each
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

wgsl_struct! {
    /// Parameters of `glue.wgsl`'s `append_token`.
    pub struct AppendParams as "Append" {
        /// Sequences.
        pub rows: u32,
        /// Tokens per sequence after the append.
        pub len: u32,
        /// Token width.
        pub width: u32,
        /// Rows per sequence of the previous output `app_y`.
        pub y_len: u32,
        /// 1: `app_prev` and `app_y` hold the previous tokens and output;
        /// 0 (the first token): both are absent and never read.
        pub has_prev: u32,
    }
}

/// Appends the fed-back token; the previous tokens and output are
/// optional (absent for the first token), flagged by `has_prev`.
pub const APPEND_TOKEN: Kernel<AppendParams, 4> = Kernel::new(
    shader!("glue.wgsl", super::PRELUDE),
    "append_token",
    ["app_prev", "app_y", "app_zh", "app_tok"],
)
.with_optional(&[
    Optional {
        tensor: "app_prev",
        flag: "has_prev",
    },
    Optional {
        tensor: "app_y",
        flag: "has_prev",
    },
]);

/// What an appended token follows: the `len` tokens per sequence before it
/// and the decoder output they gave, `y_len` rows of 2 per sequence.
#[derive(Clone, Copy, Debug)]
pub struct PrevTokens {
    /// Tokens `[rows, len, width]`.
    pub tokens: TensorId,
    /// Tokens per sequence (at least 1).
    pub len: usize,
    /// Output `[rows, y_len, 2]`.
    pub y: TensorId,
    /// Output rows per sequence (at least 1).
    pub y_len: usize,
}

/// Appends `tok` `[rows, len, width]`: the previous tokens, then the token
/// [last output position (2), `zh` (width − 2)], with position (0, 0) and
/// `len` = 1 without `prev`.
pub fn append_token(
    b: &mut ProgramBuilder,
    (rows, width): (usize, usize),
    prev: Option<PrevTokens>,
    zh: TensorId,
    tok: TensorId,
) -> Result<(), GpuError> {
    let len = prev.map_or(1, |p| p.len + 1);
    if let Some(p) = prev {
        if p.len == 0 || p.y_len == 0 {
            return Err(GpuError::Shape {
                tensor: b.label(p.tokens).to_string(),
                message: format!("previous tokens need a token and an output row: {p:?}"),
            });
        }
        check_len(b, p.tokens, rows * p.len * width, "previous tokens")?;
        check_len(b, p.y, rows * p.y_len * 2, "previous output")?;
    }
    check_len(b, zh, rows * width.saturating_sub(2), "latent and heading")?;
    check_len(b, tok, rows * len * width, "tokens")?;
    let params = AppendParams {
        rows: rows as u32,
        len: len as u32,
        width: width as u32,
        y_len: prev.map_or(0, |p| p.y_len as u32),
        has_prev: u32::from(prev.is_some()),
    };
    let (tokens, y) = match prev {
        Some(p) => (p.tokens, p.y),
        None => (b.absent(), b.absent()),
    };
    let grid = Dispatch::Direct([groups(rows * len * width, 64), 1, 1]);
    APPEND_TOKEN.step(b, "imm_glue", &[], &params, [tokens, y, zh, tok], grid)
}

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
