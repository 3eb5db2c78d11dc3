//! The IMM on the GPU as a [`GpuStep`]: every step of one call appended to
//! a [`ProgramBuilder`], so it records into the same compute pass as Stage 1
//! with no host round trip between the 12 autoregressive passes; on its
//! own it runs in a [`crate::model::step::Standalone`].
//!
//! Rows are (target, sample) pairs, `targets × samples` of them; the past
//! encoder runs on each row (the released code also repeats the context and
//! the prior K times). Every pass recomputes every position through the
//! first decoder layer, since the self-attention has no causal mask
//! (docs/imm.md §6.1). Only exact shortcuts (docs/imm.md §6.2) are used:
//! - the cross-attention K/V of the context are computed once per call;
//! - before the last pass, the last decoder layer and the head run for the
//!   newest position only (its self-attention still sees every position);
//! - `input_fc` and `pos_encoder.fc` are one affine map composed on the host
//!   in f64, the positional half fc[:, d:]·pe[t] a per-position table;
//! - residual add and post-norm are one kernel (`shaders/glue.wgsl`).

use super::call::{ImmError, ImmTarget, PreparedTarget, Trajectories, prepare_batch};
use super::config::ImmConfig;
use super::latent::Latent;
use super::layers::{PositionalEncoding, TransformerLayer};
use super::network::{Body, PAST_FEATURES};
use super::weights::ImmWeights;
use crate::gpu::{Dispatch, GpuError, Program, ProgramBuilder, TensorId};
use crate::model::nn::{AttentionTensors, LayerNorm, LayerNormTensors, Linear, LinearTensors};
use crate::model::step::GpuStep;
use crate::ops::attention::{AttentionShape, View, attention};
use crate::ops::glue::{
    ADD_LAYER_NORM, ADD_ROWS, GlueParams, LATENT, MEAN_ROWS, PrevTokens, append_token,
};
use crate::ops::rowwise::{Arena, ImmBindings, ImmParams, ImmShape, imm};
use crate::ops::variant::KernelVariant;
use crate::ops::{Kernel, groups};

/// The host-written inputs and the output of one IMM call on the GPU,
/// with the sizes it was recorded for.
#[derive(Debug, Clone)]
pub struct ImmGpuTensors {
    /// The configuration of the recorded weights.
    pub config: ImmConfig,
    /// Targets per call.
    pub targets: usize,
    /// Samples per target.
    pub samples: usize,
    /// Past feature rows `[rows, history_len, 6]`, rows = targets × samples.
    pub features: TensorId,
    /// Heading vectors `[rows, 2]`.
    pub heading: TensorId,
    /// ε `[rows, nz]`.
    pub eps: TensorId,
    /// Scene-normalised trajectories `[rows, horizon, 2]`, IMM units.
    pub output: TensorId,
}

fn f32s(v: &[f64]) -> Vec<f32> {
    v.iter().map(|&x| x as f32).collect()
}

struct GpuLayer {
    self_attn: AttentionTensors,
    cross_attn: Option<AttentionTensors>,
    linear1: LinearTensors,
    linear2: LinearTensors,
    norms: Vec<LayerNormTensors>,
}

impl GpuLayer {
    fn of(b: &mut ProgramBuilder, name: &str, l: &TransformerLayer) -> Self {
        Self {
            self_attn: l.self_attn.record(b, &format!("{name}.self"), false),
            cross_attn: l
                .cross_attn
                .as_ref()
                .map(|a| a.record(b, &format!("{name}.cross"), true)),
            linear1: l.ffn.linear1.record(b, &format!("{name}.linear1")),
            linear2: l.ffn.linear2.record(b, &format!("{name}.linear2")),
            norms: l
                .norms
                .iter()
                .enumerate()
                .map(|(i, n)| n.record(b, &format!("{name}.norm{}", i + 1)))
                .collect(),
        }
    }
}

