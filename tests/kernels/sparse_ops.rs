//! Shader-level tests of the sparse Stage-1 ops: crop, voxelization, active
//! sets, neighbour tables, sparse convs and the BEV scatter, against CPU
//! references of the spconv semantics and, for the convs, an independent
//! dense-grid emulation. Random inputs (seed printed; replay with
//! TRAJTRACK_SEED), NaN-poisoned outputs, odd sizes, batch > 1.
//!
//! Tolerances: features relative L2 ≤ 1e-5 (f32 sums vs f64), voxel means
//! ≤ 1e-6, crop coordinates ≤ 1e-5 m absolute; sites and counts exact.

use crate::common;

use crate::common::variant_gpu;
use common::{assert_close, gpu, poison, rng, uniform};
use rand::Rng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use trajtrack::gpu::{Gpu, Program, ProgramBuilder, TensorId};
use trajtrack::ops::sparse::{
    ActiveSet, SparseGrid, SparseRef, TAPS, strided_set, strided_set_ref, strided_table_ref,
    subm_table, subm_table_ref,
};
use trajtrack::ops::sparse_conv::{
    ConvKind, SparseConvShape, pack_weights, sparse_conv, sparse_conv_ref, tiled_slices,
    to_dense_bev, to_dense_bev_ref,
};
use trajtrack::ops::variant::KernelVariant;
use trajtrack::ops::voxelize::{
    CropItem, CropShape, Cropped, NONE, VoxelGrid, Voxels, crop, crop_ref, voxelize, voxelize_ref,
};

/// Relative L2 tolerance of conv features (f32 accumulation vs f64).
const TOL: f64 = 1e-5;
/// Relative L2 tolerance of voxel means.
const MEAN_TOL: f64 = 1e-6;

// ---- helpers -----------------------------------------------------------------

/// Cropped-point tensors written directly by the test (no crop step).
fn points_input(b: &mut ProgramBuilder, batch: usize, slots: usize) -> Cropped {
    Cropped {
        batch,
        slots,
        pts: b.tensor("pts", slots * 4),
        item: b.tensor("item", slots),
        counts: b.tensor("counts", batch + 1),
    }
}

/// Unkept slots `points_data` puts after each item's points.
const GAP: usize = 2;

/// Slots `points_data` needs for `items`.
fn slots_for(items: &[Vec<[f32; 4]>]) -> usize {
    items.iter().map(|i| i.len() + GAP).sum::<usize>().max(1)
}

/// Host data of `points_input` (`slots` ≥ [`slots_for`]): the items' points
/// one run after the other, each followed by [`GAP`] unkept slots, and the
/// rest unkept; unkept slots hold garbage that must be ignored.
fn points_data(slots: usize, items: &[Vec<[f32; 4]>]) -> (Vec<f32>, Vec<u32>) {
    let mut pts = vec![1e30f32; slots * 4];
    let mut item = vec![NONE; slots];
    let mut at = 0;
    for (b, points) in items.iter().enumerate() {
        for p in points {
            pts[at * 4..][..4].copy_from_slice(p);
            item[at] = b as u32;
            at += 1;
        }
        at += GAP;
    }
    (pts, item)
}

/// The unit voxel grid of `grid` (cell (x, y, z) = [x, x+1) × …).
fn unit_grid(grid: &SparseGrid) -> VoxelGrid {
    VoxelGrid {
        lo: [0.0; 3],
        size: [1.0; 3],
        dims: [grid.w, grid.h, grid.d],
    }
}

/// The car voxelizer grid (range ±4.8 × ±4.8 × ±1.5 m, 0.075 × 0.075 ×
/// 0.15 m voxels) and spconv's key grid for `batch` items.
fn car_grid(batch: usize) -> (VoxelGrid, SparseGrid) {
    let vg = VoxelGrid::from_range([-4.8, -4.8, -1.5, 4.8, 4.8, 1.5], [0.075, 0.075, 0.15]);
    let grid = SparseGrid {
        batch,
        d: 21,
        h: 128,
        w: 128,
    };
    (vg, grid)
}

/// Random sorted site keys, each cell active with probability `density`.
fn random_keys(r: &mut ChaCha8Rng, grid: &SparseGrid, density: f64) -> Vec<u32> {
    (0..grid.keys() as u32)
        .filter(|_| r.random_bool(density))
        .collect()
}

/// One point at the centre of every site, per batch item.
fn centre_points(grid: &SparseGrid, keys: &[u32]) -> Vec<Vec<[f32; 4]>> {
    let mut items = vec![Vec::new(); grid.batch];
    for &k in keys {
        let [b, z, y, x] = grid.coords(k);
        items[b].push([x as f32 + 0.5, y as f32 + 0.5, z as f32 + 0.5, 0.0]);
    }
    items
}

/// A set on the GPU holding exactly `keys`, made by voxelizing site centres.
struct SiteInput {
    voxels: Voxels,
    crop: Cropped,
    pts: Vec<f32>,
    item: Vec<u32>,
}

impl SiteInput {
    fn new(b: &mut ProgramBuilder, name: &str, grid: SparseGrid, keys: &[u32], cap: usize) -> Self {
        let items = centre_points(&grid, keys);
        let slots = slots_for(&items);
        let crop = points_input(b, grid.batch, slots);
        let voxels = voxelize(b, name, &unit_grid(&grid), grid, cap, &crop).unwrap();
        let (pts, item) = points_data(slots, &items);
        Self {
            voxels,
            crop,
            pts,
            item,
        }
    }

    fn upload(&self, p: &Program) {
        p.write(self.crop.pts, &self.pts).unwrap();
        p.write(self.crop.item, &self.item).unwrap();
    }
}

/// Random features for sorted `keys`, as the reference tensor and the rows.
fn random_features(
    r: &mut ChaCha8Rng,
    grid: SparseGrid,
    keys: &[u32],
    c: usize,
) -> (SparseRef, Vec<f32>) {
    let rows = uniform(r, keys.len() * c);
    let sites = keys
        .iter()
        .enumerate()
        .map(|(i, &k)| (k, rows[i * c..][..c].iter().map(|&v| v as f64).collect()))
        .collect();
    (
        SparseRef {
            grid,
            channels: c,
            sites,
        },
        rows,
    )
}

/// The first `count[0]` rows of a `[cap, c]` GPU tensor, flattened.
fn rows(p: &Program, set: &ActiveSet, t: TensorId, c: usize) -> Vec<f32> {
    let n = p.read::<u32>(set.count)[0] as usize;
    p.read::<f32>(t)[..n * c].to_vec()
}

