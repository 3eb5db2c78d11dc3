//! One Stage 1 step for a batch of targets as a [`GpuStep`]: crop both
//! frames into each reference box, voxelize, sparse backbone, BEV fuser and
//! head, all in one compute pass and one submit; then the box update on
//! the host: c_new = c + R·(dx, dy, dz) (use_rot is false). On its own it
//! runs in a [`Standalone`] (see [`Standalone::run_clouds`]).

use super::backbone::{capacities, sparse_backbone};
use super::dense::dense_tail;
use super::load::Stage1Weights;
use crate::geometry::{Box3, PointCloud};
use crate::gpu::{GpuError, Program, ProgramBuilder, TensorId};
use crate::model::step::{GpuStep, Standalone};
use crate::ops::sweep::{SweepShape, SweepTensors, sweep_gather};
use crate::ops::voxelize::{CropItem, CropShape, Cropped, NONE, crop};
use glam::DVec3;

/// Voxels per crop (batch item) that the first stage is sized for unless
/// told otherwise; the sites of a step are shared by all its crops.
pub const VOXELS_PER_ITEM: usize = 4096;

/// What went wrong in a Stage 1 step.
#[derive(Debug, thiserror::Error)]
pub enum Stage1Error {
    /// The GPU failed or a tensor did not fit.
    #[error(transparent)]
    Gpu(#[from] GpuError),
    /// More reference boxes than the program was built for.
    #[error("{given} targets given, the program holds {capacity}")]
    TooManyTargets {
        /// Targets given.
        given: usize,
        /// Targets the program was built for.
        capacity: usize,
    },
    /// A step whose clouds need more rows than the program's point budget.
    #[error("the step's clouds need {points} point rows, the program holds {capacity}")]
    CloudTooLarge {
        /// Rows the step needs ([`point_rows`]).
        points: usize,
        /// Rows the program holds, shared by all targets and both frames.
        capacity: usize,
    },
    /// The crop items were out of order or outside the cloud (a bug of the
    /// upload, flagged by the GPU).
    #[error("the crop items overlap or lie outside the cloud buffer")]
    BadItems,
    /// A site capacity of the sparse backbone overflowed on the GPU.
    #[error("the sparse backbone overflowed a site capacity (stage {stage})")]
    Overflow {
        /// Stage index 0..4.
        stage: usize,
    },
    /// The sweep gather's items needed more rows than the program holds
    /// (flagged by the GPU); nothing ran on them.
    #[error("the sweep gather needed {rows} point rows, the program holds {capacity}")]
    SweepOverflow {
        /// Rows the items needed.
        rows: usize,
        /// Rows the program holds.
        capacity: usize,
    },
    /// More sweep rows than the program's sweeps buffer holds, a source
    /// outside the rows given, or one longer than `ops::sweep::MAX_SOURCE_ROWS`.
    #[error("{rows} sweep rows given (sources up to row {end}), the program holds {capacity}")]
    SweepTooLarge {
        /// Rows given.
        rows: usize,
        /// One past the last source row.
        end: usize,
        /// Rows the sweeps buffer holds.
        capacity: usize,
    },
}

/// Stage 1's output for one target.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Stage1Output {
    /// The proposed box b_local.
    pub local: Box3,
    /// The raw network output (dx, dy, dz, then the three unused sigma logits).
    pub raw: [f32; 6],
    /// Points of the previous and current frame inside each crop, before the
    /// empty-crop substitution.
    pub crop_points: [u32; 2],
}