/// `input_fc` then `pos_encoder`, as one linear layer
/// fc[:, :d]·input_fc (composed in f64 on the host) plus the per-position
/// table fc[:, d:]·pe[t]: the same affine map as the reference.
struct GpuEmbedding {
    fc: LinearTensors,
    table: TensorId,
}

/// `input_fc` then `pos_encoder` as one affine map: the layer
/// fc[:, :d]·input_fc (composed in f64) and the per-position table
/// fc[:, d:]·pe[t] of the first `rows` positions.
fn composed_embedding(
    input_fc: &Linear<f64>,
    p: &PositionalEncoding,
    rows: usize,
) -> (Linear<f64>, Vec<f64>) {
    let d = p.d;
    let half = |cols| p.fc.columns(cols, false);
    let (on_x, on_pe) = (half(0..d), half(d..2 * d));
    // Column k of the composition is on_x applied to column k of input_fc.
    let columns: Vec<f64> = (0..input_fc.inp)
        .flat_map(|k| input_fc.w.iter().skip(k).step_by(input_fc.inp).copied())
        .collect();
    let composed_t = on_x.apply(&columns); // [inp, d]
    let weight: Vec<f64> = (0..d)
        .flat_map(|o| composed_t.iter().skip(o).step_by(d).copied())
        .collect();
    let bias: Vec<f64> = on_x
        .apply(&input_fc.b)
        .iter()
        .zip(&p.fc.b)
        .map(|(a, b)| a + b)
        .collect();
    let layer = Linear {
        inp: input_fc.inp,
        out: d,
        w: weight,
        b: bias,
        relu: false,
    };
    (layer, on_pe.apply(&p.pe[..rows * d]))
}

impl GpuEmbedding {
    fn of(
        b: &mut ProgramBuilder,
        name: &str,
        input_fc: &Linear<f64>,
        p: &PositionalEncoding,
        rows: usize,
    ) -> Self {
        let (layer, table) = composed_embedding(input_fc, p, rows);
        Self {
            fc: layer.record(b, &format!("{name}.fc")),
            table: b.constant(format!("{name}.pe_table"), &f32s(&table)),
        }
    }
}

/// What turns decoder tokens into features, on the GPU.
enum GpuBody {
    Trajformer {
        encoder: Vec<GpuLayer>,
        decoder: Vec<GpuLayer>,
    },
    Mlp {
        fuse_tokens: LinearTensors,
        fuse_context: LinearTensors,
    },
}

/// Appends steps, allocating one scratch tensor per role at the largest
/// size any pass needs.
struct Recorder<'b, 'g> {
    b: &'b mut ProgramBuilder<'g>,
    /// (target, sample) rows.
    rows: usize,
    /// Model width.
    d: usize,
    /// Longest sequence (history or horizon).
    max_len: usize,
    scratch: Vec<(String, TensorId)>,
}

impl Recorder<'_, '_> {
    fn scratch(&mut self, role: &str, width: usize) -> TensorId {
        if let Some((_, t)) = self.scratch.iter().find(|(r, _)| r == role) {
            return *t;
        }
        let t = self
            .b
            .tensor(format!("imm.{role}"), self.rows * self.max_len * width);
        self.scratch.push((role.to_string(), t));
        t
    }

    /// y = layer(x) over `rows` rows, into the scratch tensor of `role`.
    fn linear(
        &mut self,
        l: &LinearTensors,
        x: TensorId,
        rows: usize,
        role: &str,
    ) -> Result<TensorId, GpuError> {
        let y = self.scratch(role, l.out);
        l.apply(self.b, rows, x, y)?;
        Ok(y)
    }

    fn glue<const N: usize>(
        &mut self,
        kernel: &Kernel<GlueParams, N>,
        [a, b, c, d]: [u32; 4],
        bindings: [TensorId; N],
        n: usize,
    ) -> Result<(), GpuError> {
        let grid = Dispatch::Direct([groups(n, 64), 1, 1]);
        let p = GlueParams { a, b, c, d };
        kernel.step(self.b, "imm_glue", &[], &p, bindings, grid)
    }