fn flatten(t: &SparseRef) -> Vec<f64> {
    t.sites.values().flatten().copied().collect()
}

/// Dense emulation of a 3×3×3 conv (stride 1 or 2, padding 1) on the full
/// grid, zeros off the active inputs, masked to the active outputs: the
/// independent check of the sparse semantics (docs/stage1.md §4.1).
fn dense_conv(
    s: &SparseConvShape,
    input: &SparseRef,
    stride: usize,
    krsc: &[f32],
    bias: &[f32],
    residual: Option<&SparseRef>,
) -> SparseRef {
    let g = input.grid;
    let og = if stride == 1 { g } else { g.strided() };
    let mut dense = vec![0.0f64; g.keys() * s.cin];
    let mut active = vec![false; g.keys()];
    for (&k, v) in &input.sites {
        dense[k as usize * s.cin..][..s.cin].copy_from_slice(v);
        active[k as usize] = true;
    }
    let mut sites = std::collections::BTreeMap::new();
    for b in 0..og.batch {
        for z in 0..og.d {
            for y in 0..og.h {
                for x in 0..og.w {
                    let mut acc: Vec<f64> = bias.iter().map(|&v| v as f64).collect();
                    let mut any = false;
                    for dz in 0..3 {
                        for dy in 0..3 {
                            for dx in 0..3 {
                                let (iz, iy, ix) = (
                                    (z * stride + dz) as isize - 1,
                                    (y * stride + dy) as isize - 1,
                                    (x * stride + dx) as isize - 1,
                                );
                                if iz < 0 || iy < 0 || ix < 0 {
                                    continue;
                                }
                                let (iz, iy, ix) = (iz as usize, iy as usize, ix as usize);
                                if iz >= g.d || iy >= g.h || ix >= g.w {
                                    continue;
                                }
                                let key = g.key(b, iz, iy, ix) as usize;
                                any |= active[key];
                                let k = (dz * 3 + dy) * 3 + dx;
                                for (co, a) in acc.iter_mut().enumerate() {
                                    for ci in 0..s.cin {
                                        *a += krsc[(co * TAPS + k) * s.cin + ci] as f64
                                            * dense[key * s.cin + ci];
                                    }
                                }
                            }
                        }
                    }
                    let key = og.key(b, z, y, x);
                    // Submanifold: active iff the input site is; strided: iff any input in the window.
                    let on = if stride == 1 {
                        active[key as usize]
                    } else {
                        any
                    };
                    if !on {
                        continue;
                    }
                    if let Some(r) = residual.and_then(|r| r.sites.get(&key)) {
                        acc.iter_mut().zip(r).for_each(|(a, v)| *a += v);
                    }
                    if s.relu {
                        acc.iter_mut().for_each(|a| *a = a.max(0.0));
                    }
                    sites.insert(key, acc);
                }
            }
        }
    }
    SparseRef {
        grid: og,
        channels: s.cout,
        sites,
    }
}

/// Reads the first `n` rows of a `[27, cap]` neighbour table as rows of 27.
fn table_rows(p: &Program, nbr: TensorId, cap: usize, n: usize) -> Vec<[u32; TAPS]> {
    let t = p.read::<u32>(nbr);
    (0..n)
        .map(|o| std::array::from_fn(|k| t[k * cap + o]))
        .collect()
}

// ---- crop --------------------------------------------------------------------

/// Rotation matrix of yaw ψ about z, then small pitch and roll (box → global).
fn rotation(yaw: f64, pitch: f64, roll: f64) -> [[f64; 3]; 3] {
    let (cy, sy, cp, sp, cr, sr) = (
        yaw.cos(),
        yaw.sin(),
        pitch.cos(),
        pitch.sin(),
        roll.cos(),
        roll.sin(),
    );
    [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]
}

/// `n` global points around a box, none within 1e-3 m of a crop bound.
fn cloud_around(
    r: &mut ChaCha8Rng,
    n: usize,
    center: [f64; 3],
    rot: &[[f64; 3]; 3],
    range: &[f32; 6],
) -> Vec<f32> {
    let mut out = Vec::new();
    while out.len() < n * 4 {
        let local: [f64; 3] = std::array::from_fn(|a| {
            r.random_range(1.3 * range[a] as f64..1.3 * range[a + 3] as f64)
        });
        let near = (0..3).any(|a| {
            (local[a] - range[a] as f64).abs() < 1e-3
                || (local[a] - range[a + 3] as f64).abs() < 1e-3
        });
        if near {
            continue;
        }
        let g: [f64; 3] =
            std::array::from_fn(|i| center[i] + (0..3).map(|j| rot[i][j] * local[j]).sum::<f64>());
        out.extend([
            g[0] as f32,
            g[1] as f32,
            g[2] as f32,
            r.random_range(0.0..255.0),
        ]);
    }
    out
}

