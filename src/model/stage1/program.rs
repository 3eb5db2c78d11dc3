//! One Stage 1 step for a batch of targets as a single GPU program:
//! crop both frames into each reference box, voxelize, sparse backbone,
//! BEV fuser and head, all in one compute pass and one submit; then the box
//! update on the host: c_new = c + R·(dx, dy, dz) (use_rot is false).

use super::backbone::{capacities, sparse_backbone};
use super::dense::dense_tail;
use super::load::Stage1Weights;
use crate::geometry::{Box3, PointCloud};
use crate::gpu::{Gpu, GpuError, Profile, Program, ProgramBuilder, TensorId};
use crate::ops::voxelize::{CropItem, CropShape, crop};
use glam::DVec3;

/// Voxels per batch item that the first stage is sized for.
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
    /// A cloud larger than the program's point capacity.
    #[error("a cloud of {points} points exceeds the capacity of {capacity}")]
    CloudTooLarge {
        /// Points in the cloud.
        points: usize,
        /// Points per cloud the program holds.
        capacity: usize,
    },
    /// A site capacity of the sparse backbone overflowed on the GPU.
    #[error("the sparse backbone overflowed a site capacity (stage {stage})")]
    Overflow {
        /// Stage index 0..4.
        stage: usize,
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
    /// Points per cloud it holds.
    pub max_points: usize,
    /// Input: previous cloud (first `max_points` rows) then current cloud, [2·max_points, 4].
    pub cloud: TensorId,
    /// Input: 2 × targets [`CropItem`]s (item 2t previous, 2t + 1 current frame).
    pub items: TensorId,
    /// Input: w, l, h of each reference box, [targets, 3].
    pub wlh: TensorId,
    /// Output: the head's 6 numbers per target, [targets, 6] (read back).
    pub out: TensorId,
    /// Output: crop counts per item and the crop overflow flag (read back).
    pub crop_counts: TensorId,
    /// Output: each sparse stage's counts, whose element 2 is its overflow flag (read back).
    pub stage_counts: Vec<TensorId>,
}

/// Appends a whole Stage 1 step to `b`, so it can share one compute pass
/// (and one submit) with other work of the frame, such as the IMM.
pub fn record_stage1(
    b: &mut ProgramBuilder,
    w: &Stage1Weights,
    targets: usize,
    max_points: usize,
) -> Result<Stage1Tensors, GpuError> {
    let cfg = &w.config;
    let cloud = b.tensor("clouds", 2 * max_points * 4);
    let items = b.tensor("crop items", 2 * targets * 16);
    let wlh = b.tensor("wlh", targets * 3);
    b.scope(Some("crop"));
    let shape = CropShape {
        batch: 2 * targets,
        pcap: max_points,
        cloud_points: 2 * max_points,
        range: cfg.point_cloud_range,
    };
    let cropped = crop(b, &shape, cloud, items)?;
    let backbone = sparse_backbone(
        b,
        cfg,
        &w.backbone,
        &cropped,
        capacities(cfg, 2 * targets, VOXELS_PER_ITEM),
    )?;
    let out = dense_tail(b, cfg, &w.dense, targets, backbone.bev, wlh)?;
    let stage_counts: Vec<TensorId> = backbone.sets.iter().map(|s| s.count).collect();
    for &t in [out, cropped.counts].iter().chain(&stage_counts) {
        b.read_back(t);
    }
    Ok(Stage1Tensors {
        targets,
        max_points,
        cloud,
        items,
        wlh,
        out,
        crop_counts: cropped.counts,
        stage_counts,
    })
}

impl Stage1Tensors {
    /// Uploads one step's inputs: both clouds and the reference boxes.
    pub fn write(
        &self,
        p: &Program,
        prev: &PointCloud,
        this: &PointCloud,
        refs: &[Box3],
    ) -> Result<(), Stage1Error> {
        if refs.len() > self.targets {
            return Err(Stage1Error::TooManyTargets {
                given: refs.len(),
                capacity: self.targets,
            });
        }
        for c in [prev, this] {
            if c.len() > self.max_points {
                return Err(Stage1Error::CloudTooLarge {
                    points: c.len(),
                    capacity: self.max_points,
                });
            }
        }
        let mut cloud = Vec::with_capacity(2 * self.max_points * 4);
        cloud.extend_from_slice(prev.as_flat());
        cloud.resize(self.max_points * 4, 0.0);
        cloud.extend_from_slice(this.as_flat());
        let mut items = Vec::with_capacity(2 * self.targets);
        let mut wlh = Vec::with_capacity(3 * self.targets);
        for t in 0..self.targets {
            // Unused slots repeat the last box; their outputs are dropped.
            let r = refs.get(t).or(refs.last()).copied().unwrap_or(Box3::new(
                DVec3::ZERO,
                DVec3::ONE,
                0.0,
            ));
            let (s, c) = r.yaw.sin_cos();
            let rot = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]];
            let center = r.center.to_array();
            items.push(CropItem::new(center, rot, 0, prev.len() as u32));
            items.push(CropItem::new(
                center,
                rot,
                self.max_points as u32,
                this.len() as u32,
            ));
            wlh.extend([r.size.x as f32, r.size.y as f32, r.size.z as f32]);
        }
        p.write(self.cloud, &cloud)?;
        p.write(self.items, &items)?;
        p.write(self.wlh, &wlh)?;
        Ok(())
    }

    /// Reads one step's results after the program ran: b_local per target.
    pub fn read(&self, p: &Program, refs: &[Box3]) -> Result<Vec<Stage1Output>, Stage1Error> {
        for (stage, &c) in self.stage_counts.iter().enumerate() {
            if p.read::<u32>(c)[2] != 0 {
                return Err(Stage1Error::Overflow { stage });
            }
        }
        let raw = p.read::<f32>(self.out);
        let counts = p.read::<u32>(self.crop_counts);
        Ok(refs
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

/// A compiled Stage 1 step for up to `targets` targets, on its own.
pub struct Stage1Program<'g> {
    program: Program<'g>,
    tensors: Stage1Tensors,
}

impl<'g> Stage1Program<'g> {
    /// Builds the program: all buffers, pipelines and weights are created here.
    pub fn new(
        gpu: &'g Gpu,
        w: &Stage1Weights,
        targets: usize,
        max_points: usize,
    ) -> Result<Self, GpuError> {
        let mut b = ProgramBuilder::new(gpu);
        let tensors = record_stage1(&mut b, w, targets, max_points)?;
        Ok(Self {
            program: b.build()?,
            tensors,
        })
    }

    /// Runs one step: `refs[t]` is target t's reference box (its previous
    /// output); both clouds are in the same frame as the boxes.
    pub fn run(
        &mut self,
        prev: &PointCloud,
        this: &PointCloud,
        refs: &[Box3],
    ) -> Result<Vec<Stage1Output>, Stage1Error> {
        self.tensors.write(&self.program, prev, this, refs)?;
        self.program.run()?;
        self.tensors.read(&self.program, refs)
    }
    /// GPU time per pass of the last step (crop, voxelize, sparse stages, conv_out, fuser, head).
    pub fn profile(&self) -> Option<&Profile> {
        self.program.profile()
    }

    /// Bytes of GPU memory the program holds.
    pub fn allocated_bytes(&self) -> u64 {
        self.program.allocated_bytes()
    }
}
