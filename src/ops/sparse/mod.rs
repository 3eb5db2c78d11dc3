//! Sparse 3D tensors on the GPU: packed site keys, active sets and the
//! neighbour tables ("rulebooks") of submanifold and strided convolutions.
//!
//! A sparse tensor is an [`ActiveSet`] (its sites, sorted by key) plus a
//! feature matrix `[cap, C]` row-major whose row `i` belongs to site `i`.
//! Site keys are `((b·D + z)·H + y)·W + x` (u32), so the sorted order is the
//! lexicographic (batch, z, y, x) order of spconv's voxel list.
//!
//! The set is a direct-address table over the key space (one occupancy bit
//! per key plus a per-word prefix count, a perfect hash; see
//! `shaders/sparse_set.wgsl`). Inserting is `atomicOr`, so duplicates
//! collapse and the result does not depend on the order of the inserts;
//! the site list and every index derived from it are bitwise identical from
//! run to run. Counts stay on the GPU and size the later dispatches.

mod reference;

pub use reference::{
    SparseRef, active_set_ref, strided_set_ref, strided_table_ref, subm_table_ref,
};

use super::variant::KernelVariant;
use super::{Kernel, check_len, groups, indirect::dispatch_args};
use crate::gpu::{Dispatch, GpuError, ProgramBuilder, TensorId};
use crate::shader;

/// Marker of "no site" in neighbour tables and key lists, and of "no item"
/// / "no voxel" in the crop's and voxelizer's per-slot tensors (`NONE` of
/// the WGSL prelude).
pub const NONE: u32 = u32::MAX;
/// Number of kernel offsets of a 3×3×3 convolution.
pub const TAPS: usize = 27;
/// Output sites per workgroup of the lavapipe sparse convolution
/// (`CONV_TILE` of the WGSL prelude).
pub const CONV_TILE: usize = 8;
/// Output sites per workgroup of the tiled sparse convolution
/// (`TILED_SITES` of the WGSL prelude).
pub const TILED_SITES: usize = 64;
/// Invocations per workgroup of the tiled sparse convolution
/// (`TILED_LANES` of the WGSL prelude).
pub const TILED_LANES: usize = 128;
/// Most quads of output channels of one channel tile of the tiled sparse
/// convolution (`TILED_QUADS` of the WGSL prelude).
pub const TILED_QUADS: usize = 32;
/// Invocations per workgroup of the per-site kernels (`SITE_GROUP` of the
/// WGSL prelude).
pub const SITE_GROUP: usize = 64;
/// Bitmap words scanned by one invocation (`CHUNK` of the WGSL prelude).
pub(crate) const CHUNK: usize = 64;
/// Largest workgroup count of one dispatch dimension (WebGPU's default limit).
pub const MAX_GROUPS: usize = 65_535;

wgsl_struct! {
    /// Parameters of the set kernels of `sparse_set.wgsl`: the key space and
    /// the set's capacity.
    pub struct GridParams as "Grid" {
        /// Batch items.
        pub batch: u32,
        /// Depth D.
        pub d: u32,
        /// Height H.
        pub h: u32,
        /// Width W.
        pub w: u32,
        /// Bitmap words.
        pub words: u32,
        /// Capacity.
        pub cap: u32,
        /// Scan chunks of the bitmap.
        pub chunks: u32,
    }
}

wgsl_struct! {
    /// Parameters of the table and proposal kernels of `sparse_set.wgsl`:
    /// input grid, output grid, stride.
    pub struct TablesParams as "Tables" {
        /// Input depth.
        pub in_d: u32,
        /// Input height.
        pub in_h: u32,
        /// Input width.
        pub in_w: u32,
        /// Input capacity.
        pub in_cap: u32,
        /// Output depth.
        pub out_d: u32,
        /// Output height.
        pub out_h: u32,
        /// Output width.
        pub out_w: u32,
        /// Output capacity.
        pub out_cap: u32,
        /// 1: submanifold, 2: strided k3 s2 p1.
        pub stride: u32,
    }
}