#[test]
fn crop_matches_reference() {
    let mut r = rng("crop");
    let range = [-2.4f32, -1.2, -0.75, 2.4, 1.2, 0.75];
    let centers = [[812.25, -1603.5, 1.25], [-40.0, 7.5, -0.5], [3.0, 4.0, 0.0]];
    let rots = [
        rotation(0.7, 0.0, 0.0),
        rotation(-2.9, 0.05, -0.03),
        rotation(1.9, 0.0, 0.0),
    ];
    // Five items of odd sizes in one shared cloud, each on its own rows with
    // unowned rows between some: one far from its points, one with a single
    // row outside its range (an empty frame's row), one box looking at
    // another's points; 7 spare rows at the end.
    let boxes = [
        (centers[0], rots[0], 157, centers[0]),
        (centers[1], rots[1], 203, centers[1]),
        ([900.0, 0.0, 0.0], rots[0], 157, centers[0]),
        (
            centers[2],
            rots[2],
            1,
            [centers[2][0], centers[2][1], 900.0],
        ),
        (centers[0], rots[1], 203, centers[1]),
    ];
    let mut cloud = Vec::new();
    let mut items = Vec::new();
    for (i, &(center, rot, n, around)) in boxes.iter().enumerate() {
        let first = (cloud.len() / 4) as u32;
        cloud.extend(cloud_around(&mut r, n, around, &rot, &range));
        items.push(CropItem::new(center, rot, first, n as u32));
        if i % 2 == 0 {
            cloud.extend(uniform(&mut r, 4 * 3));
        }
    }
    cloud.extend(uniform(&mut r, 4 * 7));
    let s = CropShape {
        batch: items.len(),
        cloud_points: cloud.len() / 4,
        range,
    };
    let mut b = ProgramBuilder::new(gpu());
    let (tc, ti) = (
        b.tensor("cloud", cloud.len()),
        b.tensor("items", items.len() * CropItem::WORDS),
    );
    let out = crop(&mut b, &s, tc, ti).unwrap();
    for t in [out.pts, out.item, out.counts] {
        b.read_back(t);
    }
    let mut p = b.build().unwrap();
    p.write(tc, &cloud).unwrap();
    p.write(ti, &items).unwrap();
    p.write(out.pts, &poison(s.cloud_points * 4)).unwrap();
    p.run().unwrap();
    let reference = crop_ref(&s, &cloud, &items);
    let (pts, item, counts) = (
        p.read::<f32>(out.pts),
        p.read::<u32>(out.item),
        p.read::<u32>(out.counts),
    );
    assert_eq!(counts[s.batch], 0, "invalid-items flag");
    let owned: usize = items.iter().map(|it| it.count as usize).sum();
    assert!(s.cloud_points > owned, "some rows belong to no item");
    for (bt, (kept, before)) in reference.iter().enumerate() {
        assert_eq!(counts[bt] as usize, *before, "item {bt}: kept count");
        let got: Vec<[f32; 4]> = (0..s.cloud_points)
            .filter(|&i| item[i] == bt as u32)
            .map(|i| std::array::from_fn(|j| pts[i * 4 + j]))
            .collect();
        assert_eq!(
            got.len(),
            kept.len(),
            "item {bt}: points after the empty rule"
        );
        for (g, k) in got.iter().zip(kept) {
            for j in 0..4 {
                assert!((g[j] - k[j]).abs() <= 1e-5, "item {bt}: {g:?} vs {k:?}");
            }
        }
    }
    assert_eq!(counts[2], 0, "far box keeps nothing");
    assert_eq!(counts[3], 0, "a row outside the range keeps nothing");
    let claimed = item.iter().filter(|&&b| b != NONE).count();
    let kept: usize = reference.iter().map(|(k, _)| k.len()).sum();
    assert_eq!(claimed, kept, "slots of no item stay unkept");
    assert!(
        reference[0].1 > 10 && reference[1].1 > 10,
        "crops are not trivial"
    );
}

#[test]
fn crop_flags_invalid_items() {
    // Valid: ascending disjoint runs with gaps. Invalid: an item with no
    // row, one past the buffer, one overlapping the item before, one
    // before it. Each is flagged; the valid one keeps its points.
    let range = [-1.0f32, -1.0, -1.0, 1.0, 1.0, 1.0];
    let cloud = vec![0.0f32; 4 * 40];
    let id = rotation(0.0, 0.0, 0.0);
    let run = |items: &[CropItem]| {
        let s = CropShape {
            batch: items.len(),
            cloud_points: 40,
            range,
        };
        let mut b = ProgramBuilder::new(gpu());
        let (tc, ti) = (
            b.tensor("cloud", cloud.len()),
            b.tensor("items", CropItem::WORDS * items.len()),
        );
        let out = crop(&mut b, &s, tc, ti).unwrap();
        b.read_back(out.counts);
        let mut p = b.build().unwrap();
        p.write(tc, &cloud).unwrap();
        p.write(ti, items).unwrap();
        p.run().unwrap();
        p.read::<u32>(out.counts).to_vec()
    };
    let item = |first, count| CropItem::new([0.0; 3], id, first, count);
    assert_eq!(run(&[item(0, 30), item(33, 7)]), [30, 7, 0]);
    for bad in [
        [item(0, 30), item(30, 0)],
        [item(0, 30), item(33, 8)],
        [item(0, 30), item(29, 5)],
        [item(10, 30), item(0, 5)],
    ] {
        assert_eq!(run(&bad)[2], 1, "{bad:?}");
    }
}

// ---- voxelization ------------------------------------------------------------

/// Points clustered in random cells of `vg` (off the cell borders), plus
/// some outside the grid, per item.
fn clustered_points(r: &mut ChaCha8Rng, vg: &VoxelGrid, counts: &[usize]) -> Vec<Vec<[f32; 4]>> {
    counts
        .iter()
        .map(|&n| {
            let cells: Vec<[usize; 3]> = (0..n.div_ceil(3).max(1))
                .map(|_| std::array::from_fn(|a| r.random_range(0..vg.dims[a])))
                .collect();
            (0..n)
                .map(|_| {
                    let c = cells[r.random_range(0..cells.len())];
                    let mut p = [0f32; 4];
                    for a in 0..3 {
                        let t = c[a] as f32 + 0.5 + r.random_range(-0.4f32..0.4);
                        p[a] = vg.lo[a] + t * vg.size[a];
                    }
                    if r.random_bool(0.1) {
                        p[r.random_range(0..3)] += 100.0;
                    }
                    p[3] = r.random_range(0.0..255.0);
                    p
                })
                .collect()
        })
        .collect()
}

/// Builds a voxelization program over `items`; returns it with its tensors.
fn voxel_program(
    vg: &VoxelGrid,
    grid: SparseGrid,
    cap: usize,
    items: &[Vec<[f32; 4]>],
) -> (Program<'static>, Voxels) {
    let slots = slots_for(items) + 3;
    let mut b = ProgramBuilder::new(gpu());
    let input = points_input(&mut b, grid.batch, slots);
    let v = voxelize(&mut b, "vox", vg, grid, cap, &input).unwrap();
    for t in [v.set.keys, v.set.count, v.feat] {
        b.read_back(t);
    }
    let p = b.build().unwrap();
    let (pts, item) = points_data(slots, items);
    p.write(input.pts, &pts).unwrap();
    p.write(input.item, &item).unwrap();
    p.write(v.feat, &poison(cap * 4)).unwrap();
    (p, v)
}

#[test]
fn voxel_means_match_reference() {
    let mut r = rng("voxelize");
    let vg = VoxelGrid::from_range([-1.1, -0.9, -0.7, 1.3, 0.9, 0.8], [0.2, 0.15, 0.3]);
    assert_eq!(vg.dims, [12, 12, 5]);
    let grid = SparseGrid {
        batch: 3,
        d: 6,
        h: 12,
        w: 12,
    };
    let items = clustered_points(&mut r, &vg, &[97, 1, 230]);
    let (mut p, v) = voxel_program(&vg, grid, 500, &items);
    p.run().unwrap();
    let reference = voxelize_ref(&vg, grid, &items);
    let n = reference.sites.len();
    assert_eq!(p.read::<u32>(v.set.count), &[n as u32, n as u32, 0, 0]);
    let keys: Vec<u32> = reference.sites.keys().copied().collect();
    assert_eq!(
        &p.read::<u32>(v.set.keys)[..n],
        &keys[..],
        "sorted voxel keys"
    );
    assert_close(
        "voxel means",
        &rows(&p, &v.set, v.feat, 4),
        &flatten(&reference),
        MEAN_TOL,
    );
}

