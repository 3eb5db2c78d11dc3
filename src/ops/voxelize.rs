//! The front of Stage 1 on the GPU: crop of each batch item's cloud into its
//! reference box frame (docs/stage1.md §2.2, §2.4) and dynamic voxelization with the
//! per-voxel mean of all 4 features (docs/stage1.md §3), into an [`ActiveSet`].
//!
//! A batch item is one (target, frame) pair. All items share one point
//! budget: the uploaded cloud holds every item's rows, item b owning rows
//! `[first_b, first_b + count_b)` (ascending, disjoint, at least one row
//! each), and the crop keeps each row in place (slot = row), so a frame may
//! spend its budget on one dense crop or spread it over the batch. Nothing
//! is compacted, and the voxel sums are exact integer sums, so the features
//! are bitwise identical from run to run and cost time linear in the points
//! of a voxel.

use super::sparse::{ActiveSet, MAX_GROUPS, SITE_GROUP, SparseGrid, SparseRef};
use super::{Kernel, check_len, groups};
use crate::gpu::{Dispatch, GpuError, ProgramBuilder, TensorId};
use crate::shader;
use std::collections::BTreeMap;

pub use super::sparse::NONE;

/// Most point slots one crop or voxelization holds: one invocation per slot
/// in a single dispatch of at most 65,535 workgroups of [`SITE_GROUP`].
pub const MAX_SLOTS: usize = MAX_GROUPS * SITE_GROUP;

wgsl_struct! {
    /// One batch item of the crop: its reference box and its cloud's rows.
    pub struct CropItem as "CropItem" {
        /// Box center c (global) rounded to f32: c_hi (docs/stage1.md §2.2).
        pub center: [f32; 3],
        /// Index of the item's first row in the cloud buffer.
        pub first: u32,
        /// Box rotation R (box → global), row-major.
        pub rot: [f32; 9],
        /// Rows of the item (≥ 1: the empty-crop point needs a slot).
        pub count: u32,
        /// The rest of the center, c_lo = f32(c − c_hi): the crop subtracts
        /// (p − c_hi) − c_lo, so p − c is rounded once, as in f64.
        pub center_lo: [f32; 3],
    }
}

wgsl_struct! {
    /// Parameters of the crop kernels of `voxelize.wgsl`.
    pub struct CropParams as "Crop" {
        /// Batch items.
        pub batch: u32,
        /// Rows of the cloud buffer, the point slots.
        pub points: u32,
        /// Crop range minimum in the box frame (strict).
        pub lo: [f32; 3],
        /// Crop range maximum in the box frame (strict).
        pub hi: [f32; 3],
    }
}

/// Zeroes the per-item counts and the invalid-items flag.
pub const CROP_RESET: Kernel<CropParams, 1> = Kernel::new(
    shader!("voxelize.wgsl", super::PRELUDE),
    "crop_reset",
    ["cr_counts"],
);

/// Crops every row into its item's box frame.
pub const CROP: Kernel<CropParams, 5> = Kernel::new(
    shader!("voxelize.wgsl", super::PRELUDE),
    "crop",
    ["cr_cloud", "cr_items", "cr_pts", "cr_item", "cr_count"],
);

/// Flags invalid items and gives empty crops their single point.
pub const CROP_EMPTY: Kernel<CropParams, 4> = Kernel::new(
    shader!("voxelize.wgsl", super::PRELUDE),
    "crop_empty",
    ["ce_items", "ce_count", "ce_pts", "ce_item"],
);

impl CropItem {
    /// 32-bit words of one item in the items buffer.
    pub const WORDS: usize = std::mem::size_of::<CropItem>() / 4;

    /// An item for the box (center, rotation matrix R box→global) over rows
    /// `first..first + count` of the cloud buffer.
    pub fn new(center: [f64; 3], rot: [[f64; 3]; 3], first: u32, count: u32) -> Self {
        let hi = center.map(|v| v as f32);
        Self {
            center: hi,
            first,
            rot: std::array::from_fn(|i| rot[i / 3][i % 3] as f32),
            count,
            center_lo: std::array::from_fn(|a| (center[a] - f64::from(hi[a])) as f32),
        }
    }
}

/// Sizes of the crop step.
#[derive(Clone, Copy, Debug)]
pub struct CropShape {
    /// Batch items.
    pub batch: usize,
    /// Rows in the uploaded cloud buffer (N×4), the point budget of all items.
    pub cloud_points: usize,
    /// Crop range in the box frame [xmin, ymin, zmin, xmax, ymax, zmax] (strict).
    pub range: [f32; 6],
}