/// Empties a set's bitmap.
pub const CLEAR: Kernel<GridParams, 1> = Kernel::new(
    shader!("sparse_set.wgsl", super::PRELUDE),
    "clear",
    ["clear_bits"],
);

/// Per-chunk prefix counts of the bitmap.
pub const SCAN_CHUNKS: Kernel<GridParams, 3> = Kernel::new(
    shader!("sparse_set.wgsl", super::PRELUDE),
    "scan_chunks",
    ["sc_bits", "sc_prefix", "sc_chunks"],
);

/// Exclusive scan of the chunk totals, the count and the overflow flag.
pub const SCAN_TOTALS: Kernel<GridParams, 2> = Kernel::new(
    shader!("sparse_set.wgsl", super::PRELUDE),
    "scan_totals",
    ["st_chunks", "st_count"],
);

/// The sorted key list.
pub const EMIT: Kernel<GridParams, 4> = Kernel::new(
    shader!("sparse_set.wgsl", super::PRELUDE),
    "emit",
    ["em_bits", "em_prefix", "em_chunks", "em_keys"],
);

/// A neighbour table.
pub const TABLE: Kernel<TablesParams, 5> = Kernel::new(
    shader!("sparse_set.wgsl", super::PRELUDE),
    "table",
    [
        "tb_bits",
        "tb_prefix",
        "tb_out_keys",
        "tb_out_count",
        "tb_nbr",
    ],
);

/// The output sites a strided conv's inputs propose.
pub const PROPOSE: Kernel<TablesParams, 3> = Kernel::new(
    shader!("sparse_set.wgsl", super::PRELUDE),
    "propose",
    ["pr_keys", "pr_count", "pr_bits"],
);

/// Spatial shape [D, H, W] = [z, y, x] of one stage, for `batch` items.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SparseGrid {
    /// Batch items (targets × 2 frames); part of the key.
    pub batch: usize,
    /// Depth (z).
    pub d: usize,
    /// Height (y).
    pub h: usize,
    /// Width (x).
    pub w: usize,
}

impl SparseGrid {
    /// Number of keys, `batch·D·H·W`.
    pub fn keys(&self) -> usize {
        self.batch * self.d * self.h * self.w
    }

    /// Packs (b, z, y, x) into the site key `((b·D + z)·H + y)·W + x`.
    pub fn key(&self, b: usize, z: usize, y: usize, x: usize) -> u32 {
        (((b * self.d + z) * self.h + y) * self.w + x) as u32
    }

    /// Unpacks a key into (b, z, y, x).
    pub fn coords(&self, key: u32) -> [usize; 4] {
        let k = key as usize;
        let x = k % self.w;
        let y = (k / self.w) % self.h;
        let z = (k / (self.w * self.h)) % self.d;
        [k / (self.w * self.h * self.d), z, y, x]
    }

    /// Output grid of a k3 s2 p1 convolution: ⌊(n + 2 − 3)/2⌋ + 1 per axis.
    pub fn strided(&self) -> SparseGrid {
        let o = |n: usize| (n - 1) / 2 + 1;
        SparseGrid {
            batch: self.batch,
            d: o(self.d),
            h: o(self.h),
            w: o(self.w),
        }
    }

    /// Words of the occupancy bitmap.
    pub fn words(&self) -> usize {
        self.keys().div_ceil(32)
    }

    fn check(&self, what: &str) -> Result<(), GpuError> {
        let ok = self.batch > 0 && self.d > 0 && self.h > 0 && self.w > 0;
        let fits = (self.keys() as u64) < u32::MAX as u64;
        if !ok || !fits || self.words() > MAX_GROUPS * SITE_GROUP {
            return Err(GpuError::Shape {
                tensor: what.to_string(),
                message: format!("grid {self:?} is empty or its keys do not fit a u32"),
            });
        }
        Ok(())
    }
}

