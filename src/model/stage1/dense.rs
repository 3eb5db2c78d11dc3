//! The dense tail of Stage 1 on the GPU: conv_out (1×1 over the BEV map),
//! the BEV fuser (nine 3×3 convs and a global max-pool) and the box-aware
//! regression head. Weights are batch-norm-folded (see [`super::fold`]).
//!
//! Layout: the BEV input is [2T, C·D, H, W] with items (2t, 2t+1) =
//! (previous, current) frame of target t. After conv_out the two frames of a
//! target are adjacent in memory, so [2T, C, H, W] *is* the channel concat
//! [T, 2C, H, W] = [prev ‖ this] that the fuser reads: no copy is needed.

use super::config::{FUSER_STRIDES, Stage1Config};
use crate::gpu::{GpuError, ProgramBuilder, TensorId};
use crate::ops::conv2d::{Conv2dShape, conv2d, conv2d_ref, pack_weights};
use crate::ops::elementwise::{add, add_ref};
use crate::ops::linear::{LinearShape, linear, linear_ref};
use crate::ops::pool::{global_max_pool, global_max_pool_ref};
use rand::Rng;

/// A folded conv layer, weights in PyTorch layout [cout, cin, k, k].
#[derive(Clone, Debug)]
pub struct FoldedConv {
    /// Input channels.
    pub cin: usize,
    /// Output channels.
    pub cout: usize,
    /// Kernel size (1 or 3).
    pub ksize: usize,
    /// Stride (1 or 2).
    pub stride: usize,
    /// Weights [cout, cin, k, k].
    pub w: Vec<f32>,
    /// Bias `[cout]`.
    pub b: Vec<f32>,
}

/// A folded linear layer, weights in PyTorch layout [out, in].
#[derive(Clone, Debug)]
pub struct FoldedLinear {
    /// Input features.
    pub inp: usize,
    /// Output features.
    pub out: usize,
    /// Weights [out, in].
    pub w: Vec<f32>,
    /// Bias `[out]`.
    pub b: Vec<f32>,
    /// ReLU after the bias.
    pub relu: bool,
}

/// All folded weights of the dense tail.
#[derive(Clone, Debug)]
pub struct DenseTailWeights {
    /// conv_out: 1×1, BEV channels c·D + d → bev_channels, ReLU.
    pub conv_out: FoldedConv,
    /// The nine fuser convs, each followed by ReLU.
    pub fuser: Vec<FoldedConv>,
    /// The box-aware size MLP (Linear+BN+ReLU, Linear), if the config has one.
    pub wlh_mlp: Option<[FoldedLinear; 2]>,
    /// The regression head: three Linear+BN+ReLU and the final Linear to 6.
    pub head: [FoldedLinear; 4],
}

fn random_uniform(rng: &mut impl Rng, n: usize, fan_in: usize) -> Vec<f32> {
    // He-uniform keeps activations bounded through ReLU stacks.
    let a = (6.0 / fan_in as f32).sqrt();
    (0..n).map(|_| rng.random_range(-a..a)).collect()
}

impl FoldedConv {
    fn random(rng: &mut impl Rng, cin: usize, cout: usize, ksize: usize, stride: usize) -> Self {
        let w = random_uniform(rng, cout * cin * ksize * ksize, cin * ksize * ksize);
        let b = (0..cout).map(|_| rng.random_range(-0.1..0.1)).collect();
        Self {
            cin,
            cout,
            ksize,
            stride,
            w,
            b,
        }
    }

    fn shape(&self, batch: usize, hw: usize) -> Conv2dShape {
        Conv2dShape {
            batch,
            cin: self.cin,
            h: hw,
            w: hw,
            cout: self.cout,
            ksize: self.ksize,
            stride: self.stride,
            relu: true,
        }
    }
}

impl FoldedLinear {
    fn random(rng: &mut impl Rng, inp: usize, out: usize, relu: bool) -> Self {
        let w = random_uniform(rng, out * inp, inp);
        let b = (0..out).map(|_| rng.random_range(-0.1..0.1)).collect();
        Self {
            inp,
            out,
            w,
            b,
            relu,
        }
    }

    fn shape(&self, rows: usize) -> LinearShape {
        LinearShape {
            rows,
            inp: self.inp,
            out: self.out,
            relu: self.relu,
        }
    }
}

impl DenseTailWeights {
    /// Random weights of the right shapes, for timing and for tests.
    pub fn random(cfg: &Stage1Config, rng: &mut impl Rng) -> Self {
        let conv_out = FoldedConv::random(rng, cfg.bev_in_channels(), cfg.bev_channels, 1, 1);
        let mut cin = 2 * cfg.bev_channels;
        let mut fuser = Vec::new();
        for (&cout, &stride) in cfg.fuser_channels.iter().zip(&FUSER_STRIDES) {
            fuser.push(FoldedConv::random(rng, cin, cout, 3, stride));
            cin = cout;
        }
        let feat = cfg.feature_width();
        let wlh_mlp = cfg.box_aware.then(|| {
            [
                FoldedLinear::random(rng, 3, cfg.wlh_hidden, true),
                FoldedLinear::random(rng, cfg.wlh_hidden, feat, false),
            ]
        });
        let [h0, h1, h2] = cfg.head_widths;
        let head = [
            FoldedLinear::random(rng, feat, h0, true),
            FoldedLinear::random(rng, h0, h1, true),
            FoldedLinear::random(rng, h1, h2, true),
            FoldedLinear::random(rng, h2, 6, false),
        ];
        Self {
            conv_out,
            fuser,
            wlh_mlp,
            head,
        }
    }
}