    /// y[row] = x[row] + t[(row / group) % period].
    fn add_rows(
        &mut self,
        x: TensorId,
        t: TensorId,
        rows: usize,
        width: usize,
        (group, period): (usize, usize),
        role: &str,
    ) -> Result<TensorId, GpuError> {
        let y = self.scratch(role, width);
        let u = |v: usize| v as u32;
        self.glue(
            &ADD_ROWS,
            [u(rows), u(width), u(group), u(period)],
            [x, t, y],
            rows * width,
        )?;
        Ok(y)
    }

    /// LayerNorm(x[r·stride + offset] + u[r]) for `rows` rows of width d.
    fn add_norm(
        &mut self,
        x: TensorId,
        (stride, offset): (usize, usize),
        u: TensorId,
        n: &LayerNormTensors,
        rows: usize,
        role: &str,
    ) -> Result<TensorId, GpuError> {
        let d = self.d;
        let y = self.scratch(role, d);
        let u32s = |v: usize| v as u32;
        let words = [u32s(rows), u32s(d), u32s(stride), u32s(offset)];
        self.glue(&ADD_LAYER_NORM, words, [x, u, n.w, n.b, y], rows)?;
        Ok(y)
    }

    /// One transformer layer over `seqs` sequences of `len` rows of `x`;
    /// `memory` is the cross-attention K/V `[seqs, mem_len, 2d]`. With
    /// `last_only`, only each sequence's last position is computed (its
    /// self-attention still attends over all positions). Returns the output
    /// `[seqs · (1 or len), d]`.
    fn layer(
        &mut self,
        l: &GpuLayer,
        x: TensorId,
        (seqs, len): (usize, usize),
        memory: Option<(TensorId, usize)>,
        last_only: bool,
    ) -> Result<TensorId, GpuError> {
        let d = self.d;
        let heads = l.self_attn.heads;
        let q_len = if last_only { 1 } else { len };
        let rows = seqs * q_len;
        let view = |stride, offset| View { stride, offset };
        let qkv = self.linear(&l.self_attn.q_or_qkv, x, seqs * len, "qkv")?;
        let att = self.scratch("att", d);
        let mut s = AttentionShape::dense(seqs, q_len, len, heads, d / heads);
        s.q = if last_only {
            view(len * 3 * d, (len - 1) * 3 * d)
        } else {
            view(3 * d, 0)
        };
        (s.k, s.v) = (view(3 * d, d), view(3 * d, 2 * d));
        attention(self.b, &s, qkv, qkv, qkv, att)?;
        let proj = self.linear(&l.self_attn.out, att, rows, "proj")?;
        let pick = if last_only { (len, len - 1) } else { (1, 0) };
        let mut h = self.add_norm(x, pick, proj, &l.norms[0], rows, "h1")?;
        if let (Some(cross), Some((kv, mem_len))) = (&l.cross_attn, memory) {
            let q = self.linear(&cross.q_or_qkv, h, rows, "q")?;
            let mut s = AttentionShape::dense(seqs, q_len, mem_len, heads, d / heads);
            (s.k, s.v) = (view(2 * d, 0), view(2 * d, d));
            attention(self.b, &s, q, kv, kv, att)?;
            let proj = self.linear(&cross.out, att, rows, "proj")?;
            h = self.add_norm(h, (1, 0), proj, &l.norms[1], rows, "h2")?;
        }
        let hidden = self.linear(&l.linear1, h, rows, "ffn")?;
        let proj = self.linear(&l.linear2, hidden, rows, "proj")?;
        let last = l.norms.len() - 1;
        self.add_norm(h, (1, 0), proj, &l.norms[last], rows, "out")
    }
}