/// The GPU tensors of one active set (all u32).
#[derive(Clone, Copy, Debug)]
pub struct ActiveSet {
    /// Its grid.
    pub grid: SparseGrid,
    /// Most sites it holds; sites past it are dropped and flagged.
    pub cap: usize,
    /// Occupancy bitmap, one bit per key `[grid.words()]`.
    pub bits: TensorId,
    /// Set bits in the words before each word `[grid.words()]` (after the scan).
    pub prefix: TensorId,
    /// Per-chunk totals, then their exclusive prefix (scratch).
    pub chunks: TensorId,
    /// Site keys sorted ascending `[cap]`; the first `count[0]` are valid.
    pub keys: TensorId,
    /// `[kept = min(total, cap), total, overflow (0/1), 0]`.
    pub count: TensorId,
    /// Indirect arguments: one invocation per site, [`SITE_GROUP`] per workgroup.
    pub site_args: TensorId,
    /// Indirect arguments: [`conv_tile`] sites per workgroup, capped at one dispatch.
    pub tile_args: TensorId,
}

impl ActiveSet {
    /// Declares the tensors of a set of at most `cap` sites on `grid` (no steps).
    pub fn declare(
        b: &mut ProgramBuilder,
        name: &str,
        grid: SparseGrid,
        cap: usize,
    ) -> Result<Self, GpuError> {
        grid.check(name)?;
        if cap == 0 || cap.div_ceil(SITE_GROUP) > MAX_GROUPS {
            return Err(GpuError::Shape {
                tensor: name.to_string(),
                message: format!("site capacity {cap} is 0 or exceeds one dispatch"),
            });
        }
        let words = grid.words();
        Ok(Self {
            grid,
            cap,
            bits: b.tensor(format!("{name}.bits"), words),
            prefix: b.tensor(format!("{name}.prefix"), words),
            chunks: b.tensor(format!("{name}.chunks"), words.div_ceil(CHUNK)),
            keys: b.tensor(format!("{name}.keys"), cap),
            count: b.tensor(format!("{name}.count"), 4),
            site_args: b.tensor(format!("{name}.site_args"), 3),
            tile_args: b.tensor(format!("{name}.tile_args"), 3),
        })
    }

    /// Dispatch with one invocation per active site ([`SITE_GROUP`] per group).
    pub fn per_site(&self) -> Dispatch {
        Dispatch::Indirect {
            args: self.site_args,
            offset: 0,
        }
    }

    /// Dispatch with one workgroup per [`conv_tile`] active sites (of the
    /// device's kernel variant), at most 65,535 workgroups (kernels stride
    /// over the remaining tiles).
    pub fn per_tile(&self) -> Dispatch {
        Dispatch::Indirect {
            args: self.tile_args,
            offset: 0,
        }
    }

    fn grid_params(&self) -> GridParams {
        let g = &self.grid;
        let words = g.words();
        GridParams {
            batch: g.batch as u32,
            d: g.d as u32,
            h: g.h as u32,
            w: g.w as u32,
            words: words as u32,
            cap: self.cap as u32,
            chunks: words.div_ceil(CHUNK) as u32,
        }
    }

    /// Appends the step that empties the set (run before marking sites).
    pub fn clear(&self, b: &mut ProgramBuilder) -> Result<(), GpuError> {
        let grid = Dispatch::Direct([groups(self.grid.words(), SITE_GROUP), 1, 1]);
        let p = self.grid_params();
        CLEAR.step(b, "set_clear", &[], &p, [self.bits], grid)
    }

    /// Appends the steps that turn the marked bitmap into the sorted site
    /// list, the count, the overflow flag and the indirect arguments.
    pub fn finish(&self, b: &mut ProgramBuilder) -> Result<(), GpuError> {
        let u = self.grid_params();
        let words = self.grid.words();
        let chunks = words.div_ceil(CHUNK);
        let grid = Dispatch::Direct([groups(chunks, SITE_GROUP), 1, 1]);
        let scan = [self.bits, self.prefix, self.chunks];
        SCAN_CHUNKS.step(b, "set_scan", &[], &u, scan, grid)?;
        let one = Dispatch::Direct([1, 1, 1]);
        SCAN_TOTALS.step(b, "set_scan", &[], &u, [self.chunks, self.count], one)?;
        let grid = Dispatch::Direct([groups(words, SITE_GROUP), 1, 1]);
        let emit = [self.bits, self.prefix, self.chunks, self.keys];
        EMIT.step(b, "set_emit", &[], &u, emit, grid)?;
        // Per-tile kernels take their tiles in strides past one dispatch's
        // workgroups (`sparse_conv.wgsl`); per-site ones fit by `declare`.
        let cap_groups = |per: usize| self.cap.div_ceil(per).min(MAX_GROUPS);
        dispatch_args(
            b,
            self.count,
            self.site_args,
            SITE_GROUP,
            cap_groups(SITE_GROUP),
        )?;
        let tile = conv_tile(b.gpu().kernel_variant);
        dispatch_args(b, self.count, self.tile_args, tile, cap_groups(tile))?;
        Ok(())
    }
}