/// Side of the BEV map (the last sparse stage's H = W).
fn bev_side(cfg: &Stage1Config) -> usize {
    cfg.stage_shapes()[3][2]
}

/// Appends the dense tail for `targets` targets and returns the output
/// tensor [T, 6]: (dx, dy, dz) in the reference box frame, then the three
/// RLE sigma logits (unused at inference).
///
/// `bev` is [2T, C·D, H, W] and `wlh` is [T, 3] (w, l, h of each reference box).
pub fn dense_tail(
    b: &mut ProgramBuilder,
    cfg: &Stage1Config,
    w: &DenseTailWeights,
    targets: usize,
    bev: TensorId,
    wlh: TensorId,
) -> Result<TensorId, GpuError> {
    let t = targets;
    let mut side = bev_side(cfg);
    let conv = |b: &mut ProgramBuilder,
                layer: &FoldedConv,
                batch: usize,
                side: usize,
                x: TensorId,
                name: &str| {
        let s = layer.shape(batch, side);
        let (ho, wo) = s.out_hw();
        let wt = b.constant(format!("{name}.w"), &pack_weights(&s, &layer.w));
        let bias = b.constant(format!("{name}.b"), &layer.b);
        let y = b.tensor(format!("{name}.out"), batch * layer.cout * ho * wo);
        conv2d(b, &s, x, wt, bias, y).map(|()| (y, ho))
    };
    let lin = |b: &mut ProgramBuilder, layer: &FoldedLinear, x: TensorId, name: &str| {
        let wt = b.constant(format!("{name}.w"), &layer.w);
        let bias = b.constant(format!("{name}.b"), &layer.b);
        let y = b.tensor(format!("{name}.out"), t * layer.out);
        linear(b, &layer.shape(t), x, wt, bias, y).map(|()| y)
    };
    b.scope(Some("conv_out"));
    let (mut x, _) = conv(b, &w.conv_out, 2 * t, side, bev, "conv_out")?;
    b.scope(Some("fuser"));
    for (i, layer) in w.fuser.iter().enumerate() {
        (x, side) = conv(b, layer, t, side, x, &format!("fuse.{i}"))?;
    }
    let feat = cfg.feature_width();
    let mut f = b.tensor("fuser.max", t * feat);
    global_max_pool(b, t * feat, side * side, x, f)?;
    b.scope(Some("head"));
    if let Some([l0, l1]) = &w.wlh_mlp {
        let h = lin(b, l0, wlh, "wlh_mlp.0")?;
        let e = lin(b, l1, h, "wlh_mlp.3")?;
        let sum = b.tensor("head.in", t * feat);
        add(b, t * feat, false, f, e, sum)?;
        f = sum;
    }
    for (i, layer) in w.head.iter().enumerate() {
        f = lin(b, layer, f, &format!("regression_head.{}", 3 * i))?;
    }
    b.scope(None);
    Ok(f)
}

fn round(v: Vec<f64>) -> Vec<f32> {
    v.into_iter().map(|x| x as f32).collect()
}

/// CPU reference of [`dense_tail`] (f64 per layer, f32 between layers).
pub fn dense_tail_ref(
    cfg: &Stage1Config,
    w: &DenseTailWeights,
    targets: usize,
    bev: &[f32],
    wlh: &[f32],
) -> Vec<f64> {
    let mut side = bev_side(cfg);
    let s = w.conv_out.shape(2 * targets, side);
    let mut x = round(conv2d_ref(&s, bev, &w.conv_out.w, &w.conv_out.b));
    for layer in &w.fuser {
        let s = layer.shape(targets, side);
        x = round(conv2d_ref(&s, &x, &layer.w, &layer.b));
        side = s.out_hw().0;
    }
    let feat = cfg.feature_width();
    let mut f = round(global_max_pool_ref(targets * feat, side * side, &x));
    if let Some([l0, l1]) = &w.wlh_mlp {
        let h = round(linear_ref(&l0.shape(targets), wlh, &l0.w, &l0.b));
        let e = round(linear_ref(&l1.shape(targets), &h, &l1.w, &l1.b));
        f = round(add_ref(false, &f, &e));
    }
    let (last, hidden) = w.head.split_last().expect("four head layers");
    for layer in hidden {
        f = round(linear_ref(&layer.shape(targets), &f, &layer.w, &layer.b));
    }
    linear_ref(&last.shape(targets), &f, &last.w, &last.b)
}
