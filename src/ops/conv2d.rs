//! Dense 2D convolution (NCHW): 3×3 with stride 1 or 2 and zero padding 1,
//! or 1×1; batch-norm folded into the weights and bias; optional ReLU.
//!
//! Two variants (`ops::variant`, docs/gpu-runtime.md §5.3): [`CONV3X3`] and
//! [`CONV1X1`], register-blocked for lavapipe, and [`CONV_TILED`], an
//! implicit GEMM with split-K for hardware adapters ([`TiledPlan`]).

use super::variant::KernelVariant;
use super::{Kernel, check_len, groups};
use crate::gpu::{Dispatch, GpuError, ProgramBuilder, TensorId};
use crate::shader;

/// Output pixels per workgroup, along x: the tile `shaders/conv2d.wgsl` is
/// generated for (by `tests/kernels/conv2d_wgsl.rs`, which fails when the file differs).
pub const TILE_X: usize = 8;
/// Most lanes per workgroup; each lane owns 4 output channels.
const MAX_LANES: usize = 64;
/// Lanes per workgroup of the tiled variant (`CONV_TILED_LANES` of the WGSL prelude).
pub const TILED_LANES: usize = 256;
/// Most quads × slices of a tiled workgroup: its staging arrays are sized
/// for at least 4 rows of lanes per slice.
const TILED_MAX_QUADS_SLICES: usize = 64;
/// Workgroups a tiled plan aims for: enough to fill a large GPU
/// (an H100 has 132 multiprocessors).
const TILED_TARGET_GROUPS: usize = 128;

wgsl_struct! {
    /// Parameters of `conv2d.wgsl`.
    pub struct Conv2dParams as "Params" {
        /// Batch size.
        pub batch: u32,
        /// Input channels.
        pub cin: u32,
        /// Input height.
        pub h: u32,
        /// Input width.
        pub w: u32,
        /// Output channels.
        pub cout: u32,
        /// Output height.
        pub ho: u32,
        /// Output width.
        pub wo: u32,
        /// 1: ReLU after the bias.
        pub relu: u32,
    }
}

/// `conv2d.wgsl`'s 3×3 entry (override `STRIDE`, `LANES`).
pub const CONV3X3: Kernel<Conv2dParams, 4> = Kernel::new(
    shader!("conv2d.wgsl", super::PRELUDE),
    "conv3x3",
    ["x", "wt", "bias", "y"],
);

/// `conv2d.wgsl`'s 1×1 entry (override `LANES`).
pub const CONV1X1: Kernel<Conv2dParams, 4> = Kernel::new(
    shader!("conv2d.wgsl", super::PRELUDE),
    "conv1x1",
    ["x", "wt", "bias", "y"],
);

/// `conv2d.wgsl`'s tiled entry, for hardware adapters (override `KSIZE`,
/// `STRIDE`, `QUADS`, `SLICES`).
pub const CONV_TILED: Kernel<Conv2dParams, 4> = Kernel::new(
    shader!("conv2d.wgsl", super::PRELUDE),
    "conv_tiled",
    ["x", "wt", "bias", "y"],
);

/// Shape of a convolution over a batch of NCHW images.
#[derive(Clone, Copy, Debug)]
pub struct Conv2dShape {
    /// Batch size.
    pub batch: usize,
    /// Input channels.
    pub cin: usize,
    /// Input height.
    pub h: usize,
    /// Input width.
    pub w: usize,
    /// Output channels.
    pub cout: usize,
    /// Kernel size: 3 (padding 1) or 1 (padding 0).
    pub ksize: usize,
    /// Stride: 1 or 2.
    pub stride: usize,
    /// Apply ReLU after the bias.
    pub relu: bool,
}

impl Conv2dShape {
    /// Output (height, width).
    pub fn out_hw(&self) -> (usize, usize) {
        let pad = self.ksize / 2;
        let o = |n: usize| (n + 2 * pad - self.ksize) / self.stride + 1;
        (o(self.h), o(self.w))
    }

    /// Floating-point operations of one application.
    pub fn flops(&self) -> f64 {
        let (ho, wo) = self.out_hw();
        2.0 * (self.batch * self.cout * ho * wo * self.cin * self.ksize * self.ksize) as f64
    }
}

/// How the tiled variant splits one convolution: a workgroup owns
/// `4 · rows` output pixels (of the flattened batch) × `quads` quads of
/// output channels, and its lanes sum over `slices` parts of the reduction
/// (split-K), added in a fixed tree at the end.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TiledPlan {
    /// Quads of output channels per workgroup: 4, 8 or 16.
    pub quads: usize,
    /// Slices of the sum over input channels and taps: 1, 2, 4, 8 or 16.
    pub slices: usize,
    /// Workgroups along the output channels.
    pub channel_tiles: usize,
    /// Workgroups along the output pixels.
    pub pixel_tiles: usize,
}

impl TiledPlan {
    /// The plan for shape `s`. Candidates, from the widest channel tile and
    /// no split down to 4 quads and 16 slices, trade channel width for
    /// slices of the sum: more slices mean smaller pixel tiles, so a layer
    /// with few pixels (the 4 × 4, 1,024-channel fuser layers of batch 1)
    /// still spreads over many workgroups. The first candidate with
    /// 128 workgroups is taken, else the one with the
    /// most; a slice always has at least one chunk of the sum to do.
    pub fn for_shape(s: &Conv2dShape) -> Self {
        let cq = cout4(s) / 4;
        let (ho, wo) = s.out_hw();
        let pixels = s.batch * ho * wo;
        let k = s.cin * s.ksize * s.ksize;
        let widest = cq.next_power_of_two().clamp(4, 16);
        let candidates = [1, 2, 4, 8, 16].into_iter().filter_map(|slices| {
            let quads = widest.min(TILED_MAX_QUADS_SLICES / slices);
            (quads >= 4 && (slices == 1 || 4 * slices <= k)).then(|| {
                let rows = TILED_LANES / (quads * slices);
                TiledPlan {
                    quads,
                    slices,
                    channel_tiles: cq.div_ceil(quads),
                    pixel_tiles: pixels.div_ceil(4 * rows).max(1),
                }
            })
        });
        let mut best: Option<TiledPlan> = None;
        for c in candidates {
            if c.groups() >= TILED_TARGET_GROUPS {
                return c;
            }
            if best.is_none_or(|b| c.groups() > b.groups()) {
                best = Some(c);
            }
        }
        best.expect("one slice is always a candidate")
    }

