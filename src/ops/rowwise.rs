//! Row-wise fused networks (`rowwise.wgsl`): one workgroup runs a whole
//! small network for one row, its stages separated by barriers instead of
//! dispatches. Two kernels:
//!
//! - [`IMM`]: the whole TrajFormer CVAE (or its MLP ablation) of one call
//!   in **one dispatch** on a hardware adapter, one workgroup per
//!   (target, sample) row, instead of the 357 dispatches of the unfused
//!   kernels ([`crate::ops::variant`]: the `imm` family);
//! - [`HEAD`]: Stage 1's head (global max-pool, box-aware wlh_mlp, the
//!   regression head) in one dispatch, one workgroup per target.
//!
//! On a software adapter the IMM's decoder passes are split over a few
//! dispatches ([`dispatch_plan`]): Mesa's llvmpipe (gallivm) counts the
//! loop iterations of one shader invocation, all loops together, and
//! silently leaves every loop once 65,535 have run
//! ([`LLVMPIPE_LOOP_CAP`]); a whole full-width IMM needs several times
//! that per lane. The kernel's loops are unrolled (eight inputs per
//! iteration, two head columns) to need fewer dispatches.
//!
//! The host packs every weight into one arena ([`Arena`]): matrices stored
//! `[in, out]`, so that neighbouring lanes read neighbouring words (as f32,
//! or as pairs of halves, [`WeightFormat`]), and one [`Lin`] record per
//! linear layer or layer norm. [`ImmParams`] and
//! [`HeadParams`] say where each part is and lay out each row's scratch.
//! Each kernel computes a whole part of a model, so its CPU reference is
//! the model's: `model::imm::ImmReference` in f64 (`tests/model/imm_gpu.rs`,
//! on NaN-poisoned outputs and odd sizes) and Stage 1's `dense_tail_ref`
//! (`tests/model/stage1_dense.rs`).

use super::variant::WeightFormat;
use super::{Kernel, attention::MAX_HEAD_DIM, check_len};
use crate::gpu::{Dispatch, GpuError, ProgramBuilder, TensorId};
use crate::shader;
use half::f16;

/// Lanes per workgroup (`WG` of the WGSL); also the most rows (positions)
/// one layer norm of the kernel handles.
pub const LANES: usize = 64;

/// Records per transformer layer (`RECORDS_PER_LAYER` of the WGSL), in
/// this order: Q/K/V stacked, self-attention out, cross Q, cross K/V
/// stacked, cross out, linear1, linear2, norm1, norm2, the last norm.
pub const RECORDS_PER_LAYER: usize = 10;

wgsl_struct! {
    /// One linear layer y = x·W + b of the arena (W `[inp, outp]` at word
    /// `wo`, b at `bo`, ReLU when `relu` ≠ 0), or one layer norm (γ at
    /// `wo`, β at `bo`).
    pub struct Lin as "Lin" {
        /// Word offset of W (or γ).
        pub wo: u32,
        /// Word offset of b (or β).
        pub bo: u32,
        /// Input width.
        pub inp: u32,
        /// Output width.
        pub outp: u32,
        /// 1: ReLU after the bias.
        pub relu: u32,
    }
}

/// The packed weights of one model: 32-bit words and [`Lin`] records.
/// Biases, norms and tables are f32 words; matrices are f32 words
/// `[inp, outp]`, or with [`WeightFormat::F16`] halves paired along the
/// input, word `(k / 2) · outp + o` holding inputs k (low half) and k + 1
/// (high half, 0 past an odd `inp`) of output o.
#[derive(Clone, Debug, Default)]
pub struct Arena {
    /// Every weight, bias and table.
    pub words: Vec<u32>,
    /// One record per layer, in the order they were added.
    pub records: Vec<Lin>,
    /// How the matrices are stored.
    pub format: WeightFormat,
}

impl Arena {
    /// An empty arena whose matrices are stored as `format`.
    pub fn new(format: WeightFormat) -> Self {
        Self {
            format,
            ..Self::default()
        }
    }

    fn push(&mut self, v: impl IntoIterator<Item = f64>) -> u32 {
        let at = self.words.len() as u32;
        self.words
            .extend(v.into_iter().map(|x| (x as f32).to_bits()));
        at
    }