/// What an IMM call is recorded from: its weights and sizes.
#[derive(Clone, Copy)]
pub struct ImmSpec<'w> {
    /// The weights.
    pub weights: &'w ImmWeights,
    /// Targets per call.
    pub targets: usize,
    /// Samples per target.
    pub samples: usize,
}

/// Appends one IMM call for `targets × samples` rows to `b` and returns
/// its tensors, in the kernels of the device's variant: one fused dispatch
/// ([`record_fused`]) or the unfused kernels ([`record_unfused`]). The host
/// writes `features`, `heading` and `eps` before the run; `output` holds
/// the scene-normalised trajectories after it.
fn record(b: &mut ProgramBuilder, spec: ImmSpec<'_>) -> Result<ImmGpuTensors, GpuError> {
    match b.gpu().kernel_variant {
        KernelVariant::Lavapipe => record_unfused(b, spec),
        KernelVariant::Tiled => record_fused(b, spec),
    }
}

/// Adds one transformer layer's [`crate::ops::rowwise::RECORDS_PER_LAYER`] records.
fn pack_layer(a: &mut Arena, l: &TransformerLayer) {
    let s = &l.self_attn;
    Linear::stacked(&[&s.query, &s.key, &s.value]).pack(a);
    s.out.pack(a);
    match &l.cross_attn {
        Some(c) => {
            c.query.pack(a);
            Linear::stacked(&[&c.key, &c.value]).pack(a);
            c.out.pack(a);
        }
        None => (0..3).for_each(|_| {
            a.unused();
        }),
    }
    l.ffn.linear1.pack(a);
    l.ffn.linear2.pack(a);
    let norm = |a: &mut Arena, n: &LayerNorm<f64>| a.norm(&n.w, &n.b);
    norm(a, &l.norms[0]);
    match (&l.cross_attn, l.norms.get(1)) {
        (Some(_), Some(n)) => norm(a, n),
        _ => a.unused(),
    };
    norm(a, &l.norms[l.norms.len() - 1]);
}

/// The host-written inputs of one call `[rows, …]`: features, heading, ε.
fn declare_inputs(b: &mut ProgramBuilder, c: &ImmConfig, rows: usize) -> [TensorId; 3] {
    [
        b.tensor("imm.features", rows * c.history_len * PAST_FEATURES),
        b.tensor("imm.heading", rows * 2),
        b.tensor("imm.eps", rows * c.nz),
    ]
}

impl ImmGpuTensors {
    fn new(spec: &ImmSpec<'_>, [features, heading, eps]: [TensorId; 3], output: TensorId) -> Self {
        Self {
            config: spec.weights.config().clone(),
            targets: spec.targets.max(1),
            samples: spec.samples.max(1),
            features,
            heading,
            eps,
            output,
        }
    }
}

/// The shape of one fused call of `c`'s network over `rows` rows.
fn fused_shape(c: &ImmConfig, net: &super::network::ImmNetwork, rows: usize) -> ImmShape {
    let (encoder, decoder) = match &net.body {
        Body::Trajformer { encoder, decoder } => (encoder.len(), decoder.len()),
        Body::Mlp { .. } => (0, 0),
    };
    ImmShape {
        rows,
        d: c.model_dim,
        heads: c.num_heads,
        ff: c.ff_dim,
        hist: c.history_len,
        horizon: c.horizon,
        nz: c.nz,
        enc_layers: encoder,
        dec_layers: decoder,
        mlp_body: matches!(net.body, Body::Mlp { .. }),
        head_widths: net
            .head
            .mlp
            .iter()
            .chain([&net.head.out_fc])
            .map(|l| l.out)
            .collect(),
    }
}