#[test]
fn voxelization_is_deterministic_and_order_independent() {
    let mut r = rng("voxel determinism");
    let (vg, grid) = car_grid(2);
    let mut items = clustered_points(&mut r, &vg, &[1500, 777]);
    let (mut p, v) = voxel_program(&vg, grid, 4000, &items);
    p.run().unwrap();
    let (keys, feat) = (
        p.read::<u32>(v.set.keys).to_vec(),
        p.read::<f32>(v.feat).to_vec(),
    );
    p.run().unwrap();
    assert_eq!(p.read::<u32>(v.set.keys), &keys[..], "keys, second run");
    let same = p.read::<f32>(v.feat).iter().zip(&feat);
    assert!(
        same.clone().all(|(a, b)| a.to_bits() == b.to_bits()),
        "features, second run"
    );
    for item in &mut items {
        item.shuffle(&mut r);
    }
    let (mut q, w) = voxel_program(&vg, grid, 4000, &items);
    q.run().unwrap();
    let n = p.read::<u32>(v.set.count)[0] as usize;
    assert_eq!(
        &q.read::<u32>(w.set.keys)[..n],
        &keys[..n],
        "keys, shuffled points"
    );
    // The sums are exact integer sums: the order of the points cannot matter.
    let shuffled = q.read::<f32>(w.feat)[..n * 4].iter().zip(&feat[..n * 4]);
    assert!(
        shuffled.clone().all(|(a, b)| a.to_bits() == b.to_bits()),
        "features, shuffled points"
    );
}

#[test]
fn voxel_overflow_keeps_the_first_sites_and_sets_the_flag() {
    let mut r = rng("voxel overflow");
    let vg = VoxelGrid::from_range([-1.0, -1.0, -1.0, 1.0, 1.0, 1.0], [0.25, 0.25, 0.5]);
    let grid = SparseGrid {
        batch: 2,
        d: 4,
        h: 8,
        w: 8,
    };
    let items = clustered_points(&mut r, &vg, &[120, 90]);
    let reference = voxelize_ref(&vg, grid, &items);
    let total = reference.sites.len();
    let cap = total / 2;
    let (mut p, v) = voxel_program(&vg, grid, cap, &items);
    p.run().unwrap();
    assert_eq!(
        p.read::<u32>(v.set.count),
        &[cap as u32, total as u32, 1, 0]
    );
    let first: Vec<(u32, Vec<f64>)> = reference.sites.into_iter().take(cap).collect();
    let keys: Vec<u32> = first.iter().map(|(k, _)| *k).collect();
    assert_eq!(
        p.read::<u32>(v.set.keys),
        &keys[..],
        "the smallest keys are kept"
    );
    let means: Vec<f64> = first.into_iter().flat_map(|(_, v)| v).collect();
    assert_close("kept voxel means", p.read::<f32>(v.feat), &means, MEAN_TOL);
}

#[test]
fn empty_crop_becomes_the_centre_voxel() {
    let mut r = rng("empty crop");
    let range = [-4.8f32, -4.8, -1.5, 4.8, 4.8, 1.5];
    let vg = VoxelGrid::from_range(range, [0.075, 0.075, 0.15]);
    assert_eq!(vg.dims, [128, 128, 20]);
    let grid = SparseGrid {
        batch: 2,
        d: 21,
        h: 128,
        w: 128,
    };
    let center = [100.0, 50.0, 1.0];
    let rot = rotation(0.3, 0.0, 0.0);
    let cloud = cloud_around(&mut r, 300, center, &rot, &range);
    // Item 0 looks at one row outside its range (an empty frame's row),
    // item 1 at the 300 points.
    let mut cloud = cloud;
    cloud.splice(0..0, [center[0] as f32, center[1] as f32, 1000.0, 0.0]);
    let items = [
        CropItem::new(center, rot, 0, 1),
        CropItem::new(center, rot, 1, 300),
    ];
    let s = CropShape {
        batch: 2,
        cloud_points: 301,
        range,
    };
    let mut b = ProgramBuilder::new(gpu());
    let (tc, ti) = (
        b.tensor("cloud", cloud.len()),
        b.tensor("items", 2 * CropItem::WORDS),
    );
    let cr = crop(&mut b, &s, tc, ti).unwrap();
    let v = voxelize(&mut b, "vox", &vg, grid, 1000, &cr).unwrap();
    for t in [cr.counts, v.set.keys, v.set.count, v.feat] {
        b.read_back(t);
    }
    let mut p = b.build().unwrap();
    p.write(tc, &cloud).unwrap();
    p.write(ti, &items).unwrap();
    p.write(v.feat, &poison(4000)).unwrap();
    p.run().unwrap();
    assert_eq!(
        p.read::<u32>(cr.counts)[0],
        0,
        "count before the substitution"
    );
    assert_eq!(p.read::<u32>(v.set.keys)[0], grid.key(0, 10, 64, 64));
    assert_eq!(&p.read::<f32>(v.feat)[..4], &[0.0; 4]);
    let kept = crop_ref(&s, &cloud, &items);
    let reference = voxelize_ref(&vg, grid, &[kept[0].0.clone(), kept[1].0.clone()]);
    let n = reference.sites.len();
    assert_eq!(p.read::<u32>(v.set.count)[0] as usize, n);
    let keys: Vec<u32> = reference.sites.keys().copied().collect();
    assert_eq!(&p.read::<u32>(v.set.keys)[..n], &keys[..]);
    assert_close(
        "crop → voxel means",
        &rows(&p, &v.set, v.feat, 4),
        &flatten(&reference),
        MEAN_TOL,
    );
}

// ---- sparse convolution -------------------------------------------------------

/// One sparse conv run on the GPU: its output set, table and features.
struct ConvRun {
    p: Program<'static>,
    set: ActiveSet,
    nbr: TensorId,
    y: TensorId,
}