/// The host-facing tensors of a recorded Stage 1 step.
#[derive(Clone, Debug)]
pub struct Stage1Tensors {
    /// Targets the step was recorded for.
    pub targets: usize,
    /// Point rows it holds, shared by every target and both frames.
    pub points: usize,
    /// Voxels per crop its site capacities are sized for ([`capacities`]).
    pub voxels_per_crop: usize,
    /// The point-cloud range of the weights' config (the crop's box).
    pub range: [f32; 6],
    /// Input: every item's points packed, [points, 4]; item i owns a
    /// contiguous run of rows, at least one.
    pub cloud: TensorId,
    /// Input: 2 × targets [`CropItem`]s (item 2t previous, 2t + 1 current frame).
    pub items: TensorId,
    /// Input: w, l, h of each reference box, [targets, 3].
    pub wlh: TensorId,
    /// Output: the head's 6 numbers per target, [targets, 6] (read back).
    pub out: TensorId,
    /// The crop's tensors; its `counts` (crop counts per item and the
    /// invalid-items flag) are read back.
    pub cropped: Cropped,
    /// The sweep gather in front of the crop, when recorded
    /// ([`Stage1Spec::sweep_rows`]); its flag is read back.
    pub sweep: Option<SweepTensors>,
    /// Rows of its sweeps buffer (0 without it).
    pub sweep_rows: usize,
    /// Output: each sparse stage's counts, whose element 2 is its overflow flag (read back).
    pub stage_counts: Vec<TensorId>,
}

/// What a Stage 1 step is recorded from: its weights and sizes. The step
/// holds `points` rows of points in all, which its targets share: one
/// dense crop may use nearly all of them (see [`point_rows`]); its site
/// capacities hold `voxels_per_crop` voxels per crop, also shared.
#[derive(Clone, Copy, Debug)]
pub struct Stage1Spec<'w> {
    /// The folded weights.
    pub weights: &'w Stage1Weights,
    /// Targets per step.
    pub targets: usize,
    /// Point rows, shared by every target and both frames.
    pub points: usize,
    /// Voxels per crop of the site capacities.
    pub voxels_per_crop: usize,
    /// Also read the crops back ([`Standalone::crops`]); the tracker's
    /// frame program does not.
    pub read_crops: bool,
    /// Rows of shared sweeps the step can gather its items from on the GPU
    /// (`ops::sweep`, [`Stage1Tensors::write_sweeps`]); 0: the host cuts
    /// and uploads every item's points ([`GpuStep::write`]).
    pub sweep_rows: usize,
}

impl<'w> Stage1Spec<'w> {
    /// A step for `targets` targets over `points` rows with
    /// [`VOXELS_PER_ITEM`] voxels per crop that reads its crops back: the
    /// stand-alone step of the tests and benches.
    pub fn new(weights: &'w Stage1Weights, targets: usize, points: usize) -> Self {
        Self {
            weights,
            targets,
            points,
            voxels_per_crop: VOXELS_PER_ITEM,
            read_crops: true,
            sweep_rows: 0,
        }
    }
}

/// One target's inputs to a Stage 1 step: its reference box, its search
/// box, and the points of the previous frame near the one and of the
/// current frame near the other (see [`near_box`]).
#[derive(Clone, Copy, Debug)]
pub struct Stage1Item<'a> {
    /// The reference box (the target's previous output): the previous
    /// frame is cropped around it, and its size is the `wlh` input.
    pub reference: Box3,
    /// The box the current frame is cropped around, and b_local's offset
    /// is relative to: the reference box itself in the paper, or moved
    /// ahead by a motion prior (`docs/deviations.md` §6).
    pub search: Box3,
    /// Previous-frame points, (x, y, z, intensity), in the same frame as the boxes.
    pub prev: &'a [[f32; 4]],
    /// Current-frame points.
    pub this: &'a [[f32; 4]],
}

/// Rows a step needs in a program for `targets` targets, given the point
/// counts of its crops (previous and current frame of each item, in turn):
/// each crop its points, at least one (the empty-crop point needs a slot),
/// and two rows per unused target.
pub fn point_rows(targets: usize, crops: &[usize]) -> usize {
    let used: usize = crops.iter().map(|&n| n.max(1)).sum();
    used + 2 * targets.saturating_sub(crops.len() / 2)
}

