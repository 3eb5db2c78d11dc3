//! The sweep gather (`voxelize.wgsl`, the crop family): shared sweeps cut
//! for every batch item on the GPU. In the robot case every target crops
//! the same sweep, so the sweeps are uploaded once per frame and each
//! batch item (a target's previous or current frame) takes, from its source rows of the sweeps buffer, those
//! within R of its box centre in x and y, the disc of the host's cut
//! ([`near_box`](crate::model::stage1::program::near_box)), in source
//! order, packed item after item into the crop's cloud buffer
//! ([`crop`](super::voxelize::crop)'s input); the items' `first` and
//! `count` are written on the GPU too. Three steps, none a loop of one
//! thread over the sweep:
//!
//! 1. `sweep_count`: one workgroup per (block of [`BLOCK`] source rows,
//!    item) counts its kept rows;
//! 2. `sweep_scan`: one workgroup per item scans its block counts
//!    (exclusive prefix sums, a workgroup scan per chunk of blocks);
//! 3. `sweep_scatter`: one workgroup per (block, item) writes its kept
//!    rows at the item's first row plus the block's prefix plus the row's
//!    prefix within the block (a workgroup scan).
//!
//! An item that keeps nothing gets the host's empty-crop row, 1 km above
//! its box. When the items need more rows than the cloud holds, nothing is
//! packed and the overflow flag is set: the caller then cuts on the host,
//! where the point budget subsamples.

use super::sparse::MAX_GROUPS;
use super::voxelize::CropItem;
use super::{Kernel, check_len};
use crate::gpu::{Dispatch, GpuError, ProgramBuilder, TensorId};
use crate::shader;

/// Source rows per block: the workgroup size of the three steps
/// (`SWEEP_BLOCK` of the WGSL prelude).
pub const BLOCK: usize = 256;

/// Most rows of one source: one block per workgroup along x, at most
/// [`MAX_GROUPS`] of them (the indirect arguments are the host's, never
/// validated on the GPU).
pub const MAX_SOURCE_ROWS: usize = MAX_GROUPS * BLOCK;

wgsl_struct! {
    /// Parameters of the sweep-gather kernels of `voxelize.wgsl`.
    pub struct SweepParams as "Sweep" {
        /// Items (2 per target: previous, current frame).
        pub items: u32,
        /// Rows of the cloud buffer.
        pub points: u32,
        /// Blocks per item the scan buffer holds.
        pub blocks_cap: u32,
        /// R² of the disc, m².
        pub r2: f32,
    }
}

wgsl_struct! {
    /// One item's source: rows `first .. first + count` of the sweeps buffer.
    pub struct Source as "Source" {
        /// First row.
        pub first: u32,
        /// Rows.
        pub count: u32,
    }
}

/// Counts each block's kept rows.
pub const SWEEP_COUNT: Kernel<SweepParams, 4> = Kernel::new(
    shader!("voxelize.wgsl", super::PRELUDE),
    "sweep_count",
    ["sw_sweeps", "sw_sources", "sw_items", "sw_blocks"],
);

/// Scans each item's block counts.
pub const SWEEP_SCAN: Kernel<SweepParams, 3> = Kernel::new(
    shader!("voxelize.wgsl", super::PRELUDE),
    "sweep_scan",
    ["sn_args", "sn_blocks", "sn_totals"],
);

/// Packs the kept rows and writes the items' rows.
pub const SWEEP_SCATTER: Kernel<SweepParams, 7> = Kernel::new(
    shader!("voxelize.wgsl", super::PRELUDE),
    "sweep_scatter",
    [
        "sw_sweeps",
        "sw_sources",
        "ss_items",
        "ss_offsets",
        "ss_totals",
        "ss_cloud",
        "ss_flag",
    ],
);

/// Sizes of a sweep gather.
#[derive(Clone, Copy, Debug)]
pub struct SweepShape {
    /// Items.
    pub items: usize,
    /// Rows of the sweeps buffer.
    pub sweep_rows: usize,
    /// Rows of the cloud buffer the items are packed into.
    pub cloud_points: usize,
    /// R, the disc's radius, m.
    pub radius: f64,
}