/// GPU tensors of a crop.
#[derive(Clone, Copy, Debug)]
pub struct Cropped {
    /// Batch items.
    pub batch: usize,
    /// Point slots (the cloud's rows, shared by all items).
    pub slots: usize,
    /// Box-frame points `[slots, 4]` (x, y, z, intensity), zeros where not kept.
    pub pts: TensorId,
    /// Item of each kept point `[slots]` (u32), [`NONE`] where not kept, after
    /// the empty-crop rule.
    pub item: TensorId,
    /// `[batch + 1]` (u32): kept points per item **before** the empty-crop
    /// substitution (for the `flag` decision), then an invalid-items flag
    /// (1 when an item has no row, lies outside the buffer or overlaps or
    /// precedes the item before it).
    pub counts: TensorId,
}

/// Appends the crop: `cloud` is `[cloud_points, 4]`, `items` `[batch]` of
/// [`CropItem`] in ascending, disjoint row ranges.
pub fn crop(
    b: &mut ProgramBuilder,
    s: &CropShape,
    cloud: TensorId,
    items: TensorId,
) -> Result<Cropped, GpuError> {
    if s.batch == 0 || s.cloud_points == 0 || s.cloud_points > MAX_SLOTS || s.batch > MAX_GROUPS {
        return Err(GpuError::Shape {
            tensor: b.label(items).to_string(),
            message: format!(
                "crop of {} items over {} points is empty or exceeds {MAX_SLOTS} points",
                s.batch, s.cloud_points
            ),
        });
    }
    check_len(b, cloud, s.cloud_points * 4, "point cloud")?;
    check_len(b, items, s.batch * CropItem::WORDS, "crop items")?;
    let out = Cropped {
        batch: s.batch,
        slots: s.cloud_points,
        pts: b.tensor("crop.pts", s.cloud_points * 4),
        item: b.tensor("crop.item", s.cloud_points),
        counts: b.tensor("crop.counts", s.batch + 1),
    };
    let r = s.range;
    let p = CropParams {
        batch: s.batch as u32,
        points: s.cloud_points as u32,
        lo: [r[0], r[1], r[2]],
        hi: [r[3], r[4], r[5]],
    };
    let items_grid = Dispatch::Direct([groups(s.batch + 1, SITE_GROUP), 1, 1]);
    CROP_RESET.step(b, "crop", &[], &p, [out.counts], items_grid)?;
    let bind = [cloud, items, out.pts, out.item, out.counts];
    let slots_grid = Dispatch::Direct([groups(s.cloud_points, SITE_GROUP), 1, 1]);
    CROP.step(b, "crop", &[], &p, bind, slots_grid)?;
    let bind = [items, out.counts, out.pts, out.item];
    CROP_EMPTY.step(b, "crop", &[], &p, bind, items_grid)?;
    Ok(out)
}

/// CPU reference of [`crop`]: per item, its kept points in source order
/// after the empty-crop rule, and the kept count before it. The difference
/// is (p − c_hi) − c_lo in f32 and the rotation f64 rounded to f32
/// (docs/stage1.md §2.2).
pub fn crop_ref(s: &CropShape, cloud: &[f32], items: &[CropItem]) -> Vec<(Vec<[f32; 4]>, usize)> {
    items
        .iter()
        .map(|it| {
            let mut kept = Vec::new();
            for row in it.first as usize..(it.first as usize + it.count as usize) {
                let Some(p) = cloud.get(row * 4..(row + 1) * 4) else {
                    break;
                };
                let d = [0, 1, 2].map(|a| ((p[a] - it.center[a]) - it.center_lo[a]) as f64);
                let v = [0, 1, 2]
                    .map(|k| (0..3).map(|j| it.rot[j * 3 + k] as f64 * d[j]).sum::<f64>() as f32);
                if (0..3).all(|a| s.range[a] < v[a] && v[a] < s.range[a + 3]) {
                    kept.push([v[0], v[1], v[2], p[3]]);
                }
            }
            let before = kept.len();
            if kept.is_empty() {
                kept.push([0.0; 4]);
            }
            (kept, before)
        })
        .collect()
}