/// Output sites per workgroup of the sparse conv of `variant`: what
/// [`ActiveSet::per_tile`] dispatches.
pub fn conv_tile(variant: KernelVariant) -> usize {
    match variant {
        KernelVariant::Lavapipe => CONV_TILE,
        KernelVariant::Tiled => TILED_SITES,
    }
}

/// Parameters of the table and proposal kernels: input grid, output grid, stride.
fn tables_params(input: &ActiveSet, output: &ActiveSet, stride: u32) -> TablesParams {
    let (i, o) = (&input.grid, &output.grid);
    TablesParams {
        in_d: i.d as u32,
        in_h: i.h as u32,
        in_w: i.w as u32,
        in_cap: input.cap as u32,
        out_d: o.d as u32,
        out_h: o.h as u32,
        out_w: o.w as u32,
        out_cap: output.cap as u32,
        stride,
    }
}

/// Appends the build of a neighbour table `nbr [27, out.cap]` (u32):
/// `nbr[k·cap + o]` is the index in `input` of the site at offset
/// k = (a·3 + b)·3 + c (over z, y, x) of output site `o`, or [`NONE`].
/// `stride` 1 is submanifold (input site o + k − 1, same grid), 2 is
/// k3 s2 p1 (input site 2o + k − 1 on the finer grid).
fn neighbour_table(
    b: &mut ProgramBuilder,
    input: &ActiveSet,
    output: &ActiveSet,
    stride: u32,
    nbr: TensorId,
) -> Result<(), GpuError> {
    check_len(b, nbr, TAPS * output.cap, "neighbour table")?;
    let u = tables_params(input, output, stride);
    let bind = [input.bits, input.prefix, output.keys, output.count, nbr];
    TABLE.step(b, "rulebook", &[], &u, bind, output.per_site())
}

/// Declares and builds the submanifold neighbour table of `set` (output set
/// = input set). Build it once per stage and pass it to every submanifold
/// conv of the stage, as spconv reuses one rulebook per `indice_key`.
pub fn subm_table(
    b: &mut ProgramBuilder,
    name: &str,
    set: &ActiveSet,
) -> Result<TensorId, GpuError> {
    let nbr = b.tensor(format!("{name}.nbr"), TAPS * set.cap);
    neighbour_table(b, set, set, 1, nbr)?;
    Ok(nbr)
}

/// Declares the output set of a k3 s2 p1 `SparseConv3d` on `input` (capacity
/// `cap`), creates it on the GPU by the spconv rule (an output is active iff
/// an active input lies in its 3×3×3 receptive field; each input proposes up
/// to 8 outputs), and builds its neighbour table against `input`.
/// Returns the new set and the table `[27, cap]`.
pub fn strided_set(
    b: &mut ProgramBuilder,
    name: &str,
    input: &ActiveSet,
    cap: usize,
) -> Result<(ActiveSet, TensorId), GpuError> {
    let out = ActiveSet::declare(b, name, input.grid.strided(), cap)?;
    out.clear(b)?;
    let u = tables_params(input, &out, 2);
    let bind = [input.keys, input.count, out.bits];
    PROPOSE.step(b, "set_propose", &[], &u, bind, input.per_site())?;
    out.finish(b)?;
    let nbr = b.tensor(format!("{name}.nbr"), TAPS * cap);
    neighbour_table(b, input, &out, 2, nbr)?;
    Ok((out, nbr))
}