    fn record(&mut self, l: Lin) -> u32 {
        self.records.push(l);
        (self.records.len() - 1) as u32
    }

    /// Adds a linear layer given in PyTorch's layout (`w` `[out, inp]`
    /// row-major, `b` `[out]`, f32 or f64) and returns its record's index.
    pub fn linear<T: Copy + Into<f64>>(
        &mut self,
        (inp, out): (usize, usize),
        w: &[T],
        b: &[T],
        relu: bool,
    ) -> u32 {
        let at = |k: usize, o: usize| -> f64 { if k < inp { w[o * inp + k].into() } else { 0.0 } };
        let wo = match self.format {
            WeightFormat::F32 => self.push((0..inp * out).map(|i| at(i / out, i % out))),
            WeightFormat::F16 => {
                let wo = self.words.len() as u32;
                self.words.extend((0..inp.div_ceil(2) * out).map(|i| {
                    let (k, o) = (2 * (i / out), i % out);
                    let half = |v: f64| u32::from(f16::from_f64(v).to_bits());
                    half(at(k, o)) | (half(at(k + 1, o)) << 16)
                }));
                wo
            }
        };
        let bo = self.push(b.iter().map(|&v| v.into()));
        self.record(Lin {
            wo,
            bo,
            inp: inp as u32,
            outp: out as u32,
            relu: u32::from(relu),
        })
    }

    /// Adds a layer norm (γ, β) and returns its record's index.
    pub fn norm(&mut self, gamma: &[f64], beta: &[f64]) -> u32 {
        let wo = self.push(gamma.iter().copied());
        let bo = self.push(beta.iter().copied());
        let d = gamma.len() as u32;
        self.record(Lin {
            wo,
            bo,
            inp: d,
            outp: d,
            relu: 0,
        })
    }

    /// Adds an unused record slot (an encoder layer's cross-attention).
    pub fn unused(&mut self) -> u32 {
        self.record(Lin::default())
    }

    /// Adds a table of words (a positional table) and returns its offset.
    pub fn table(&mut self, v: &[f64]) -> u32 {
        self.push(v.iter().copied())
    }
}

wgsl_struct! {
    /// Parameters of `rowwise.wgsl`: the sizes, where each part of the model
    /// sits in the arena (record indices, or word offsets for the tables),
    /// and each row's scratch regions (`s_*`, word offsets inside a row's
    /// `stride` words). Made by [`ImmParams::new`].
    pub struct ImmParams as "Params" {
        /// 1: this dispatch runs the encoder, the prior and the latent first.
        pub encode: u32,
        /// First decoder pass this dispatch runs.
        pub step_from: u32,
        /// One past the last decoder pass this dispatch runs (the output is
        /// written when it is the horizon).
        pub step_to: u32,
        /// (target, sample) rows: workgroups.
        pub rows: u32,
        /// Scratch words per row.
        pub stride: u32,
        /// Model width d.
        pub d: u32,
        /// Attention heads.
        pub heads: u32,
        /// History length H.
        pub hist: u32,
        /// Horizon T (decoder passes).
        pub horizon: u32,
        /// Latent size.
        pub nz: u32,
        /// Encoder layers.
        pub enc_layers: u32,
        /// Decoder layers.
        pub dec_layers: u32,
        /// 1: the MLP body (no attention), 0: TrajFormer.
        pub mlp_body: u32,
        /// Output-head layers (out_mlp, then out_fc).
        pub head_layers: u32,
        /// Attention scale 1 / √(d / heads).
        pub scale: f32,
        /// Record of the past embedding.
        pub past_embed: u32,
        /// Word offset of the past positional table `[H, d]`.
        pub past_table: u32,
        /// Record of the decoder embedding.
        pub dec_embed: u32,
        /// Word offset of the decoder positional table `[T, d]`.
        pub dec_table: u32,
        /// Record of p_z_net.
        pub p_z: u32,
        /// Record of the MLP body's token half (unused by TrajFormer).
        pub fuse_x: u32,
        /// Record of the MLP body's context half (unused by TrajFormer).
        pub fuse_c: u32,
        /// Record of the first head layer.
        pub head: u32,
        /// Record of the first transformer layer (encoder layers, then decoder).
        pub layers: u32,
        /// Past features `[H, 6]`.
        pub s_in: u32,
        /// Decoder embeddings `[T, d]`.
        pub s_x0: u32,
        /// Layer outputs `[L, d]`.
        pub s_xa: u32,
        /// Layer outputs `[L, d]`.
        pub s_xb: u32,
        /// The first decoder layer's Q/K/V, kept across passes `[T, 3d]`.
        pub s_qkv0: u32,
        /// Q/K/V of the other layers `[L, 3d]`.
        pub s_qkv: u32,
        /// Cross-attention queries `[L, d]`.
        pub s_qc: u32,
        /// Attention outputs `[L, d]`.
        pub s_att: u32,
        /// Projections `[L, d]`.
        pub s_proj: u32,
        /// After the first norm `[L, d]`.
        pub s_h1: u32,
        /// After the cross-attention norm `[L, d]`.
        pub s_h2: u32,
        /// Feed-forward hidden `[L, ff]`.
        pub s_hid: u32,
        /// Head hidden `[L, widest]`.
        pub s_ha: u32,
        /// Head hidden `[L, widest]`.
        pub s_hb: u32,
        /// Cross-attention K/V per decoder layer `[layers, H, 2d]`.
        pub s_mem: u32,
        /// Context mean `[d]`.
        pub s_mean: u32,
        /// The MLP body's context term `[d]`.
        pub s_fctx: u32,
        /// Prior (μ, logvar) `[2 nz]`.
        pub s_prior: u32,
        /// z and heading `[nz + 2]`.
        pub s_zh: u32,
        /// Decoder tokens `[T, nz + 4]`.
        pub s_tok: u32,
        /// Decoder outputs `[T, 2]`.
        pub s_y: u32,
    }
}