/// The voxelizer's grid: origin, voxel size and cells per axis (x, y, z).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VoxelGrid {
    /// Range minimum (x, y, z).
    pub lo: [f32; 3],
    /// Voxel size (x, y, z).
    pub size: [f32; 3],
    /// Cells (x, y, z).
    pub dims: [usize; 3],
}

impl VoxelGrid {
    /// The grid of `point_cloud_range` and `voxel_size`: cells
    /// round((max − min)/size) in f32, as mmdet3d computes them.
    pub fn from_range(range: [f32; 6], size: [f32; 3]) -> Self {
        Self {
            lo: [range[0], range[1], range[2]],
            size,
            dims: std::array::from_fn(|a| ((range[a + 3] - range[a]) / size[a]).round() as usize),
        }
    }

    /// Cell (x, y, z) of a point: ⌊(p − lo)/size⌋ in f32, `None` outside the grid.
    pub fn cell(&self, p: &[f32]) -> Option<[usize; 3]> {
        let mut c = [0; 3];
        for a in 0..3 {
            let f = ((p[a] - self.lo[a]) / self.size[a]).floor();
            if !(f >= 0.0 && f < self.dims[a] as f32) {
                return None;
            }
            c[a] = f as usize;
        }
        Some(c)
    }
}

/// u32 words of a voxel's accumulator (`ACC_WORDS` of the WGSL prelude): its point count, the largest |value|
/// of each of the 4 features (f32 bits), then each feature's 64-bit sum
/// (low word, high word).
pub const ACC_WORDS: usize = 13;

wgsl_struct! {
    /// Parameters of the voxelization kernels of `voxelize.wgsl`.
    pub struct VoxParams as "Vox" {
        /// Batch items.
        pub batch: u32,
        /// Point slots.
        pub slots: u32,
        /// Key depth D.
        pub d: u32,
        /// Key height H.
        pub h: u32,
        /// Key width W.
        pub w: u32,
        /// Voxelizer cells along x.
        pub nx: u32,
        /// Voxelizer cells along y.
        pub ny: u32,
        /// Voxelizer cells along z.
        pub nz: u32,
        /// Grid origin (x, y, z).
        pub lo: [f32; 3],
        /// Voxel capacity.
        pub cap: u32,
        /// Voxel size (x, y, z).
        pub size: [f32; 3],
    }
}

/// Marks every kept point's voxel in the set's bitmap.
pub const MARK: Kernel<VoxParams, 4> = Kernel::new(
    shader!("voxelize.wgsl", super::PRELUDE),
    "mark",
    ["vx_pts", "vx_item", "vx_bits", "vx_pkey"],
);

/// Zeroes the accumulators of the active voxels.
pub const RESET: Kernel<VoxParams, 2> = Kernel::new(
    shader!("voxelize.wgsl", super::PRELUDE),
    "reset",
    ["rs_count", "rs_acc"],
);

/// Each point's site, its count and the largest |feature| per voxel.
pub const GATHER: Kernel<VoxParams, 6> = Kernel::new(
    shader!("voxelize.wgsl", super::PRELUDE),
    "gather",
    [
        "ga_pts",
        "ga_pkey",
        "ga_bits",
        "ga_prefix",
        "ga_acc",
        "ga_psite",
    ],
);

/// The scaled 64-bit integer feature sums.
pub const ACCUMULATE: Kernel<VoxParams, 3> = Kernel::new(
    shader!("voxelize.wgsl", super::PRELUDE),
    "accumulate",
    ["ac_pts", "ac_psite", "ac_acc"],
);

/// The mean features of every active voxel.
pub const MEAN: Kernel<VoxParams, 3> = Kernel::new(
    shader!("voxelize.wgsl", super::PRELUDE),
    "mean",
    ["mn_count", "mn_acc", "mn_feat"],
);

/// GPU tensors of the voxelization.
#[derive(Clone, Copy, Debug)]
pub struct Voxels {
    /// The voxels: sites sorted by key, count and overflow flag on the GPU.
    pub set: ActiveSet,
    /// Mean features `[set.cap, 4]` (x, y, z, intensity), row i = site i.
    pub feat: TensorId,
    /// Site key of every point slot, or [`NONE`] (scratch).
    pub point_keys: TensorId,
    /// Site index of every point slot, or [`NONE`] (scratch).
    pub point_sites: TensorId,
    /// Per-site accumulators `[set.cap, ACC_WORDS]` (scratch).
    pub acc: TensorId,
}

