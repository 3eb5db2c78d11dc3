//! Sparse 3×3×3 convolution (spconv `SubMConv3d` and `SparseConv3d` k3 s2 p1)
//! as an output-stationary gather-GEMM over a neighbour table, with the
//! folded-BN bias, the residual add and ReLU fused in the epilogue; and the
//! scatter of the last stage to dense BEV.
//!
//! The tables come from [`super::sparse`]: [`subm_table`](super::sparse::subm_table)
//! for submanifold convs (one per stage, shared by its layers) and
//! [`strided_set`](super::sparse::strided_set) for the strided ones. The conv
//! is dispatched indirectly from the output set's GPU-side count.
//!
//! The conv has two variants (`ops::variant`, docs/gpu-runtime.md §5.3),
//! recorded by the device's [`KernelVariant`]: [`SPARSE_CONV`] for lavapipe
//! and [`SPARSE_CONV_TILED`] for hardware adapters. Both sum every output
//! in the same order, so they agree to rounding.

use super::sparse::{ActiveSet, MAX_GROUPS, SparseGrid, SparseRef, TAPS, TILED_QUADS, TILED_SITES};
use super::variant::KernelVariant;
use super::{Kernel, Optional, check_len, groups};
use crate::gpu::{Dispatch, GpuError, ProgramBuilder, TensorId};
use crate::shader;
use std::collections::HashMap;

/// Most lanes (quads of output channels) of one conv workgroup.
const MAX_LANES: usize = 64;

wgsl_struct! {
    /// Parameters of `sparse_conv.wgsl`'s `conv` and `conv_tiled`.
    pub struct SparseConvParams as "Params" {
        /// Input channels.
        pub cin: u32,
        /// Output channels.
        pub cout: u32,
        /// Output set's capacity.
        pub out_cap: u32,
        /// 1: ReLU last.
        pub relu: u32,
        /// 1: add the residual `res`; 0: `res` is never read.
        pub residual: u32,
    }
}

/// `sparse_conv.wgsl`'s conv (override `LANES`, `WIDE`); the residual
/// `res` is optional, flagged by `residual`.
pub const SPARSE_CONV: Kernel<SparseConvParams, 7> = Kernel::new(
    shader!("sparse_conv.wgsl", super::PRELUDE),
    "conv",
    ["x", "wt", "bias", "nbr", "count", "y", "res"],
)
.with_optional(RESIDUAL);

/// The conv's optional residual `res`, flagged by `residual`.
const RESIDUAL: &[Optional] = &[Optional {
    tensor: "res",
    flag: "residual",
}];

/// `sparse_conv.wgsl`'s tiled conv for hardware adapters (override
/// `QUADS`), with the bindings and parameters of [`SPARSE_CONV`].
pub const SPARSE_CONV_TILED: Kernel<SparseConvParams, 7> = Kernel::new(
    shader!("sparse_conv.wgsl", super::PRELUDE),
    "conv_tiled",
    ["x", "wt", "bias", "nbr", "count", "y", "res"],
)
.with_optional(RESIDUAL);

wgsl_struct! {
    /// Parameters of the dense BEV scatter (`sparse_conv.wgsl`).
    pub struct BevParams as "Bev" {
        /// Batch items.
        pub batch: u32,
        /// Feature channels.
        pub c: u32,
        /// Depth D.
        pub d: u32,
        /// Height H.
        pub h: u32,
        /// Width W.
        pub w: u32,
        /// Elements of the dense BEV.
        pub total: u32,
    }
}

/// Gathers the dense BEV from the sites' features, zeros elsewhere.
pub const BEV_GATHER: Kernel<BevParams, 5> = Kernel::new(
    shader!("sparse_conv.wgsl", super::PRELUDE),
    "bev_gather",
    [
        "bev_feat",
        "bev_bits",
        "bev_prefix",
        "bev_count",
        "bev_dense",
    ],
);

/// Channels and epilogue of one sparse convolution.
#[derive(Clone, Copy, Debug)]
pub struct SparseConvShape {
    /// Input channels.
    pub cin: usize,
    /// Output channels.
    pub cout: usize,
    /// Apply ReLU last (after bias and residual).
    pub relu: bool,
}

impl SparseConvShape {
    /// Output channels rounded up to a multiple of 4 (the packed weights' row).
    pub fn padded_cout(&self) -> usize {
        self.cout.next_multiple_of(4)
    }

    /// Multiply-accumulates for `pairs` (input, output) neighbour pairs.
    pub fn macs(&self, pairs: usize) -> f64 {
        (pairs * self.cin * self.cout) as f64
    }
}