/// The whole call as one dispatch of the fused IMM kernel
/// (`ops::rowwise`; a few on a software adapter), its weights packed into one
/// arena.
fn record_fused(b: &mut ProgramBuilder, spec: ImmSpec<'_>) -> Result<ImmGpuTensors, GpuError> {
    let c = spec.weights.config();
    let net = spec.weights.network();
    let (d, h, t) = (c.model_dim, c.history_len, c.horizon);
    let rows = spec.targets.max(1) * spec.samples.max(1);
    b.scope(Some("imm"));
    let inputs = declare_inputs(b, c, rows);
    let shape = fused_shape(c, net, rows);
    let mut p = ImmParams::new(&shape)?;
    let mut a = Arena::new(b.gpu().imm_weights);
    let (past, past_table) = composed_embedding(&net.past_input_fc, &net.past_pos, h);
    let (dec, dec_table) = composed_embedding(&net.dec_input_fc, &net.dec_pos, t);
    p.past_embed = past.pack(&mut a);
    p.past_table = a.table(&past_table);
    p.dec_embed = dec.pack(&mut a);
    p.dec_table = a.table(&dec_table);
    p.p_z = net.p_z_net.pack(&mut a);
    p.head = a.records.len() as u32;
    for l in net.head.mlp.iter().chain([&net.head.out_fc]) {
        l.pack(&mut a);
    }
    match &net.body {
        Body::Trajformer { encoder, decoder } => {
            p.layers = a.records.len() as u32;
            for l in encoder.iter().chain(decoder) {
                pack_layer(&mut a, l);
            }
        }
        Body::Mlp { fuse } => {
            p.fuse_x = fuse.columns(0..d, true).pack(&mut a);
            p.fuse_c = fuse.columns(d..2 * d, false).pack(&mut a);
        }
    }
    let output = b.tensor("imm.output", rows * t * 2);
    let [features, heading, eps] = inputs;
    let bindings = ImmBindings {
        lin: b.constant("imm.records", &a.records),
        w: b.constant("imm.weights", &a.words),
        format: a.format,
        features,
        heading,
        eps,
        scratch: b.tensor("imm.scratch", rows * p.stride as usize),
        output,
    };
    imm(b, &shape, &p, bindings, b.gpu().is_software())?;
    b.scope(None);
    b.read_back(output);
    Ok(ImmGpuTensors::new(&spec, inputs, output))
}