/// The sizes of one fused IMM call.
#[derive(Clone, Debug)]
pub struct ImmShape {
    /// (target, sample) rows.
    pub rows: usize,
    /// Model width d.
    pub d: usize,
    /// Attention heads.
    pub heads: usize,
    /// Feed-forward width.
    pub ff: usize,
    /// History length H.
    pub hist: usize,
    /// Horizon T.
    pub horizon: usize,
    /// Latent size.
    pub nz: usize,
    /// Encoder layers (0 with the MLP body).
    pub enc_layers: usize,
    /// Decoder layers (0 with the MLP body).
    pub dec_layers: usize,
    /// The MLP body instead of TrajFormer.
    pub mlp_body: bool,
    /// Widths of the output head's layers, out_fc's (2) last.
    pub head_widths: Vec<usize>,
}

impl ImmParams {
    /// The sizes and scratch layout of `s`; the caller sets where the
    /// model's parts sit in its [`Arena`] (`past_embed` … `layers`). Fails
    /// on sizes the kernel cannot hold (a head wider than `MAX_HEAD_DIM`,
    /// more than [`LANES`] positions).
    pub fn new(s: &ImmShape) -> Result<Self, GpuError> {
        let longest = s.hist.max(s.horizon);
        let dh = s.d / s.heads.max(1);
        if s.heads == 0 || dh == 0 || dh > MAX_HEAD_DIM || longest > LANES || s.hist == 0 {
            return Err(GpuError::Shape {
                tensor: "imm".into(),
                message: format!(
                    "the fused IMM holds heads of 1..={MAX_HEAD_DIM} and 1..={LANES} positions: {s:?}"
                ),
            });
        }
        let (d, l) = (s.d, longest);
        let widest = s.head_widths.iter().copied().max().unwrap_or(2);
        let mut next = 0usize;
        let mut region = |words: usize| {
            let at = next as u32;
            next += words.max(1);
            at
        };
        let u = |v: usize| v as u32;
        let mut p = ImmParams {
            rows: u(s.rows),
            d: u(d),
            heads: u(s.heads),
            hist: u(s.hist),
            horizon: u(s.horizon),
            nz: u(s.nz),
            enc_layers: u(s.enc_layers),
            dec_layers: u(s.dec_layers),
            mlp_body: u32::from(s.mlp_body),
            head_layers: u(s.head_widths.len()),
            scale: 1.0 / (dh as f32).sqrt(),
            s_in: region(s.hist * 6),
            s_x0: region(s.horizon * d),
            s_xa: region(l * d),
            s_xb: region(l * d),
            s_qkv0: region(s.horizon * 3 * d),
            s_qkv: region(l * 3 * d),
            s_qc: region(l * d),
            s_att: region(l * d),
            s_proj: region(l * d),
            s_h1: region(l * d),
            s_h2: region(l * d),
            s_hid: region(l * s.ff),
            s_ha: region(l * widest),
            s_hb: region(l * widest),
            s_mem: region(s.dec_layers * s.hist * 2 * d),
            s_mean: region(d),
            s_fctx: region(d),
            s_prior: region(2 * s.nz),
            s_zh: region(s.nz + 2),
            s_tok: region(s.horizon * (s.nz + 4)),
            s_y: region(s.horizon * 2),
            ..Default::default()
        };
        p.stride = u(next);
        Ok(p)
    }
}

