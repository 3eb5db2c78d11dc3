//! Scaled-dot-product multi-head attention (no mask).

use super::softmax::softmax_row_ref;
use super::{Kernel, check_len, groups};
use crate::gpu::{Dispatch, GpuError, ProgramBuilder, TensorId};
use crate::shader;

/// Largest head width the kernel holds in registers (`MAX_HEAD_DIM` of the WGSL prelude).
pub const MAX_HEAD_DIM: usize = 64;

wgsl_struct! {
    /// Parameters of `attention.wgsl`: sizes, then each view's row stride
    /// and column offset, then the score scale.
    pub struct AttentionParams as "Params" {
        /// Independent sequences.
        pub batch: u32,
        /// Query length.
        pub lq: u32,
        /// Key/value length.
        pub lk: u32,
        /// Heads.
        pub heads: u32,
        /// Row stride of Q.
        pub q_stride: u32,
        /// Row stride of K.
        pub k_stride: u32,
        /// Row stride of V.
        pub v_stride: u32,
        /// Row stride of the output.
        pub o_stride: u32,
        /// Column offset of Q.
        pub q_off: u32,
        /// Column offset of K.
        pub k_off: u32,
        /// Column offset of V.
        pub v_off: u32,
        /// Column offset of the output.
        pub o_off: u32,
        /// 1/√(head width).
        pub scale: f32,
    }
}

/// `attention.wgsl`'s entry point.
pub const ATTENTION: Kernel<AttentionParams, 4> = Kernel::new(
    shader!("attention.wgsl", super::PRELUDE),
    "main",
    ["q", "k", "v", "o"],
);

/// A row-major matrix view: element (row, col) of batch item b lives at
/// `(b·len + row)·stride + offset + col`.
#[derive(Clone, Copy, Debug)]
pub struct View {
    /// Elements between consecutive rows.
    pub stride: usize,
    /// Column of the first element (e.g. the K part of a fused QKV row).
    pub offset: usize,
}

/// Shape of one attention call.
#[derive(Clone, Copy, Debug)]
pub struct AttentionShape {
    /// Independent sequences.
    pub batch: usize,
    /// Query length.
    pub lq: usize,
    /// Key/value length.
    pub lk: usize,
    /// Number of heads.
    pub heads: usize,
    /// Width of one head.
    pub head_dim: usize,
    /// Where Q, K, V and O sit in their tensors.
    pub q: View,
    /// See `q`.
    pub k: View,
    /// See `q`.
    pub v: View,
    /// See `q`.
    pub o: View,
}

impl AttentionShape {
    /// A shape whose four tensors are dense [batch, len, heads·head_dim].
    pub fn dense(batch: usize, lq: usize, lk: usize, heads: usize, head_dim: usize) -> Self {
        let v = View {
            stride: heads * head_dim,
            offset: 0,
        };
        Self {
            batch,
            lq,
            lk,
            heads,
            head_dim,
            q: v,
            k: v,
            v,
            o: v,
        }
    }

    fn need(&self, view: &View, len: usize) -> usize {
        (self.batch * len - 1) * view.stride + view.offset + self.heads * self.head_dim
    }
}

/// Appends O = softmax(Q·Kᵀ/√head_dim)·V per head.
pub fn attention(
    b: &mut ProgramBuilder,
    s: &AttentionShape,
    q: TensorId,
    k: TensorId,
    v: TensorId,
    o: TensorId,
) -> Result<(), GpuError> {
    if s.head_dim == 0 || s.head_dim > MAX_HEAD_DIM || s.lk == 0 || s.lq == 0 || s.batch == 0 {
        return Err(GpuError::Shape {
            tensor: b.label(q).to_string(),
            message: format!(
                "attention needs 1..={MAX_HEAD_DIM} head width and non-empty sequences: {s:?}"
            ),
        });
    }
    check_len(b, q, s.need(&s.q, s.lq), "attention query")?;
    check_len(b, k, s.need(&s.k, s.lk), "attention key")?;
    check_len(b, v, s.need(&s.v, s.lk), "attention value")?;
    check_len(b, o, s.need(&s.o, s.lq), "attention output")?;
    let u = |x: usize| x as u32;
    let p = AttentionParams {
        batch: u(s.batch),
        lq: u(s.lq),
        lk: u(s.lk),
        heads: u(s.heads),
        q_stride: u(s.q.stride),
        k_stride: u(s.k.stride),
        v_stride: u(s.v.stride),
        o_stride: u(s.o.stride),
        q_off: u(s.q.offset),
        k_off: u(s.k.offset),
        v_off: u(s.v.offset),
        o_off: u(s.o.offset),
        scale: 1.0 / (s.head_dim as f32).sqrt(),
    };
    let grid = Dispatch::Direct([groups(s.batch * s.lq * s.heads, 64), 1, 1]);
    let constants = [("DH", s.head_dim as f64)];
    ATTENTION.step(b, "attention", &constants, &p, [q, k, v, o], grid)
}

/// CPU reference of [`attention`], in f64. Writes only the O view's elements
/// into a copy of `o_init`.
pub fn attention_ref(
    s: &AttentionShape,
    q: &[f32],
    k: &[f32],
    v: &[f32],
    o_init: &[f32],
) -> Vec<f64> {
    let mut o: Vec<f64> = o_init.iter().map(|&x| x as f64).collect();
    let at = |view: &View, len: usize, b: usize, row: usize, col: usize| {
        (b * len + row) * view.stride + view.offset + col
    };
    let scale = 1.0 / (s.head_dim as f64).sqrt();
    for b in 0..s.batch {
        for h in 0..s.heads {
            for i in 0..s.lq {
                let scores: Vec<f64> = (0..s.lk)
                    .map(|j| {
                        (0..s.head_dim)
                            .map(|e| {
                                let c = h * s.head_dim + e;
                                q[at(&s.q, s.lq, b, i, c)] as f64
                                    * k[at(&s.k, s.lk, b, j, c)] as f64
                            })
                            .sum::<f64>()
                            * scale
                    })
                    .collect();
                let p = softmax_row_ref(&scores);
                for e in 0..s.head_dim {
                    let c = h * s.head_dim + e;
                    o[at(&s.o, s.lq, b, i, c)] = (0..s.lk)
                        .map(|j| p[j] * v[at(&s.v, s.lk, b, j, c)] as f64)
                        .sum();
                }
            }
        }
    }
    o
}