/// The whole call in the unfused kernels: one step per linear layer,
/// attention, norm and glue op of every pass.
fn record_unfused(b: &mut ProgramBuilder, spec: ImmSpec<'_>) -> Result<ImmGpuTensors, GpuError> {
    let c = spec.weights.config();
    let net = spec.weights.network();
    let (d, h, t, nz) = (c.model_dim, c.history_len, c.horizon, c.nz);
    let rows = spec.targets.max(1) * spec.samples.max(1);
    b.scope(Some("imm.encoder"));
    let inputs = declare_inputs(b, c, rows);
    let [features, heading, eps] = inputs;

    let past_embed = GpuEmbedding::of(b, "imm.past", &net.past_input_fc, &net.past_pos, h);
    let dec_embed = GpuEmbedding::of(b, "imm.dec", &net.dec_input_fc, &net.dec_pos, t);
    let head: Vec<LinearTensors> = net
        .head
        .mlp
        .iter()
        .enumerate()
        .map(|(i, l)| l.record(b, &format!("imm.dec.out_mlp.{i}")))
        .collect();
    let out_fc = net.head.out_fc.record(b, "imm.dec.out_fc");
    let p_z_net = net.p_z_net.record(b, "imm.dec.p_z_net");
    let body = match &net.body {
        Body::Trajformer { encoder, decoder } => GpuBody::Trajformer {
            encoder: encoder
                .iter()
                .enumerate()
                .map(|(i, l)| GpuLayer::of(b, &format!("imm.enc.{i}"), l))
                .collect(),
            decoder: decoder
                .iter()
                .enumerate()
                .map(|(i, l)| GpuLayer::of(b, &format!("imm.dec.{i}"), l))
                .collect(),
        },
        Body::Mlp { fuse } => GpuBody::Mlp {
            fuse_tokens: fuse.columns(0..d, true).record(b, "imm.dec.fuse_x"),
            fuse_context: fuse.columns(d..2 * d, false).record(b, "imm.dec.fuse_c"),
        },
    };

    let mut r = Recorder {
        b,
        rows,
        d,
        max_len: h.max(t),
        scratch: Vec::new(),
    };
    // Past encoder (docs/imm.md §4, §10) on rows × h tokens, then c̄.
    let p = r.linear(&past_embed.fc, features, rows * h, "pos")?;
    let mut x = r.add_rows(p, past_embed.table, rows * h, d, (1, h), "x")?;
    if let GpuBody::Trajformer { encoder, .. } = &body {
        for layer in encoder {
            x = r.layer(layer, x, (rows, h), None, false)?;
        }
    }
    let context_mean = r.b.tensor("imm.context_mean", rows * d);
    r.glue(
        &MEAN_ROWS,
        [rows as u32, h as u32, d as u32, 0],
        [x, context_mean],
        rows * d,
    )?;
    // Cross-attention K/V of the context, once per call.
    let memory: Vec<TensorId> = match &body {
        GpuBody::Trajformer { decoder, .. } => decoder
            .iter()
            .enumerate()
            .map(|(i, layer)| {
                let kv = layer
                    .cross_attn
                    .as_ref()
                    .and_then(|a| a.kv.as_ref())
                    .expect("decoder layers have cross-attention");
                let y = r.b.tensor(format!("imm.memory.{i}"), rows * h * kv.out);
                kv.apply(r.b, rows * h, x, y).map(|()| y)
            })
            .collect::<Result<_, _>>()?,
        GpuBody::Mlp { .. } => Vec::new(),
    };
    let fused_context = match &body {
        GpuBody::Mlp { fuse_context, .. } => {
            let y = r.b.tensor("imm.fused_context", rows * d);
            fuse_context.apply(r.b, rows, context_mean, y)?;
            Some(y)
        }
        GpuBody::Trajformer { .. } => None,
    };
    // Prior and z (docs/imm.md §5).
    r.b.scope(Some("imm.prior"));
    let prior = r.b.tensor("imm.prior", rows * 2 * nz);
    p_z_net.apply(r.b, rows, context_mean, prior)?;
    let zh = r.b.tensor("imm.zh", rows * (nz + 2));
    r.glue(
        &LATENT,
        [rows as u32, nz as u32, 0, 0],
        [prior, eps, heading, zh],
        rows * (nz + 2),
    )?;

    // The autoregressive decoder (docs/imm.md §6).
    r.b.scope(Some("imm.decoder"));
    let width = c.decoder_input_dim();
    let tokens = [
        r.b.tensor("imm.tokens.0", rows * t * width),
        r.b.tensor("imm.tokens.1", rows * t * width),
    ];
    let output = r.b.tensor("imm.output", rows * t * 2);
    // Rows per sequence that the previous pass left in `output`.
    let mut y_len = 0;
    for pass in 0..t {
        let len = pass + 1;
        let n = rows * len;
        let (prev, tok) = (tokens[(pass + 1) % 2], tokens[pass % 2]);
        let prev = (pass > 0).then_some(PrevTokens {
            tokens: prev,
            len: pass,
            y: output,
            y_len,
        });
        append_token(r.b, (rows, width), prev, zh, tok)?;
        let p = r.linear(&dec_embed.fc, tok, n, "pos")?;
        let x = r.add_rows(p, dec_embed.table, n, d, (1, len), "x")?;
        // Before the last pass only the newest position is fed back, so the
        // last layer and the head run for it alone (docs/imm.md §6.2).
        let last_only = pass + 1 < t;
        let (features, out_rows) = match &body {
            GpuBody::Trajformer { decoder, .. } => {
                let mut x = x;
                for (i, (layer, &kv)) in decoder.iter().zip(&memory).enumerate() {
                    let only = last_only && i + 1 == decoder.len();
                    x = r.layer(layer, x, (rows, len), Some((kv, h)), only)?;
                }
                (x, if last_only { rows } else { n })
            }
            GpuBody::Mlp { fuse_tokens, .. } => {
                let f = r.linear(fuse_tokens, x, n, "fuse")?;
                let ctx = fused_context.expect("built with the MLP body");
                (r.add_rows(f, ctx, n, d, (len, rows), "fused")?, n)
            }
        };
        let mut y = features;
        for (i, l) in head.iter().enumerate() {
            let role = if i % 2 == 0 { "head.a" } else { "head.b" };
            y = r.linear(l, y, out_rows, role)?;
        }
        out_fc.apply(r.b, out_rows, y, output)?;
        y_len = out_rows / rows;
    }
    r.b.scope(None);
    r.b.read_back(output);
    Ok(ImmGpuTensors::new(&spec, inputs, output))
}

