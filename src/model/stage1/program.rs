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

/// A compiled Stage 1 step for up to `targets` targets.
pub struct Stage1Program<'g> {
    program: Program<'g>,
    targets: usize,
    max_points: usize,
    cloud: TensorId,
    items: TensorId,
    wlh: TensorId,
    out: TensorId,
    crop_counts: TensorId,
    stage_counts: Vec<TensorId>,
}

impl<'g> Stage1Program<'g> {
    /// Builds the program: all buffers, pipelines and weights are created here.
    pub fn new(
        gpu: &'g Gpu,
        w: &Stage1Weights,
        targets: usize,
        max_points: usize,
    ) -> Result<Self, GpuError> {
        let cfg = &w.config;
        let mut b = ProgramBuilder::new(gpu);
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
        let cropped = crop(&mut b, &shape, cloud, items)?;
        let backbone = sparse_backbone(
            &mut b,
            cfg,
            &w.backbone,
            &cropped,
            capacities(cfg, 2 * targets, VOXELS_PER_ITEM),
        )?;
        let out = dense_tail(&mut b, cfg, &w.dense, targets, backbone.bev, wlh)?;
        let stage_counts: Vec<TensorId> = backbone.sets.iter().map(|s| s.count).collect();
        for &t in [out, cropped.counts].iter().chain(&stage_counts) {
            b.read_back(t);
        }
        let program = b.build()?;
        Ok(Self {
            program,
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

    /// Runs one step: `refs[t]` is target t's reference box (its previous
    /// output); both clouds are in the same frame as the boxes.
    pub fn run(
        &mut self,
        prev: &PointCloud,
        this: &PointCloud,
        refs: &[Box3],
    ) -> Result<Vec<Stage1Output>, Stage1Error> {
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
        self.program.write(self.cloud, &cloud)?;
        self.program.write(self.items, &items)?;
        self.program.write(self.wlh, &wlh)?;
        self.program.run()?;
        for (stage, &c) in self.stage_counts.iter().enumerate() {
            if self.program.read::<u32>(c)[2] != 0 {
                return Err(Stage1Error::Overflow { stage });
            }
        }
        let raw = self.program.read::<f32>(self.out);
        let counts = self.program.read::<u32>(self.crop_counts);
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

    /// GPU time per pass of the last step (crop, voxelize, sparse stages, conv_out, fuser, head).
    pub fn profile(&self) -> Option<&Profile> {
        self.program.profile()
    }

    /// Bytes of GPU memory the program holds.
    pub fn allocated_bytes(&self) -> u64 {
        self.program.allocated_bytes()
    }
}