/// Loop iterations (all loops, all back-edges) that llvmpipe lets one
/// shader invocation run before it leaves every loop
/// (`LP_MAX_TGSI_LOOP_ITERATIONS` of Mesa's gallivm).
pub const LLVMPIPE_LOOP_CAP: usize = 65_535;

/// The share of [`LLVMPIPE_LOOP_CAP`] a software dispatch is planned to:
/// half, so that [`loop_iterations`] may undercount by up to 2×. Measured
/// at full widths: planned to the whole cap (3 dispatches) the fused IMM
/// still matched the reference, planned to 1.5× the cap (2) it did not.
pub const SOFTWARE_LOOP_BUDGET: usize = LLVMPIPE_LOOP_CAP / 2;

/// Loop iterations per lane of `rowwise.wgsl`'s pieces, written after its loops.
struct Cost<'s>(&'s ImmShape);

impl Cost<'_> {
    fn lanes(n: usize) -> usize {
        n.div_ceil(LANES) + 1
    }

    fn linear(&self, (inp, out): (usize, usize), rows: usize) -> usize {
        let per_block = inp / 8 + inp % 8 + 4 + 3;
        Self::lanes(out) * (1 + rows.div_ceil(4) * per_block) + 1
    }

    fn norm(&self, rows: usize) -> usize {
        2 * (self.0.d / 2 + 1) + Self::lanes(rows * self.0.d)
    }

    fn attend(&self, rows: usize, keys: usize) -> usize {
        let s = self.0;
        let dh = s.d / s.heads.max(1);
        let pairs = dh / 2 + dh % 2 + 1;
        Self::lanes(rows * s.heads) * (3 * pairs + keys * (2 * pairs + 1) + 2)
    }

    fn table(&self, rows: usize) -> usize {
        Self::lanes(rows * self.0.d)
    }

    /// One layer over `len` positions, queries from `r0`, Q/K/V made from `cached`.
    fn layer(&self, len: usize, r0: usize, cached: usize, cross: bool) -> usize {
        let (d, ff) = (self.0.d, self.0.ff);
        let q = len - r0;
        let mut n = self.linear((d, 3 * d), len - cached)
            + self.attend(q, len)
            + self.linear((d, d), q)
            + self.norm(q);
        if cross {
            n += 2 * self.linear((d, d), q) + self.attend(q, self.0.hist) + self.norm(q);
        }
        n + self.linear((d, ff), q) + self.linear((ff, d), q) + self.norm(q)
    }

    fn encode(&self) -> usize {
        let s = self.0;
        let (d, h) = (s.d, s.hist);
        let body = if s.mlp_body {
            self.linear((d, d), 1)
        } else {
            s.enc_layers * (self.layer(h, 0, 0, false) + 1)
                + s.dec_layers * (self.linear((d, 2 * d), h) + 1)
        };
        Self::lanes(h * 6)
            + self.linear((6, d), h)
            + self.table(h)
            + body
            + Self::lanes(d) * (h + 1)
            + self.linear((d, 2 * s.nz), 1)
            + Self::lanes(s.nz + 2)
    }

    fn step(&self, step: usize) -> usize {
        let s = self.0;
        let (d, len) = (s.d, step + 1);
        let r0 = if len == s.horizon { 0 } else { step };
        let body = if s.mlp_body {
            self.linear((d, d), len - r0) + Self::lanes((len - r0) * d)
        } else {
            (0..s.dec_layers)
                .map(|l| {
                    let top = l + 1 == s.dec_layers;
                    let cached = if l == 0 { step } else { 0 };
                    self.layer(len, if top { r0 } else { 0 }, cached, true) + 1
                })
                .sum()
        };
        let mut inp = d;
        let head: usize = s
            .head_widths
            .iter()
            .map(|&out| {
                let n = self.linear((inp, out), len - r0) + 1;
                inp = out;
                n
            })
            .sum();
        Self::lanes(s.nz + 4) + self.linear((s.nz + 4, d), 1) + self.table(1) + body + head + 1
    }
}