/// Inputs prepared for one call, kept to turn the outputs into trajectories.
pub struct PreparedCall {
    prepared: Vec<(PreparedTarget, Vec<f64>)>,
    samples: usize,
}

impl GpuStep for ImmGpuTensors {
    type Spec<'s> = ImmSpec<'s>;
    type Input<'a> = (&'a [ImmTarget], &'a Latent<'a>);
    type Pending = PreparedCall;
    type Output = Vec<Trajectories>;
    type Error = ImmError;

    fn record(b: &mut ProgramBuilder, spec: ImmSpec<'_>) -> Result<Self, GpuError> {
        record(b, spec)
    }

    /// Uploads one call's inputs: at most `targets` targets, and `latent`
    /// must give the recorded sample count.
    fn write(
        &self,
        p: &Program,
        (targets, latent): (&[ImmTarget], &Latent),
    ) -> Result<PreparedCall, ImmError> {
        let (config, capacity, samples) = (&self.config, self.targets, self.samples);
        let k = latent.sample_count(config);
        if k != samples || targets.len() > capacity {
            return Err(ImmError::Gpu(GpuError::Shape {
                tensor: "imm.features".into(),
                message: format!(
                    "built for {capacity} targets × {samples} samples, asked for {} × {k}",
                    targets.len()
                ),
            }));
        }
        let prepared = prepare_batch(config, targets, latent)?;
        let Some(last) = prepared.last() else {
            return Ok(PreparedCall {
                prepared,
                samples: k,
            });
        };
        let (mut features, mut heading, mut eps) = (Vec::new(), Vec::new(), Vec::new());
        // Unused rows repeat the last target.
        for i in 0..capacity {
            let (inputs, e) = prepared.get(i).unwrap_or(last);
            for eps_k in e.chunks_exact(config.nz) {
                features.extend(f32s(&inputs.features));
                heading.extend(f32s(&inputs.heading_vec));
                eps.extend(f32s(eps_k));
            }
        }
        p.write(self.features, &features)?;
        p.write(self.heading, &heading)?;
        p.write(self.eps, &eps)?;
        Ok(PreparedCall {
            prepared,
            samples: k,
        })
    }

    /// The trajectories of a call after the program ran (like
    /// [`super::ImmReference::predict`]).
    fn read(&self, p: &Program, call: PreparedCall) -> Result<Vec<Trajectories>, ImmError> {
        let horizon = self.config.horizon;
        let out: &[f32] = p.read(self.output);
        let per_target = call.samples * horizon * 2;
        Ok(call
            .prepared
            .iter()
            .enumerate()
            .map(|(i, (inputs, _))| {
                let seq: Vec<f64> = out[i * per_target..(i + 1) * per_target]
                    .iter()
                    .map(|&v| f64::from(v))
                    .collect();
                inputs.trajectories(call.samples, horizon, &seq)
            })
            .collect())
    }
}