/// The points of `points` that can pass the crop of `reference` with
/// `range`: those within the range's farthest corner (in the xy plane,
/// plus 1 mm) of the box centre. A rotation keeps distances, so no point
/// the GPU's strict range test keeps is cut here; this only shrinks the
/// upload. Order is kept.
pub fn near_box(points: &[[f32; 4]], reference: &Box3, range: &[f32; 6]) -> Vec<[f32; 4]> {
    let r = cut_radius(range);
    let r2 = r * r;
    let (cx, cy) = (reference.center.x, reference.center.y);
    points
        .iter()
        .filter(|p| {
            let (dx, dy) = (f64::from(p[0]) - cx, f64::from(p[1]) - cy);
            dx * dx + dy * dy <= r2
        })
        .copied()
        .collect()
}

/// The radius of [`near_box`]'s disc for `range`: the range's farthest
/// corner in the xy plane, plus 1 mm.
pub fn cut_radius(range: &[f32; 6]) -> f64 {
    let rx = f64::from(range[0].abs().max(range[3].abs()));
    let ry = f64::from(range[1].abs().max(range[4].abs()));
    (rx * rx + ry * ry).sqrt() + 1e-3
}

/// Each target's points of two whole clouds shared by every target, cut
/// with [`near_box`] around its reference box: the [`Stage1Item`]s of one
/// step.
#[derive(Clone, Debug)]
pub struct CloudCuts {
    refs: Vec<Box3>,
    cuts: Vec<[Vec<[f32; 4]>; 2]>,
}

impl CloudCuts {
    /// Cuts `prev` and `this` around each of `refs` with `range`.
    pub fn new(range: &[f32; 6], prev: &PointCloud, this: &PointCloud, refs: &[Box3]) -> Self {
        let cuts = refs
            .iter()
            .map(|r| {
                [
                    near_box(prev.points(), r, range),
                    near_box(this.points(), r, range),
                ]
            })
            .collect();
        Self {
            refs: refs.to_vec(),
            cuts,
        }
    }

    /// One item per reference box, in order.
    pub fn items(&self) -> Vec<Stage1Item<'_>> {
        self.refs
            .iter()
            .zip(&self.cuts)
            .map(|(r, [a, b])| Stage1Item {
                reference: *r,
                search: *r,
                prev: a,
                this: b,
            })
            .collect()
    }
}

/// The boxes target t crops around, [reference, search]: `boxes[t]`, the
/// last pair for an unused target, a unit box at the origin when none is
/// given.
fn target_boxes(boxes: &[[Box3; 2]], t: usize) -> [Box3; 2] {
    let fallback = Box3::new(DVec3::ZERO, DVec3::ONE, 0.0);
    boxes
        .get(t)
        .or(boxes.last())
        .copied()
        .unwrap_or([fallback; 2])
}

/// The crop of `b`'s frame (its centre, and its yaw as a rotation about
/// +z), its rows not yet set.
pub fn crop_item(b: &Box3) -> CropItem {
    let (s, c) = b.yaw.sin_cos();
    let rot = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]];
    CropItem::new(b.center.to_array(), rot, 0, 0)
}

impl Stage1Tensors {
    /// The crop items of a step with `boxes` ([reference, search] per
    /// target), two per target, their rows not yet set: target t's
    /// previous frame crops around `boxes[t][0]`, its current frame around
    /// `boxes[t][1]`; an unused target around the last pair given (a unit
    /// box at the origin when none is).
    pub(super) fn crop_items(&self, boxes: &[[Box3; 2]]) -> Vec<CropItem> {
        (0..self.targets)
            .flat_map(|t| target_boxes(boxes, t).map(|b| crop_item(&b)))
            .collect()
    }