/// Builds and runs one conv over the sites `keys` with features `x` on
/// `gpu` (its kernel variant): submanifold when `strided_cap` is `None`,
/// else k3 s2 p1 into a set of that capacity. The output is NaN-poisoned
/// before the run.
#[allow(clippy::too_many_arguments)]
fn run_conv(
    gpu: &'static Gpu,
    grid: SparseGrid,
    keys: &[u32],
    s: &SparseConvShape,
    x: &[f32],
    krsc: &[f32],
    bias: &[f32],
    residual: Option<&[f32]>,
    strided_cap: Option<usize>,
) -> ConvRun {
    let cap = keys.len() + 1;
    let mut b = ProgramBuilder::new(gpu);
    let si = SiteInput::new(&mut b, "s0", grid, keys, cap);
    let (set, nbr) = match strided_cap {
        None => (
            si.voxels.set,
            subm_table(&mut b, "s0", &si.voxels.set).unwrap(),
        ),
        Some(c) => strided_set(&mut b, "s1", &si.voxels.set, c).unwrap(),
    };
    let (tx, tw, tb) = (
        b.tensor("x", cap * s.cin),
        b.tensor("w", TAPS * s.cin * s.padded_cout()),
        b.tensor("bias", s.cout),
    );
    let (tr, y) = (
        b.tensor("res", set.cap * s.cout),
        b.tensor("y", set.cap * s.cout),
    );
    let rt = residual.map(|_| tr);
    sparse_conv(&mut b, s, cap, &set, nbr, tx, tw, tb, rt, y).unwrap();
    for t in [set.keys, set.count, nbr, y] {
        b.read_back(t);
    }
    let mut p = b.build().unwrap();
    si.upload(&p);
    p.write(tx, x).unwrap();
    p.write(tw, &pack_weights(s, krsc).unwrap()).unwrap();
    p.write(tb, bias).unwrap();
    if let Some(r) = residual {
        p.write(tr, r).unwrap();
    }
    p.write(y, &poison(set.cap * s.cout)).unwrap();
    p.run().unwrap();
    ConvRun { p, set, nbr, y }
}

#[test]
fn subm_conv_matches_references() {
    let mut r = rng("subm conv");
    let grid = SparseGrid {
        batch: 3,
        d: 5,
        h: 7,
        w: 9,
    };
    let keys = random_keys(&mut r, &grid, 0.25);
    let n = keys.len();
    for &(cin, cout, relu, residual) in &[
        (4, 16, true, false),
        (5, 11, true, true),
        (3, 130, false, false),
        (6, 70, true, true),
    ] {
        let s = SparseConvShape { cin, cout, relu };
        let (input, x) = random_features(&mut r, grid, &keys, cin);
        let (res, res_rows) = random_features(&mut r, grid, &keys, cout);
        let w = uniform(&mut r, cout * TAPS * cin);
        let bias = uniform(&mut r, cout);
        let rows_in = residual.then_some(&res_rows[..]);
        let mut run = run_conv(gpu(), grid, &keys, &s, &x, &w, &bias, rows_in, None);
        let (p, set) = (&run.p, run.set);
        assert_eq!(&p.read::<u32>(set.keys)[..n], &keys[..], "active set");
        let table = table_rows(p, run.nbr, set.cap, n);
        assert_eq!(table, subm_table_ref(&grid, &keys), "subm table");
        let rres = residual.then_some(&res);
        let by_coords = sparse_conv_ref(&s, ConvKind::Submanifold, &input, &keys, &w, &bias, rres);
        let dense = dense_conv(&s, &input, 1, &w, &bias, rres);
        let out = rows(p, &set, run.y, cout);
        assert_close(
            &format!("subm {s:?} vs reference"),
            &out,
            &flatten(&by_coords),
            TOL,
        );
        assert_close(&format!("subm {s:?} vs dense"), &out, &flatten(&dense), TOL);
        run.p.run().unwrap();
        let again = rows(&run.p, &set, run.y, cout);
        let same = out
            .iter()
            .zip(&again)
            .all(|(a, b)| a.to_bits() == b.to_bits());
        assert!(same, "second run differs");
    }
}

/// More output tiles than one dispatch holds workgroups (65,535 × 8 sites):
/// the conv's workgroups stride over the rest, and every site, the last
/// ones included (NaN-poisoned before the run), matches the reference.
#[test]
fn subm_conv_covers_more_tiles_than_one_dispatch() {
    let mut r = rng("subm conv past one dispatch");
    let grid = SparseGrid {
        batch: 2,
        d: 9,
        h: 181,
        w: 197,
    };
    let keys = random_keys(&mut r, &grid, 0.9);
    assert!(
        keys.len() > 65_535 * 8,
        "{} sites fit one dispatch",
        keys.len()
    );
    let s = SparseConvShape {
        cin: 4,
        cout: 5,
        relu: true,
    };
    let (input, x) = random_features(&mut r, grid, &keys, s.cin);
    let w = uniform(&mut r, s.cout * TAPS * s.cin);
    let bias = uniform(&mut r, s.cout);
    let run = run_conv(gpu(), grid, &keys, &s, &x, &w, &bias, None, None);
    assert_eq!(run.p.read::<u32>(run.set.count)[0] as usize, keys.len());
    let reference = sparse_conv_ref(&s, ConvKind::Submanifold, &input, &keys, &w, &bias, None);
    assert_close(
        &format!("subm {s:?}, {} sites", keys.len()),
        &rows(&run.p, &run.set, run.y, s.cout),
        &flatten(&reference),
        TOL,
    );
}

/// A grid of `batch` items of [d, h, w].
const fn grid(batch: usize, d: usize, h: usize, w: usize) -> SparseGrid {
    SparseGrid { batch, d, h, w }
}

/// Strided conv cases: grid, density of active input sites, cin, cout.
const STRIDED_CASES: [(SparseGrid, f64, usize, usize); 3] = [
    (grid(2, 5, 8, 9), 0.15, 6, 13),
    (grid(3, 6, 7, 4), 0.3, 16, 32),
    (grid(2, 21, 32, 32), 0.01, 4, 8),
];