/// Repacks spconv KRSC weights `[cout, 3, 3, 3, cin]` (= `[cout, 27, cin]`)
/// into the kernel's `[27, cin, cout4]` layout, `cout4` = cout rounded up to
/// a multiple of 4 with zeros, so that each lane loads its 4 output channels'
/// weights as one `vec4` (done once, when the layer is recorded). Returns `None` when `krsc`
/// does not hold `cout·27·cin` values.
pub fn pack_weights(s: &SparseConvShape, krsc: &[f32]) -> Option<Vec<f32>> {
    if krsc.len() != s.cout * TAPS * s.cin {
        return None;
    }
    let cout4 = s.padded_cout();
    let mut packed = vec![0.0; TAPS * s.cin * cout4];
    for co in 0..s.cout {
        for k in 0..TAPS {
            for ci in 0..s.cin {
                packed[(k * s.cin + ci) * cout4 + co] = krsc[(co * TAPS + k) * s.cin + ci];
            }
        }
    }
    Some(packed)
}

/// Appends `y = relu?(conv(x) + bias (+ residual))` over the active sites of
/// `out`: `x` is `[input cap, cin]` (rows = the input set's sites), `nbr` the
/// table `[27, out.cap]` from `subm_table` or `strided_set`, `w` packed by
/// [`pack_weights`], `bias` `[cout]` (zeros for bias-free convs), `residual`
/// and `y` `[out.cap, cout]`. Rows past the GPU-side count are not written.
#[allow(clippy::too_many_arguments)]
pub fn sparse_conv(
    b: &mut ProgramBuilder,
    s: &SparseConvShape,
    input_cap: usize,
    out: &ActiveSet,
    nbr: TensorId,
    x: TensorId,
    w: TensorId,
    bias: TensorId,
    residual: Option<TensorId>,
    y: TensorId,
) -> Result<(), GpuError> {
    if s.cin == 0 || s.cout == 0 {
        return Err(GpuError::Shape {
            tensor: b.label(w).to_string(),
            message: format!("sparse conv with no channels: {s:?}"),
        });
    }
    check_len(b, x, input_cap * s.cin, "sparse conv input")?;
    check_len(b, w, TAPS * s.cin * s.padded_cout(), "sparse conv weight")?;
    check_len(b, bias, s.cout, "sparse conv bias")?;
    check_len(b, nbr, TAPS * out.cap, "neighbour table")?;
    check_len(b, y, out.cap * s.cout, "sparse conv output")?;
    if let Some(r) = residual {
        check_len(b, r, out.cap * s.cout, "sparse conv residual")?;
    }
    let p = SparseConvParams {
        cin: s.cin as u32,
        cout: s.cout as u32,
        out_cap: out.cap as u32,
        relu: s.relu as u32,
        residual: residual.is_some() as u32,
    };
    let res = residual.unwrap_or_else(|| b.absent());
    let bind = [x, w, bias, nbr, out.count, y, res];
    let quads = s.cout.div_ceil(4);
    match b.gpu().kernel_variant {
        KernelVariant::Lavapipe => {
            // Two quads per lane once that still leaves 8 lanes (a full lavapipe vector).
            let wide = quads >= 16;
            let lanes = quads.div_ceil(if wide { 2 } else { 1 }).min(MAX_LANES);
            let constants = [("LANES", lanes as f64), ("WIDE", f64::from(u8::from(wide)))];
            SPARSE_CONV.step(b, "sparse_conv", &constants, &p, bind, out.per_tile())
        }
        KernelVariant::Tiled => {
            // Channel tiles of a power of two quads, 2..=TILED_QUADS / slices.
            let slices = tiled_slices(out.cap);
            let tile = quads.next_power_of_two().clamp(2, TILED_QUADS / slices);
            let constants = [("QUADS", tile as f64), ("SLICES", slices as f64)];
            SPARSE_CONV_TILED.step(b, "sparse_conv", &constants, &p, bind, out.per_tile())
        }
    }
}

/// Output sets of fewer sites than this get the tiled conv's split-K over
/// the offsets ([`tiled_slices`]): at most 256 tiles, too few workgroups
/// of [`TILED_LANES`](super::sparse::TILED_LANES) lanes to fill a large GPU.
pub const TILED_SPLIT_BELOW: usize = 256 * TILED_SITES;

/// Slices of the tiled conv's sum over the 27 offsets for an output set
/// of capacity `cap`: 2 (twice the lanes per workgroup, each half summing
/// every other offset of the tile) below [`TILED_SPLIT_BELOW`], else 1.
/// It follows the capacity, fixed when the program is recorded, so a
/// program sums in one order run after run.
pub fn tiled_slices(cap: usize) -> usize {
    if cap < TILED_SPLIT_BELOW { 2 } else { 1 }
}

/// How the output sites of a reference conv relate to its input sites.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ConvKind {
    /// `SubMConv3d`: same sites, input p + k − 1.
    Submanifold,
    /// `SparseConv3d` k3 s2 p1: output sites given, input 2o + k − 1.
    Strided,
}