/// Loop iterations per lane of a dispatch that runs the encoder (when
/// `encode`) and the decoder passes `steps`, as `rowwise.wgsl` is written.
pub fn loop_iterations(s: &ImmShape, encode: bool, steps: std::ops::Range<usize>) -> usize {
    let c = Cost(s);
    let last = if steps.end == s.horizon {
        Cost::lanes(2 * s.horizon)
    } else {
        0
    };
    usize::from(encode) * c.encode() + steps.map(|t| c.step(t) + 1).sum::<usize>() + last + 1
}

/// The dispatches of one call: (encode, passes) each. On a hardware
/// adapter one dispatch runs everything; on a software one (`software`)
/// passes are added to a dispatch while [`loop_iterations`] stays within
/// [`SOFTWARE_LOOP_BUDGET`]. A single pass over the budget is an error:
/// llvmpipe would silently cut it short.
pub fn dispatch_plan(
    s: &ImmShape,
    software: bool,
) -> Result<Vec<(bool, std::ops::Range<usize>)>, GpuError> {
    if !software {
        return Ok(vec![(true, 0..s.horizon)]);
    }
    let mut plan: Vec<(bool, std::ops::Range<usize>)> = Vec::new();
    let mut from = 0;
    for t in 0..s.horizon {
        let encode = from == 0;
        if t > from && loop_iterations(s, encode, from..t + 1) > SOFTWARE_LOOP_BUDGET {
            plan.push((encode, from..t));
            from = t;
        }
        let alone = loop_iterations(s, from == 0, from..t + 1);
        if t == from && alone > SOFTWARE_LOOP_BUDGET {
            return Err(GpuError::Shape {
                tensor: "imm".into(),
                message: format!(
                    "pass {t} of the fused IMM needs {alone} loop iterations per lane, \
                     over the software budget {SOFTWARE_LOOP_BUDGET} (llvmpipe stops at \
                     {LLVMPIPE_LOOP_CAP}): {s:?}"
                ),
            });
        }
    }
    plan.push((from == 0, from..s.horizon));
    Ok(plan)
}

/// The fused IMM kernel.
pub const IMM: Kernel<ImmParams, 7> = Kernel::new(
    shader!("rowwise.wgsl", super::PRELUDE),
    "main",
    [
        "lin", "w", "scratch", "output", "features", "heading", "eps",
    ],
);

/// The tensors one fused IMM step binds.
#[derive(Clone, Copy, Debug)]
pub struct ImmBindings {
    /// The arena's records ([`Lin`]).
    pub lin: TensorId,
    /// The arena's words.
    pub w: TensorId,
    /// How the arena stores its matrices ([`Arena::format`]).
    pub format: WeightFormat,
    /// Past features `[rows, H, 6]`.
    pub features: TensorId,
    /// Heading vectors `[rows, 2]`.
    pub heading: TensorId,
    /// ε `[rows, nz]`.
    pub eps: TensorId,
    /// Scratch `[rows, stride]`.
    pub scratch: TensorId,
    /// Scene-normalised trajectories `[rows, T, 2]`.
    pub output: TensorId,
}