#[test]
fn strided_conv_matches_references() {
    let mut r = rng("strided conv");
    for (grid, density, cin, cout) in STRIDED_CASES {
        let keys = random_keys(&mut r, &grid, density);
        let out_keys = strided_set_ref(&grid, &keys);
        let m = out_keys.len();
        let s = SparseConvShape {
            cin,
            cout,
            relu: true,
        };
        let (input, x) = random_features(&mut r, grid, &keys, cin);
        let w = uniform(&mut r, cout * TAPS * cin);
        let bias = vec![0.0; cout];
        let run = run_conv(gpu(), grid, &keys, &s, &x, &w, &bias, None, Some(m + 7));
        let (p, set) = (&run.p, run.set);
        assert_eq!(
            p.read::<u32>(set.count),
            &[m as u32, m as u32, 0, 0],
            "{grid:?}"
        );
        assert_eq!(
            &p.read::<u32>(set.keys)[..m],
            &out_keys[..],
            "strided active set"
        );
        let table = strided_table_ref(&grid, &keys, &out_keys);
        assert_eq!(table_rows(p, run.nbr, set.cap, m), table, "strided table");
        let by_coords = sparse_conv_ref(&s, ConvKind::Strided, &input, &out_keys, &w, &bias, None);
        let dense = dense_conv(&s, &input, 2, &w, &bias, None);
        let dense_keys: Vec<u32> = dense.sites.keys().copied().collect();
        assert_eq!(dense_keys, out_keys, "active set vs dense emulation");
        let out = rows(p, &set, run.y, cout);
        assert_close(
            &format!("strided {grid:?} vs reference"),
            &out,
            &flatten(&by_coords),
            TOL,
        );
        assert_close(
            &format!("strided {grid:?} vs dense"),
            &out,
            &flatten(&dense),
            TOL,
        );
    }
}

#[test]
fn strided_overflow_sets_the_flag_and_stays_in_bounds() {
    let mut r = rng("strided overflow");
    let grid = SparseGrid {
        batch: 2,
        d: 5,
        h: 6,
        w: 7,
    };
    let keys = random_keys(&mut r, &grid, 0.3);
    let out_keys = strided_set_ref(&grid, &keys);
    let out_cap = out_keys.len() / 3;
    let s = SparseConvShape {
        cin: 3,
        cout: 5,
        relu: false,
    };
    let (input, x) = random_features(&mut r, grid, &keys, 3);
    let w = uniform(&mut r, 5 * TAPS * 3);
    let bias = uniform(&mut r, 5);
    let run = run_conv(gpu(), grid, &keys, &s, &x, &w, &bias, None, Some(out_cap));
    let (p, set) = (&run.p, run.set);
    let total = out_keys.len() as u32;
    assert_eq!(p.read::<u32>(set.count), &[out_cap as u32, total, 1, 0]);
    let kept = &out_keys[..out_cap];
    assert_eq!(p.read::<u32>(set.keys), kept, "the smallest keys are kept");
    let reference = sparse_conv_ref(&s, ConvKind::Strided, &input, kept, &w, &bias, None);
    assert_close(
        "overflowed strided conv",
        p.read::<f32>(run.y),
        &flatten(&reference),
        TOL,
    );
}

// ---- sparse conv variants (docs/gpu-runtime.md §5.3) ---------------------------

/// Relative L2 tolerance between the variants' outputs: the same sums in
/// the same order, so they differ only where a compiler fuses a
/// multiply-add in one and not the other.
const VARIANT_TOL: f64 = 1e-5;

/// Runs one conv (as [`run_conv`]) under every kernel variant: each
/// output (NaN-poisoned before each run) matches the f64 reference within
/// [`TOL`] and is bitwise the same on a second run; the tiled output
/// matches the lavapipe one within [`VARIANT_TOL`].
#[allow(clippy::too_many_arguments)]
fn conv_by_variants(
    what: &str,
    grid: SparseGrid,
    keys: &[u32],
    s: &SparseConvShape,
    (input, x): (&SparseRef, &[f32]),
    (krsc, bias): (&[f32], &[f32]),
    residual: Option<(&SparseRef, &[f32])>,
    strided_cap: Option<usize>,
) {
    let (kind, out_keys) = match strided_cap {
        None => (ConvKind::Submanifold, keys.to_vec()),
        Some(_) => (ConvKind::Strided, strided_set_ref(&grid, keys)),
    };
    let res = residual.map(|r| r.0);
    let reference = sparse_conv_ref(s, kind, input, &out_keys, krsc, bias, res);
    let mut outs = Vec::new();
    for v in KernelVariant::ALL {
        let rows_in = residual.map(|r| r.1);
        let mut run = run_conv(
            variant_gpu(v),
            grid,
            keys,
            s,
            x,
            krsc,
            bias,
            rows_in,
            strided_cap,
        );
        let n = out_keys.len();
        assert_eq!(
            &run.p.read::<u32>(run.set.keys)[..n],
            &out_keys[..],
            "{what}, {v}: sites"
        );
        let out = rows(&run.p, &run.set, run.y, s.cout);
        let at = format!("{what} {s:?}, {n} sites, {v}");
        assert_close(
            &format!("{at} vs reference"),
            &out,
            &flatten(&reference),
            TOL,
        );
        run.p.write(run.y, &poison(run.set.cap * s.cout)).unwrap();
        run.p.run().unwrap();
        let again = rows(&run.p, &run.set, run.y, s.cout);
        let same = out
            .iter()
            .zip(&again)
            .all(|(a, b)| a.to_bits() == b.to_bits());
        assert!(same, "{at}: second run differs");
        outs.push(out);
    }
    let lavapipe: Vec<f64> = outs[0].iter().map(|&v| v as f64).collect();
    assert_close(
        &format!("{what} {s:?}, tiled vs lavapipe"),
        &outs[1],
        &lavapipe,
        VARIANT_TOL,
    );
}

#[test]
fn subm_conv_variants_match_the_reference_and_each_other() {
    let mut r = rng("subm conv variants");
    let mut slices = Vec::new();
    // Odd site counts (several 64-site tiles, the last one partial), batch
    // 3 and 2; channels below, at and above one staged chunk (8) and one
    // channel tile (32 quads), odd ones included.
    for (grid, density, cin, cout, relu, residual) in [
        (grid(3, 5, 7, 9), 0.25, 4, 16, true, false),
        (grid(3, 5, 7, 9), 0.25, 5, 11, true, true),
        (grid(3, 5, 7, 9), 0.25, 3, 130, false, false),
        (grid(3, 5, 7, 9), 0.25, 13, 37, true, true),
        (grid(3, 5, 7, 9), 0.25, 6, 3, false, true),
        (grid(2, 21, 32, 32), 0.03, 8, 8, true, false),
        (grid(2, 11, 16, 16), 0.1, 32, 32, true, true),
        // Over TILED_SPLIT_BELOW sites: the tiled conv without split-K.
        (grid(2, 21, 64, 64), 0.1, 4, 16, true, false),
    ] {
        let keys = random_keys(&mut r, &grid, density);
        slices.push(tiled_slices(keys.len() + 1));
        let s = SparseConvShape { cin, cout, relu };
        let (input, x) = random_features(&mut r, grid, &keys, cin);
        let (res, res_rows) = random_features(&mut r, grid, &keys, cout);
        let w = uniform(&mut r, cout * TAPS * cin);
        let bias = uniform(&mut r, cout);
        let residual = residual.then_some((&res, &res_rows[..]));
        let (x, w) = ((&input, &x[..]), (&w[..], &bias[..]));
        conv_by_variants("subm", grid, &keys, &s, x, w, residual, None);
    }
    // The tiled kernel ran with and without its split over the offsets.
    assert!(slices.contains(&1) && slices.contains(&2), "{slices:?}");
}