/// CPU reference (f64) of a sparse conv with KRSC weights `[cout, 27, cin]`,
/// computed from coordinates (no neighbour table): for every site o of
/// `out_keys` (on `input.grid` for submanifold, `input.grid.strided()` for
/// strided), Σ over active inputs i = s·o + k − 1 of `W[:, k, :]·x[i]`, plus
/// bias, plus `residual` at o, then ReLU if asked.
pub fn sparse_conv_ref(
    s: &SparseConvShape,
    kind: ConvKind,
    input: &SparseRef,
    out_keys: &[u32],
    krsc: &[f32],
    bias: &[f32],
    residual: Option<&SparseRef>,
) -> SparseRef {
    let (grid, stride) = match kind {
        ConvKind::Submanifold => (input.grid, 1),
        ConvKind::Strided => (input.grid.strided(), 2),
    };
    let ig = &input.grid;
    let by_coord: HashMap<[usize; 4], &Vec<f64>> = input
        .sites
        .iter()
        .map(|(&k, v)| (ig.coords(k), v))
        .collect();
    let mut sites = std::collections::BTreeMap::new();
    for &key in out_keys {
        let [bt, z, y, x] = grid.coords(key);
        let mut acc: Vec<f64> = bias.iter().map(|&v| v as f64).collect();
        for k in 0..TAPS {
            let off = [k / 9, (k / 3) % 3, k % 3];
            let i = [z, y, x]
                .iter()
                .zip(off)
                .map(|(&o, d)| (o * stride + d) as isize - 1)
                .collect::<Vec<_>>();
            if i.iter().any(|&v| v < 0) {
                continue;
            }
            let c = [bt, i[0] as usize, i[1] as usize, i[2] as usize];
            let Some(xv) = by_coord.get(&c) else { continue };
            for (co, a) in acc.iter_mut().enumerate() {
                let wrow = &krsc[(co * TAPS + k) * s.cin..][..s.cin];
                *a += wrow
                    .iter()
                    .zip(xv.iter())
                    .map(|(&w, &v)| w as f64 * v)
                    .sum::<f64>();
            }
        }
        if let Some(r) = residual.and_then(|r| r.sites.get(&key)) {
            acc.iter_mut().zip(r).for_each(|(a, v)| *a += v);
        }
        if s.relu {
            acc.iter_mut().for_each(|a| *a = a.max(0.0));
        }
        sites.insert(key, acc);
    }
    SparseRef {
        grid,
        channels: s.cout,
        sites,
    }
}

/// Appends the dense BEV of `feat` (`[set.cap, channels]`, one dispatch
/// that gathers every element through the set's bitmap and prefix counts)
/// into `dense` of shape (batch, channels·D, H, W): element
/// `((b·C + c)·D + d)·H·W + y·W + x`, i.e. BEV channel `c·D + d` (spconv's
/// `.dense()` followed by `.view(N, C·D, H, W)`). Inactive cells are zero.
pub fn to_dense_bev(
    b: &mut ProgramBuilder,
    set: &ActiveSet,
    channels: usize,
    feat: TensorId,
    dense: TensorId,
) -> Result<(), GpuError> {
    let g = &set.grid;
    let total = g.keys() * channels;
    check_len(b, feat, set.cap * channels, "BEV input features")?;
    check_len(b, dense, total, "dense BEV")?;
    if u32::try_from(total).is_err() {
        return Err(GpuError::Shape {
            tensor: b.label(dense).to_string(),
            message: format!("{total} BEV elements do not fit a u32 index"),
        });
    }
    let p = BevParams {
        batch: g.batch as u32,
        c: channels as u32,
        d: g.d as u32,
        h: g.h as u32,
        w: g.w as u32,
        total: total as u32,
    };
    // At most one dispatch of workgroups; `bev_gather` strides over the rest.
    let grid = Dispatch::Direct([groups(total, 64).min(MAX_GROUPS as u32), 1, 1]);
    let bind = [feat, set.bits, set.prefix, set.count, dense];
    BEV_GATHER.step(b, "to_bev", &[], &p, bind, grid)
}

/// CPU reference of [`to_dense_bev`]: (batch, C·D, H, W) with zeros off the sites.
pub fn to_dense_bev_ref(t: &SparseRef) -> Vec<f64> {
    let g: &SparseGrid = &t.grid;
    let mut dense = vec![0.0; g.keys() * t.channels];
    for (&key, v) in &t.sites {
        let [b, z, y, x] = g.coords(key);
        for (c, &f) in v.iter().enumerate() {
            dense[(((b * t.channels + c) * g.d + z) * g.h + y) * g.w + x] = f;
        }
    }
    dense
}