impl SweepShape {
    /// Blocks of [`BLOCK`] rows in a source of `rows` rows (at least 1).
    pub fn blocks(rows: usize) -> usize {
        rows.div_ceil(BLOCK).max(1)
    }
}

/// The sweep gather's tensors: what the host writes each frame, and the flag it reads.
#[derive(Clone, Copy, Debug)]
pub struct SweepTensors {
    /// Input: the sweeps, `[sweep_rows, 4]`.
    pub sweeps: TensorId,
    /// Input: each item's [`Source`].
    pub sources: TensorId,
    /// Input: `[blocks of the longest source, items, 1]` (u32), the
    /// indirect arguments of the count and scatter steps ([`args`]).
    pub args: TensorId,
    /// Output: `[overflow (0 or 1), rows the items needed]` (u32).
    pub flag: TensorId,
}

/// The indirect arguments for a frame whose longest source has `rows`
/// rows, over `items` items.
pub fn args(rows: usize, items: usize) -> [u32; 3] {
    [SweepShape::blocks(rows) as u32, items as u32, 1]
}

/// Appends the sweep gather into `cloud` (`[cloud_points, 4]`) and the rows of
/// `items` (`[items]` [`CropItem`]s, whose centres the host writes).
pub fn sweep_gather(
    b: &mut ProgramBuilder,
    s: &SweepShape,
    cloud: TensorId,
    items: TensorId,
) -> Result<SweepTensors, GpuError> {
    check_len(b, cloud, s.cloud_points * 4, "cloud")?;
    check_len(b, items, s.items * CropItem::WORDS, "crop items")?;
    let blocks_cap = SweepShape::blocks(s.sweep_rows);
    let t = SweepTensors {
        sweeps: b.tensor("sweep.sweeps", s.sweep_rows.max(1) * 4),
        sources: b.tensor("sweep.sources", s.items * 2),
        args: b.tensor("sweep.args", 3),
        flag: b.tensor("sweep.flag", 2),
    };
    let blocks = b.tensor("sweep.blocks", s.items * blocks_cap);
    let totals = b.tensor("sweep.totals", s.items);
    let p = SweepParams {
        items: s.items as u32,
        points: s.cloud_points as u32,
        blocks_cap: blocks_cap as u32,
        r2: (s.radius * s.radius) as f32,
    };
    let per_block = Dispatch::Indirect {
        args: t.args,
        offset: 0,
    };
    let bind = [t.sweeps, t.sources, items, blocks];
    SWEEP_COUNT.step(b, "sweep", &[], &p, bind, per_block)?;
    let bind = [t.args, blocks, totals];
    let per_item = Dispatch::Direct([s.items as u32, 1, 1]);
    SWEEP_SCAN.step(b, "sweep", &[], &p, bind, per_item)?;
    let bind = [t.sweeps, t.sources, items, blocks, totals, cloud, t.flag];
    SWEEP_SCATTER.step(b, "sweep", &[], &p, bind, per_block)?;
    Ok(t)
}

/// CPU reference of [`sweep_gather`]: per item, the rows of its source within
/// `radius` of its centre in x and y (computed as the kernel does, in f32:
/// (p − c_hi) − c_lo), in source order, or the empty-crop row when none.
pub fn sweep_gather_ref(
    sweeps: &[[f32; 4]],
    sources: &[Source],
    items: &[CropItem],
    radius: f64,
) -> Vec<Vec<[f32; 4]>> {
    let r2 = (radius * radius) as f32;
    sources
        .iter()
        .zip(items)
        .map(|(src, it)| {
            let rows = &sweeps[src.first as usize..(src.first + src.count) as usize];
            let mut kept: Vec<[f32; 4]> = rows
                .iter()
                .filter(|q| {
                    let d = [0, 1].map(|a| (q[a] - it.center[a]) - it.center_lo[a]);
                    d[0] * d[0] + d[1] * d[1] <= r2
                })
                .copied()
                .collect();
            if kept.is_empty() {
                let [x, y, z] = it.center;
                kept.push([x, y, z + 1.0e3, 0.0]);
            }
            kept
        })
        .collect()
}