#[test]
fn strided_conv_variants_match_the_reference_and_each_other() {
    let mut r = rng("strided conv variants");
    let wide = (grid(2, 11, 16, 16), 0.2, 9, 70);
    for (grid, density, cin, cout) in STRIDED_CASES.into_iter().chain([wide]) {
        let keys = random_keys(&mut r, &grid, density);
        let (input, x) = random_features(&mut r, grid, &keys, cin);
        let w = uniform(&mut r, cout * TAPS * cin);
        let bias = uniform(&mut r, cout);
        // ReLU on for even cin, off for odd.
        let s = SparseConvShape {
            relu: cin % 2 == 0,
            cin,
            cout,
        };
        let cap = strided_set_ref(&grid, &keys).len() + 7;
        let (x, w) = ((&input, &x[..]), (&w[..], &bias[..]));
        conv_by_variants("strided", grid, &keys, &s, x, w, None, Some(cap));
    }
}

#[test]
fn pack_weights_rejects_wrong_sizes() {
    let s = SparseConvShape {
        cin: 2,
        cout: 3,
        relu: false,
    };
    assert!(pack_weights(&s, &[0.0; 161]).is_none());
    let w: Vec<f32> = (0..162).map(|v| v as f32).collect();
    let packed = pack_weights(&s, &w).unwrap();
    // Rows of cout4 = 4: W[co=2, k=26, ci=1] sits at [(26·2 + 1)·4 + 2], and
    // the padding channel 3 is zero.
    assert_eq!(packed.len(), 27 * 2 * 4);
    assert_eq!(packed[(26 * 2 + 1) * 4 + 2], w[(2 * 27 + 26) * 2 + 1]);
    assert!(packed.iter().skip(3).step_by(4).all(|&v| v == 0.0));
}

// ---- dense BEV -----------------------------------------------------------------

#[test]
fn dense_bev_matches_reference() {
    let mut r = rng("dense bev");
    let grid = SparseGrid {
        batch: 2,
        d: 3,
        h: 5,
        w: 6,
    };
    let keys = random_keys(&mut r, &grid, 0.4);
    let c = 7;
    let (t, x) = random_features(&mut r, grid, &keys, c);
    let cap = keys.len() + 2;
    let mut b = ProgramBuilder::new(gpu());
    let si = SiteInput::new(&mut b, "s3", grid, &keys, cap);
    let (tx, td) = (b.tensor("x", cap * c), b.tensor("bev", grid.keys() * c));
    to_dense_bev(&mut b, &si.voxels.set, c, tx, td).unwrap();
    b.read_back(td);
    let mut p = b.build().unwrap();
    si.upload(&p);
    p.write(tx, &x).unwrap();
    p.write(td, &poison(grid.keys() * c)).unwrap();
    p.run().unwrap();
    assert_close("dense BEV", p.read::<f32>(td), &to_dense_bev_ref(&t), 0.0);
    // BEV channel c·D + d of item 1 at (y, x) holds feature c of site (1, d, y, x).
    let [bt, z, y, xx] = grid.coords(*keys.last().unwrap());
    let j = 4 * grid.d + z;
    let at = ((bt * c * grid.d + j) * grid.h + y) * grid.w + xx;
    assert_eq!(p.read::<f32>(td)[at], x[(keys.len() - 1) * c + 4]);
}

// ---- a small backbone, end to end --------------------------------------------

/// Appends a conv with weights `krsc`, `bias` (uploaded later) and returns its output.
#[allow(clippy::too_many_arguments)]
fn chain_conv(
    b: &mut ProgramBuilder,
    uploads: &mut Vec<(TensorId, Vec<f32>)>,
    s: &SparseConvShape,
    in_cap: usize,
    set: &ActiveSet,
    nbr: TensorId,
    x: TensorId,
    residual: Option<TensorId>,
    (krsc, bias): (&[f32], &[f32]),
) -> TensorId {
    let (tw, tb) = (
        b.tensor("w", TAPS * s.cin * s.padded_cout()),
        b.tensor("b", s.cout),
    );
    let y = b.tensor("y", set.cap * s.cout);
    sparse_conv(b, s, in_cap, set, nbr, x, tw, tb, residual, y).unwrap();
    uploads.push((tw, pack_weights(s, krsc).unwrap()));
    uploads.push((tb, bias.to_vec()));
    y
}