/// Appends the whole IMM call of shape `s` (parameters `p`) over `t`:
/// the dispatches of [`dispatch_plan`], `p.rows` workgroups each, for a
/// software adapter when `software`.
pub fn imm(
    b: &mut ProgramBuilder,
    s: &ImmShape,
    p: &ImmParams,
    t: ImmBindings,
    software: bool,
) -> Result<(), GpuError> {
    let rows = p.rows as usize;
    check_len(b, t.features, rows * s.hist * 6, "past features")?;
    check_len(b, t.heading, rows * 2, "headings")?;
    check_len(b, t.eps, rows * s.nz, "latent noise")?;
    check_len(b, t.scratch, rows * p.stride as usize, "scratch")?;
    check_len(b, t.output, rows * s.horizon * 2, "trajectories")?;
    let grid = Dispatch::Direct([p.rows.max(1), 1, 1]);
    let bind = [
        t.lin, t.w, t.scratch, t.output, t.features, t.heading, t.eps,
    ];
    for (encode, steps) in dispatch_plan(s, software)? {
        let q = ImmParams {
            encode: u32::from(encode),
            step_from: steps.start as u32,
            step_to: steps.end as u32,
            ..*p
        };
        let half = f64::from(u8::from(t.format == WeightFormat::F16));
        IMM.step(b, "imm", &[("HALF", half)], &q, bind, grid)?;
    }
    Ok(())
}

wgsl_struct! {
    /// Parameters of `rowwise.wgsl`'s `head` (Stage 1's head): sizes,
    /// records and each target's scratch regions. Made by [`HeadParams::new`].
    pub struct HeadParams as "Head" {
        /// Targets: workgroups.
        pub rows: u32,
        /// Scratch words per target.
        pub stride: u32,
        /// Feature width (channels of the fuser's last map).
        pub feat: u32,
        /// Cells of that map (side × side).
        pub cells: u32,
        /// 1: wlh_mlp (records 0 and 1) is added to the pooled feature.
        pub box_aware: u32,
        /// Record of the regression head's first layer.
        pub first: u32,
        /// Regression-head layers.
        pub layers: u32,
        /// The pooled feature `[feat]`.
        pub s_f: u32,
        /// Hidden `[widest]`.
        pub s_a: u32,
        /// Hidden `[widest]`.
        pub s_b: u32,
        /// w, l, h `[3]`.
        pub s_wlh: u32,
    }
}

impl HeadParams {
    /// The head over `targets` targets of a `feat`-channel map of `cells`
    /// cells, whose layers are the arena's records `first..first + layers`
    /// (after wlh_mlp's two when `box_aware`) and none wider than `widest`.
    pub fn new(
        targets: usize,
        (feat, cells): (usize, usize),
        box_aware: bool,
        (first, layers): (u32, u32),
        widest: usize,
    ) -> Self {
        let widest = widest.max(feat) as u32;
        let feat = feat as u32;
        Self {
            rows: targets as u32,
            stride: feat + 2 * widest + 3,
            feat,
            cells: cells as u32,
            box_aware: u32::from(box_aware),
            first,
            layers,
            s_f: 0,
            s_a: feat,
            s_b: feat + widest,
            s_wlh: feat + 2 * widest,
        }
    }
}

/// Stage 1's head kernel.
pub const HEAD: Kernel<HeadParams, 6> = Kernel::new(
    shader!("rowwise.wgsl", super::PRELUDE),
    "head",
    ["lin", "w", "scratch", "output", "hd_map", "hd_wlh"],
);

/// Appends Stage 1's head: `out` `[targets, out_width]` from the fuser's
/// last map `map` `[targets, feat, cells]` and the boxes' sizes `wlh`
/// `[targets, 3]`, through the arena `lin` / `w` (f32 matrices,
/// [`WeightFormat::F32`]), in one dispatch.
pub fn head(
    b: &mut ProgramBuilder,
    p: &HeadParams,
    (lin, w): (TensorId, TensorId),
    (map, wlh): (TensorId, TensorId),
    (scratch, out): (TensorId, TensorId),
    out_width: usize,
) -> Result<(), GpuError> {
    let t = p.rows as usize;
    check_len(b, map, t * (p.feat * p.cells) as usize, "fuser map")?;
    check_len(b, wlh, t * 3, "box sizes")?;
    check_len(b, scratch, t * p.stride as usize, "scratch")?;
    check_len(b, out, t * out_width, "head output")?;
    let grid = Dispatch::Direct([p.rows.max(1), 1, 1]);
    HEAD.step(b, "head", &[], p, [lin, w, scratch, out, map, wlh], grid)
}