    /// Workgroups of the dispatch.
    pub fn groups(&self) -> usize {
        self.channel_tiles * self.pixel_tiles
    }
}

/// Output channels rounded up to the kernel's vec4 granularity.
fn cout4(s: &Conv2dShape) -> usize {
    s.cout.next_multiple_of(4)
}

/// Repacks PyTorch-layout weights [cout, cin, k, k] into the kernel's
/// [cin, k, k, cout4] layout, zero-padded to a multiple of 4 output channels
/// (done once, when weights are loaded).
pub fn pack_weights(s: &Conv2dShape, w: &[f32]) -> Vec<f32> {
    let taps = s.cin * s.ksize * s.ksize;
    let c4 = cout4(s);
    let mut packed = vec![0.0; taps * c4];
    for co in 0..s.cout {
        for t in 0..taps {
            packed[t * c4 + co] = w[co * taps + t];
        }
    }
    packed
}

/// Appends the convolution `y = conv(x, w) + bias` (then ReLU if asked).
/// `w` is packed by [`pack_weights`], `bias` is `[cout]`, `x` `[batch, cin, h, w]`,
/// `y` `[batch, cout, ho, wo]`.
pub fn conv2d(
    b: &mut ProgramBuilder,
    s: &Conv2dShape,
    x: TensorId,
    w: TensorId,
    bias: TensorId,
    y: TensorId,
) -> Result<(), GpuError> {
    if !matches!((s.ksize, s.stride), (3, 1) | (3, 2) | (1, 1)) {
        return Err(GpuError::Shape {
            tensor: b.label(w).to_string(),
            message: format!("unsupported conv {0}×{0} stride {1}", s.ksize, s.stride),
        });
    }
    let (ho, wo) = s.out_hw();
    check_len(b, x, s.batch * s.cin * s.h * s.w, "conv input")?;
    check_len(
        b,
        w,
        cout4(s) * s.cin * s.ksize * s.ksize,
        "conv weight (packed)",
    )?;
    check_len(b, bias, s.cout, "conv bias")?;
    check_len(b, y, s.batch * s.cout * ho * wo, "conv output")?;
    let p = Conv2dParams {
        batch: s.batch as u32,
        cin: s.cin as u32,
        h: s.h as u32,
        w: s.w as u32,
        cout: s.cout as u32,
        ho: ho as u32,
        wo: wo as u32,
        relu: s.relu as u32,
    };
    let bind = [x, w, bias, y];
    if b.gpu().kernel_variant == KernelVariant::Tiled {
        let plan = TiledPlan::for_shape(s);
        let constants = [
            ("KSIZE", s.ksize as f64),
            ("STRIDE", s.stride as f64),
            ("QUADS", plan.quads as f64),
            ("SLICES", plan.slices as f64),
        ];
        let grid = [plan.channel_tiles as u32, plan.pixel_tiles as u32, 1];
        return CONV_TILED.step(b, "conv2d", &constants, &p, bind, Dispatch::Direct(grid));
    }
    let lanes = (cout4(s) / 4).next_power_of_two().clamp(8, MAX_LANES);
    let (kernel, constants) = match s.ksize {
        3 => (
            &CONV3X3,
            vec![("STRIDE", s.stride as f64), ("LANES", lanes as f64)],
        ),
        _ => (&CONV1X1, vec![("LANES", lanes as f64)]),
    };
    let grid = [
        groups(s.cout, 4 * lanes),
        (ho * wo.div_ceil(TILE_X)) as u32,
        s.batch as u32,
    ];
    kernel.step(b, "conv2d", &constants, &p, bind, Dispatch::Direct(grid))
}

/// CPU reference of [`conv2d`], in f64, with `w` in PyTorch layout [cout, cin, k, k].
pub fn conv2d_ref(s: &Conv2dShape, x: &[f32], w: &[f32], bias: &[f32]) -> Vec<f64> {
    let (ho, wo) = s.out_hw();
    let pad = (s.ksize / 2) as isize;
    let mut y = vec![0.0; s.batch * s.cout * ho * wo];
    for n in 0..s.batch {
        for co in 0..s.cout {
            for oy in 0..ho {
                for ox in 0..wo {
                    let mut acc = bias[co] as f64;
                    for ci in 0..s.cin {
                        for ky in 0..s.ksize {
                            for kx in 0..s.ksize {
                                let iy = (oy * s.stride + ky) as isize - pad;
                                let ix = (ox * s.stride + kx) as isize - pad;
                                if iy < 0 || ix < 0 || iy >= s.h as isize || ix >= s.w as isize {
                                    continue;
                                }
                                let xv =
                                    x[((n * s.cin + ci) * s.h + iy as usize) * s.w + ix as usize];
                                let wv = w[((co * s.cin + ci) * s.ksize + ky) * s.ksize + kx];
                                acc += xv as f64 * wv as f64;
                            }
                        }
                    }
                    y[((n * s.cout + co) * ho + oy) * wo + ox] =
                        if s.relu { acc.max(0.0) } else { acc };
                }
            }
        }
    }
    y
}