#[test]
fn small_backbone_matches_the_chained_references() {
    let mut r = rng("small backbone");
    let vg = VoxelGrid::from_range([-1.6, -1.6, -0.9, 1.6, 1.6, 0.9], [0.2, 0.2, 0.3]);
    let grid = SparseGrid {
        batch: 3,
        d: vg.dims[2] + 1,
        h: vg.dims[1],
        w: vg.dims[0],
    };
    let items = clustered_points(&mut r, &vg, &[150, 40, 301]);
    let (c0, c1, c2) = (8, 12, 16);
    let mut weights = |cin: usize, cout: usize| {
        let scale = 1.0 / ((TAPS * cin) as f32).sqrt();
        let w: Vec<f32> = uniform(&mut r, cout * TAPS * cin)
            .iter()
            .map(|v| v * scale)
            .collect();
        (w, uniform(&mut r, cout))
    };
    let (w_in, w_down1, w_a, w_b, w_down2) = (
        weights(4, c0),
        weights(c0, c1),
        weights(c1, c1),
        weights(c1, c1),
        weights(c1, c2),
    );
    let shape = |cin, cout| SparseConvShape {
        cin,
        cout,
        relu: true,
    };
    // GPU: voxelize → subm 4→c0 → down c0→c1 → block (subm, subm + identity) → down c1→c2 → BEV.
    let slots = slots_for(&items);
    let mut b = ProgramBuilder::new(gpu());
    let mut up = Vec::new();
    let input = points_input(&mut b, grid.batch, slots);
    let vox = voxelize(&mut b, "s0", &vg, grid, 600, &input).unwrap();
    let s0 = vox.set;
    let t0 = subm_table(&mut b, "s0", &s0).unwrap();
    let x0 = chain_conv(
        &mut b,
        &mut up,
        &shape(4, c0),
        s0.cap,
        &s0,
        t0,
        vox.feat,
        None,
        (&w_in.0, &w_in.1),
    );
    let (s1, d1) = strided_set(&mut b, "s1", &s0, 2000).unwrap();
    let x1 = chain_conv(
        &mut b,
        &mut up,
        &shape(c0, c1),
        s0.cap,
        &s1,
        d1,
        x0,
        None,
        (&w_down1.0, &w_down1.1),
    );
    let t1 = subm_table(&mut b, "s1", &s1).unwrap();
    let a = chain_conv(
        &mut b,
        &mut up,
        &shape(c1, c1),
        s1.cap,
        &s1,
        t1,
        x1,
        None,
        (&w_a.0, &w_a.1),
    );
    let x2 = chain_conv(
        &mut b,
        &mut up,
        &shape(c1, c1),
        s1.cap,
        &s1,
        t1,
        a,
        Some(x1),
        (&w_b.0, &w_b.1),
    );
    let (s2, d2) = strided_set(&mut b, "s2", &s1, 1000).unwrap();
    let x3 = chain_conv(
        &mut b,
        &mut up,
        &shape(c1, c2),
        s1.cap,
        &s2,
        d2,
        x2,
        None,
        (&w_down2.0, &w_down2.1),
    );
    let bev = b.tensor("bev", s2.grid.keys() * c2);
    to_dense_bev(&mut b, &s2, c2, x3, bev).unwrap();
    for t in [s0.count, s1.count, s2.count, bev] {
        b.read_back(t);
    }
    let mut p = b.build().unwrap();
    let (pts, item) = points_data(slots, &items);
    p.write(input.pts, &pts).unwrap();
    p.write(input.item, &item).unwrap();
    for (t, v) in &up {
        p.write(*t, v).unwrap();
    }
    p.write(bev, &poison(s2.grid.keys() * c2)).unwrap();
    p.run().unwrap();
    // CPU: the same chain on the references.
    let v = voxelize_ref(&vg, grid, &items);
    let keys0: Vec<u32> = v.sites.keys().copied().collect();
    let sub = ConvKind::Submanifold;
    let y0 = sparse_conv_ref(&shape(4, c0), sub, &v, &keys0, &w_in.0, &w_in.1, None);
    let keys1 = strided_set_ref(&grid, &keys0);
    let st = ConvKind::Strided;
    let y1 = sparse_conv_ref(
        &shape(c0, c1),
        st,
        &y0,
        &keys1,
        &w_down1.0,
        &w_down1.1,
        None,
    );
    let ya = sparse_conv_ref(&shape(c1, c1), sub, &y1, &keys1, &w_a.0, &w_a.1, None);
    let y2 = sparse_conv_ref(&shape(c1, c1), sub, &ya, &keys1, &w_b.0, &w_b.1, Some(&y1));
    let keys2 = strided_set_ref(&grid.strided(), &keys1);
    let y3 = sparse_conv_ref(
        &shape(c1, c2),
        st,
        &y2,
        &keys2,
        &w_down2.0,
        &w_down2.1,
        None,
    );
    let counts = [keys0.len(), keys1.len(), keys2.len()].map(|n| n as u32);
    for (set, n) in [s0, s1, s2].iter().zip(counts) {
        assert_eq!(p.read::<u32>(set.count), &[n, n, 0, 0], "{:?}", set.grid);
    }
    assert_close(
        "backbone → BEV",
        p.read::<f32>(bev),
        &to_dense_bev_ref(&y3),
        TOL,
    );
}

#[test]
fn tens_of_thousands_of_points_in_one_voxel_cost_one_pass() {
    // 70,001 identical points (no-return points at the origin) in one voxel
    // of item 0, 30,011 points spread inside one voxel (a reflective sign)
    // of item 1, and a few random points: each pass is O(1) per point, so
    // this runs as fast as any other 100k points. The means must match the
    // f64 reference (MEAN_TOL) and be bitwise the same on a second run.
    let mut r = rng("dense voxel");
    let (vg, grid) = car_grid(2);
    let origin = vec![[0.01f32, -0.02, 0.03, 7.5]; 70_001];
    let sign: Vec<[f32; 4]> = (0..30_011)
        .map(|_| {
            [
                1.5 + r.random_range(0.001f32..0.074),
                -0.75 - r.random_range(0.001f32..0.074),
                0.3 + r.random_range(0.001f32..0.149),
                r.random_range(200.0f32..255.0),
            ]
        })
        .collect();
    let dense_cells = [vg.cell(&origin[0]), vg.cell(&sign[0])];
    let mut items = vec![origin, sign];
    for (item, extra) in items
        .iter_mut()
        .zip(clustered_points(&mut r, &vg, &[13, 29]))
    {
        item.extend(
            extra
                .into_iter()
                .filter(|p| !dense_cells.contains(&vg.cell(p))),
        );
    }
    let (mut p, v) = voxel_program(&vg, grid, 200, &items);
    p.run().unwrap();
    let reference = voxelize_ref(&vg, grid, &items);
    let n = reference.sites.len();
    assert_eq!(p.read::<u32>(v.set.count)[..3], [n as u32, n as u32, 0]);
    let feat = rows(&p, &v.set, v.feat, 4);
    assert_close("dense voxel means", &feat, &flatten(&reference), MEAN_TOL);
    let [x, y, z] = dense_cells[0].unwrap();
    let key = grid.key(0, z, y, x);
    let row = reference.sites.keys().position(|&k| k == key).unwrap();
    eprintln!("origin voxel mean {:?}", &feat[row * 4..row * 4 + 4]);
    for (j, want) in [0.01f32, -0.02, 0.03, 7.5].iter().enumerate() {
        let got = feat[row * 4 + j];
        assert!((got - want).abs() <= want.abs() * 2e-7, "{got} vs {want}");
    }
    p.run().unwrap();
    let again = rows(&p, &v.set, v.feat, 4);
    assert!(
        again
            .iter()
            .zip(&feat)
            .all(|(a, b)| a.to_bits() == b.to_bits()),
        "second run"
    );
}