    /// Writes the w, l, h input of every target (that of its reference box).
    pub(super) fn write_boxes(&self, p: &Program, boxes: &[[Box3; 2]]) -> Result<(), Stage1Error> {
        let wlh: Vec<f32> = (0..self.targets)
            .flat_map(|t| {
                let [r, _] = target_boxes(boxes, t);
                [r.size.x as f32, r.size.y as f32, r.size.z as f32]
            })
            .collect();
        Ok(p.write(self.wlh, &wlh)?)
    }
}

impl GpuStep for Stage1Tensors {
    type Spec<'s> = Stage1Spec<'s>;
    type Input<'a> = &'a [Stage1Item<'a>];
    type Pending = Vec<Box3>;
    type Output = Vec<Stage1Output>;
    type Error = Stage1Error;

    /// Appends a whole Stage 1 step to `b`, so it can share one compute
    /// pass (and one submit) with other work of the frame, such as the IMM.
    fn record(b: &mut ProgramBuilder, spec: Stage1Spec<'_>) -> Result<Self, GpuError> {
        let Stage1Spec {
            weights: w,
            targets,
            points,
            voxels_per_crop,
            read_crops,
            sweep_rows,
        } = spec;
        let cfg = &w.config;
        let cloud = b.tensor("clouds", points * 4);
        let items = b.tensor("crop items", 2 * targets * CropItem::WORDS);
        let wlh = b.tensor("wlh", targets * 3);
        let sweep = if sweep_rows > 0 {
            b.scope(Some("sweep"));
            let s = SweepShape {
                items: 2 * targets,
                sweep_rows,
                cloud_points: points,
                radius: cut_radius(&cfg.point_cloud_range),
            };
            let t = sweep_gather(b, &s, cloud, items)?;
            b.read_back(t.flag);
            Some(t)
        } else {
            None
        };
        b.scope(Some("crop"));
        let shape = CropShape {
            batch: 2 * targets,
            cloud_points: points,
            range: cfg.point_cloud_range,
        };
        let cropped = crop(b, &shape, cloud, items)?;
        let backbone = sparse_backbone(
            b,
            cfg,
            &w.backbone,
            &cropped,
            capacities(cfg, 2 * targets, voxels_per_crop),
        )?;
        let out = dense_tail(b, cfg, &w.dense, targets, backbone.bev, wlh)?;
        let stage_counts: Vec<TensorId> = backbone.sets.iter().map(|s| s.count).collect();
        for &t in [out, cropped.counts].iter().chain(&stage_counts) {
            b.read_back(t);
        }
        if read_crops {
            b.read_back(cropped.pts);
            b.read_back(cropped.item);
        }
        Ok(Stage1Tensors {
            targets,
            points,
            voxels_per_crop,
            range: cfg.point_cloud_range,
            cloud,
            items,
            wlh,
            out,
            cropped,
            sweep,
            sweep_rows,
            stage_counts,
        })
    }

    /// Uploads one step's inputs, one [`Stage1Item`] per target; all
    /// frames together must fit the program's `points` ([`point_rows`]).
    /// Unused targets get empty crops; their outputs are dropped. Keeps
    /// the search boxes for [`read`](Self::read).
    fn write(&self, p: &Program, items: &[Stage1Item]) -> Result<Vec<Box3>, Stage1Error> {
        if items.len() > self.targets {
            return Err(Stage1Error::TooManyTargets {
                given: items.len(),
                capacity: self.targets,
            });
        }
        let crops: Vec<usize> = items
            .iter()
            .flat_map(|i| [i.prev.len(), i.this.len()])
            .collect();
        let rows = point_rows(self.targets, &crops);
        if rows > self.points {
            return Err(Stage1Error::CloudTooLarge {
                points: rows,
                capacity: self.points,
            });
        }
        let mut cloud: Vec<f32> = Vec::with_capacity(4 * rows);
        let mut crops: Vec<CropItem> = Vec::with_capacity(2 * self.targets);
        let boxes: Vec<[Box3; 2]> = items.iter().map(|i| [i.reference, i.search]).collect();
        for (t, crop) in self.crop_items(&boxes).chunks_exact(2).enumerate() {
            let item = items.get(t);
            for (frame, c) in [
                item.map_or(&[][..], |i| i.prev),
                item.map_or(&[][..], |i| i.this),
            ]
            .into_iter()
            .zip(crop)
            {
                let first = (cloud.len() / 4) as u32;
                cloud.extend(frame.iter().flatten());
                if frame.is_empty() {
                    // The empty-crop point's slot: a row 1 km above the box,
                    // outside any crop range (the sweep gather's too).
                    let [x, y, z] = c.center;
                    cloud.extend([x, y, z + 1.0e3, 0.0]);
                }
                let count = (cloud.len() / 4) as u32 - first;
                crops.push(CropItem { first, count, ..*c });
            }
        }
        p.write(self.cloud, &cloud)?;
        p.write(self.items, &crops)?;
        self.write_boxes(p, &boxes)?;
        if let Some(sweep) = &self.sweep {
            // The host packed the rows: the gather does nothing this frame.
            p.write(sweep.args, &[0u32, 2 * self.targets as u32, 1])?;
            p.write(sweep.flag, &[0u32, 0])?;
        }
        Ok(boxes.iter().map(|[_, search]| *search).collect())
    }

    /// Reads one step's results after the program ran: b_local per
    /// search box (the sweep gather's overflow first, then the sites').
    fn read(&self, p: &Program, searches: Vec<Box3>) -> Result<Vec<Stage1Output>, Stage1Error> {
        self.check_sweep(p)?;
        for (stage, &c) in self.stage_counts.iter().enumerate() {
            if p.read::<u32>(c)[2] != 0 {
                return Err(Stage1Error::Overflow { stage });
            }
        }
        let raw = p.read::<f32>(self.out);
        let counts = p.read::<u32>(self.cropped.counts);
        if counts[2 * self.targets] != 0 {
            return Err(Stage1Error::BadItems);
        }
        Ok(searches
            .iter()
            .enumerate()
            .map(|(t, r)| {
                let o: [f32; 6] = raw[6 * t..6 * t + 6].try_into().unwrap_or([0.0; 6]);
                let d = DVec3::new(o[0] as f64, o[1] as f64, o[2] as f64);
                Stage1Output {
                    local: r.offset(d, 0.0),
                    raw: o,
                    crop_points: [counts[2 * t], counts[2 * t + 1]],
                }
            })
            .collect())
    }
}

impl Standalone<'_, Stage1Tensors> {
    /// Runs one step from whole clouds shared by every target: `refs[t]` is
    /// target t's reference box (its previous output), both clouds are in
    /// the same frame as the boxes, and each target's points are cut with
    /// [`near_box`] first.
    pub fn run_clouds(
        &mut self,
        prev: &PointCloud,
        this: &PointCloud,
        refs: &[Box3],
    ) -> Result<Vec<Stage1Output>, Stage1Error> {
        let cuts = CloudCuts::new(&self.step().range, prev, this, refs);
        self.run(&cuts.items())
    }

    /// The last step's crops as Stage 1 saw them: per target, the kept
    /// points of the previous and of the current frame in the reference
    /// box's frame, in row order, after the empty-crop rule. Empty unless
    /// the step was recorded with [`Stage1Spec::read_crops`].
    pub fn crops(&self) -> Vec<[Vec<[f32; 4]>; 2]> {
        let (p, t) = (self.program(), self.step());
        let pts = p.read::<[f32; 4]>(t.cropped.pts);
        let item = p.read::<u32>(t.cropped.item);
        let mut out = vec![[Vec::new(), Vec::new()]; t.targets];
        for (p, &i) in pts.iter().zip(item) {
            if i != NONE && (i as usize) < 2 * t.targets {
                out[i as usize / 2][i as usize % 2].push(*p);
            }
        }
        out
    }
}