/// Appends the dynamic voxelization of `crop` on `vg`, keyed on `grid`
/// (spconv's spatial shape, which may be larger than the voxelizer grid),
/// with at most `cap` voxels, and the per-voxel mean of the 4 features.
///
/// The mean is exact up to one rounding per point: each feature of a voxel
/// is scaled by a power of two picked from the voxel's point count and
/// largest |value| (so the sum fits 63 bits), summed as a 64-bit integer
/// with atomics (order-free, so bitwise reproducible), then divided. Every
/// pass costs O(1) per point, however many points share a voxel. The
/// features must be finite (a [`crate::geometry::PointCloud`] is).
pub fn voxelize(
    b: &mut ProgramBuilder,
    name: &str,
    vg: &VoxelGrid,
    grid: SparseGrid,
    cap: usize,
    crop: &Cropped,
) -> Result<Voxels, GpuError> {
    let [nx, ny, nz] = vg.dims;
    if grid.batch != crop.batch || nx > grid.w || ny > grid.h || nz > grid.d {
        return Err(GpuError::Shape {
            tensor: name.to_string(),
            message: format!(
                "voxel grid {vg:?} or batch {} does not fit {grid:?}",
                crop.batch
            ),
        });
    }
    if crop.slots == 0 || crop.slots > MAX_SLOTS {
        return Err(GpuError::Shape {
            tensor: name.to_string(),
            message: format!("{} point slots: none or more than {MAX_SLOTS}", crop.slots),
        });
    }
    let set = ActiveSet::declare(b, name, grid, cap)?;
    check_len(b, crop.pts, crop.slots * 4, "cropped points")?;
    check_len(b, crop.item, crop.slots, "point items")?;
    let v = Voxels {
        set,
        feat: b.tensor(format!("{name}.feat"), cap * 4),
        point_keys: b.tensor(format!("{name}.point_keys"), crop.slots),
        point_sites: b.tensor(format!("{name}.point_sites"), crop.slots),
        acc: b.tensor(format!("{name}.acc"), cap * ACC_WORDS),
    };
    let p = VoxParams {
        batch: crop.batch as u32,
        slots: crop.slots as u32,
        d: grid.d as u32,
        h: grid.h as u32,
        w: grid.w as u32,
        nx: nx as u32,
        ny: ny as u32,
        nz: nz as u32,
        lo: vg.lo,
        cap: cap as u32,
        size: vg.size,
    };
    let slots_grid = Dispatch::Direct([groups(crop.slots, SITE_GROUP), 1, 1]);
    set.clear(b)?;
    let bind = [crop.pts, crop.item, set.bits, v.point_keys];
    MARK.step(b, "voxelize", &[], &p, bind, slots_grid)?;
    set.finish(b)?;
    RESET.step(b, "voxelize", &[], &p, [set.count, v.acc], set.per_site())?;
    let bind = [
        crop.pts,
        v.point_keys,
        set.bits,
        set.prefix,
        v.acc,
        v.point_sites,
    ];
    GATHER.step(b, "voxelize", &[], &p, bind, slots_grid)?;
    let bind = [crop.pts, v.point_sites, v.acc];
    ACCUMULATE.step(b, "voxelize", &[], &p, bind, slots_grid)?;
    let bind = [set.count, v.acc, v.feat];
    MEAN.step(b, "voxelize", &[], &p, bind, set.per_site())?;
    Ok(v)
}

/// CPU reference of [`voxelize`] (mmcv dynamic voxelization + `DynamicScatter`
/// mean, docs/stage1.md §3) over per-item point lists: the mean (f64) of each voxel's
/// 4 features, keyed on `grid`.
pub fn voxelize_ref(vg: &VoxelGrid, grid: SparseGrid, items: &[Vec<[f32; 4]>]) -> SparseRef {
    let mut sums: BTreeMap<u32, ([f64; 4], usize)> = BTreeMap::new();
    for (bt, pts) in items.iter().enumerate() {
        for p in pts {
            let Some([x, y, z]) = vg.cell(p) else {
                continue;
            };
            let e = sums.entry(grid.key(bt, z, y, x)).or_insert(([0.0; 4], 0));
            e.0.iter_mut().zip(p).for_each(|(s, &v)| *s += v as f64);
            e.1 += 1;
        }
    }
    SparseRef {
        grid,
        channels: 4,
        sites: sums
            .into_iter()
            .map(|(k, (s, n))| (k, s.iter().map(|v| v / n as f64).collect()))
            .collect(),
    }
}
