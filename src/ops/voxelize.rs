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
use super::{check_len, groups, params};
use crate::gpu::{Dispatch, GpuError, ProgramBuilder, TensorId};
use crate::shader;
use bytemuck::{Pod, Zeroable};
use std::collections::BTreeMap;

/// u32 marker of "no item" / "no voxel" in the per-slot tensors.
pub const NONE: u32 = u32::MAX;

/// Most point slots one crop or voxelization holds: one invocation per slot
/// in a single dispatch of at most 65,535 workgroups of 64.
pub const MAX_SLOTS: usize = MAX_GROUPS * 64;

/// One batch item of the crop: its reference box and its cloud's rows.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct CropItem {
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
    /// Padding.
    pub pad: u32,
}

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
            pad: 0,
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
    let r = s.range.map(f32::to_bits);
    let p = params(&[
        s.batch as u32,
        s.cloud_points as u32,
        0,
        0,
        r[0],
        r[1],
        r[2],
        0,
        r[3],
        r[4],
        r[5],
        0,
    ]);
    let sh = shader!("voxelize.wgsl");
    let k = b.gpu().kernel(&sh, "crop_reset", &[])?;
    let items_grid = Dispatch::Direct([groups(s.batch + 1, 64), 1, 1]);
    b.step("crop", k, &p, &[out.counts], items_grid);
    let k = b.gpu().kernel(&sh, "crop", &[])?;
    let bind = [cloud, items, out.pts, out.item, out.counts];
    let slots_grid = Dispatch::Direct([groups(s.cloud_points, 64), 1, 1]);
    b.step("crop", k, &p, &bind, slots_grid);
    let k = b.gpu().kernel(&sh, "crop_empty", &[])?;
    let bind = [items, out.counts, out.pts, out.item];
    b.step("crop", k, &p, &bind, items_grid);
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

/// u32 words of a voxel's accumulator: its point count, the largest |value|
/// of each of the 4 features (f32 bits), then each feature's 64-bit sum
/// (low word, high word).
pub const ACC_WORDS: usize = 13;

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
    let (lo, size) = (vg.lo.map(f32::to_bits), vg.size.map(f32::to_bits));
    let p = params(&[
        crop.batch as u32,
        crop.slots as u32,
        grid.d as u32,
        grid.h as u32,
        grid.w as u32,
        nx as u32,
        ny as u32,
        nz as u32,
        lo[0],
        lo[1],
        lo[2],
        cap as u32,
        size[0],
        size[1],
        size[2],
        0,
    ]);
    let sh = shader!("voxelize.wgsl");
    let slots_grid = Dispatch::Direct([groups(crop.slots, 64), 1, 1]);
    set.clear(b)?;
    let k = b.gpu().kernel(&sh, "mark", &[])?;
    let bind = [crop.pts, crop.item, set.bits, v.point_keys];
    b.step("voxelize", k, &p, &bind, slots_grid);
    set.finish(b)?;
    let k = b.gpu().kernel(&sh, "reset", &[])?;
    b.step("voxelize", k, &p, &[set.count, v.acc], set.per_site());
    let k = b.gpu().kernel(&sh, "gather", &[])?;
    let bind = [
        crop.pts,
        v.point_keys,
        set.bits,
        set.prefix,
        v.acc,
        v.point_sites,
    ];
    b.step("voxelize", k, &p, &bind, slots_grid);
    let k = b.gpu().kernel(&sh, "accumulate", &[])?;
    let bind = [crop.pts, v.point_sites, v.acc];
    b.step("voxelize", k, &p, &bind, slots_grid);
    let k = b.gpu().kernel(&sh, "mean", &[])?;
    let bind = [set.count, v.acc, v.feat];
    b.step("voxelize", k, &p, &bind, set.per_site());
    debug_assert_eq!(SITE_GROUP, 64, "workgroup size of voxelize.wgsl");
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
