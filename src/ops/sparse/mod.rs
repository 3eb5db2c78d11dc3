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

use super::{check_len, groups, indirect::dispatch_args, params};
use crate::gpu::{Dispatch, GpuError, ProgramBuilder, TensorId};
use crate::shader;

/// Marker of "no site" in neighbour tables and key lists.
pub const NONE: u32 = u32::MAX;
/// Number of kernel offsets of a 3×3×3 convolution.
pub const TAPS: usize = 27;
/// Output sites per workgroup of the sparse convolution (see `sparse_conv.wgsl`).
pub const CONV_TILE: usize = 8;
/// Invocations per workgroup of the per-site kernels.
pub const SITE_GROUP: usize = 64;
/// Bitmap words scanned by one invocation (CHUNK in `sparse_set.wgsl`).
const CHUNK: usize = 64;
/// Largest workgroup count of one dispatch dimension (WebGPU's default limit).
pub const MAX_GROUPS: usize = 65_535;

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
    /// Indirect arguments: [`CONV_TILE`] sites per workgroup, capped at one dispatch.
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

    /// Dispatch with one workgroup per [`CONV_TILE`] active sites, at most
    /// 65,535 workgroups (kernels stride over the remaining tiles).
    pub fn per_tile(&self) -> Dispatch {
        Dispatch::Indirect {
            args: self.tile_args,
            offset: 0,
        }
    }

    fn grid_params(&self) -> Vec<u8> {
        let g = &self.grid;
        let words = g.words();
        params(&[
            g.batch as u32,
            g.d as u32,
            g.h as u32,
            g.w as u32,
            words as u32,
            self.cap as u32,
            words.div_ceil(CHUNK) as u32,
            0,
        ])
    }

    /// Appends the step that empties the set (run before marking sites).
    pub fn clear(&self, b: &mut ProgramBuilder) -> Result<(), GpuError> {
        let k = b.gpu().kernel(&shader!("sparse_set.wgsl"), "clear", &[])?;
        let grid = [groups(self.grid.words(), SITE_GROUP), 1, 1];
        b.step(
            "set_clear",
            k,
            &self.grid_params(),
            &[self.bits],
            Dispatch::Direct(grid),
        );
        Ok(())
    }

    /// Appends the steps that turn the marked bitmap into the sorted site
    /// list, the count, the overflow flag and the indirect arguments.
    pub fn finish(&self, b: &mut ProgramBuilder) -> Result<(), GpuError> {
        let sh = shader!("sparse_set.wgsl");
        let u = self.grid_params();
        let words = self.grid.words();
        let k = b.gpu().kernel(&sh, "scan_chunks", &[])?;
        let chunks = words.div_ceil(CHUNK);
        let grid = [groups(chunks, SITE_GROUP), 1, 1];
        let scan = [self.bits, self.prefix, self.chunks];
        b.step("set_scan", k, &u, &scan, Dispatch::Direct(grid));
        let k = b.gpu().kernel(&sh, "scan_totals", &[])?;
        b.step(
            "set_scan",
            k,
            &u,
            &[self.chunks, self.count],
            Dispatch::Direct([1, 1, 1]),
        );
        let k = b.gpu().kernel(&sh, "emit", &[])?;
        let grid = [groups(words, SITE_GROUP), 1, 1];
        let emit = [self.bits, self.prefix, self.chunks, self.keys];
        b.step("set_emit", k, &u, &emit, Dispatch::Direct(grid));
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
        dispatch_args(
            b,
            self.count,
            self.tile_args,
            CONV_TILE,
            cap_groups(CONV_TILE),
        )?;
        Ok(())
    }
}

/// Parameters of the table and proposal kernels: input grid, output grid, stride.
fn tables_params(input: &ActiveSet, output: &ActiveSet, stride: u32) -> Vec<u8> {
    let (i, o) = (&input.grid, &output.grid);
    params(&[
        i.d as u32,
        i.h as u32,
        i.w as u32,
        input.cap as u32,
        o.d as u32,
        o.h as u32,
        o.w as u32,
        output.cap as u32,
        stride,
        0,
        0,
        0,
    ])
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
    let k = b.gpu().kernel(&shader!("sparse_set.wgsl"), "table", &[])?;
    let u = tables_params(input, output, stride);
    let bind = [input.bits, input.prefix, output.keys, output.count, nbr];
    b.step("rulebook", k, &u, &bind, output.per_site());
    Ok(())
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
    let k = b
        .gpu()
        .kernel(&shader!("sparse_set.wgsl"), "propose", &[])?;
    let u = tables_params(input, &out, 2);
    let bind = [input.keys, input.count, out.bits];
    b.step("set_propose", k, &u, &bind, input.per_site());
    out.finish(b)?;
    let nbr = b.tensor(format!("{name}.nbr"), TAPS * cap);
    neighbour_table(b, input, &out, 2, nbr)?;
    Ok((out, nbr))
}
