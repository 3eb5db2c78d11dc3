//! The local proposer of a TrajTrack frame: the base tracker whose b_local
//! the IMM's b_global refines, recorded into the frame's program.
//! [`TrajTrackBatch`](super::trajtrack::TrajTrackBatch) is generic over it;
//! Stage 1 (P2P-voxel, [`Stage1Weights`]) is the one implementation, and
//! another base tracker (the paper's generalizability table runs M²-Track
//! and BAT) is a new module implementing [`LocalProposer`], not an edit of
//! the engine.

use super::trajtrack::TrackerError;
use crate::geometry::Box3;
use crate::gpu::{GpuError, Program, ProgramBuilder};
use crate::model::stage1::backbone::capacities;
use crate::model::stage1::load::Stage1Weights;
use crate::model::stage1::program::{
    Stage1Error, Stage1Item, Stage1Spec, Stage1Tensors, VOXELS_PER_ITEM, point_rows,
};
use crate::model::stage1::sweep::SweepItem;
use crate::model::step::GpuStep;

/// Sizes a local step is recorded for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LocalSizes {
    /// Point rows, shared by every target and both frames.
    pub points: usize,
    /// The proposer's site capacity per crop (Stage 1: voxels per crop),
    /// shared by the batch.
    pub sites_per_crop: usize,
    /// Rows of shared sweeps the step gathers its crops from on the GPU
    /// ([`LocalProposer::write_sweeps`]); 0: host cuts only.
    pub sweep_rows: usize,
}

/// b_local of one target and what the refinement may weigh of it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LocalProposal {
    /// The proposed box.
    pub local: Box3,
    /// The proposer's raw σ logits for x and y (Stage 1: head outputs 3, 4).
    pub sigma_logits: [f32; 2],
    /// Previous- and current-frame points inside the crop.
    pub crop_points: [u32; 2],
}

/// What reading a local step gave.
#[derive(Debug)]
pub enum LocalRead {
    /// One proposal per item written.
    Done(Vec<LocalProposal>),
    /// A site capacity overflowed: the step is to run again with more
    /// sites per crop ([`LocalProposer::sites_grow`]), else this error.
    Overflow(TrackerError),
    /// The sweep gather needed more point rows than the step holds: nothing
    /// ran on its crops; the frame is to be cut on the host.
    SweepOverflow,
}

/// A base tracker proposing b_local from the previous and current crop of
/// each target, recorded into the frame program.
pub trait LocalProposer: Clone {
    /// The recorded step.
    type Tensors;
    /// What [`write`](Self::write) keeps for [`read`](Self::read).
    type Pending;

    /// The crop range around each reference box ([`near_box`] cuts with it).
    ///
    /// [`near_box`]: crate::model::stage1::program::near_box
    fn range(&self) -> [f32; 6];

    /// Sites per crop of the first program.
    fn initial_sites(&self) -> usize;

    /// Point rows a step of `targets` targets needs for crops of these
    /// sizes (previous and current frame of each item, in turn).
    fn point_rows(&self, targets: usize, crops: &[usize]) -> usize;

    /// Appends the step for `targets` targets of `sizes` to `b`.
    fn record(
        &self,
        b: &mut ProgramBuilder,
        targets: usize,
        sizes: LocalSizes,
    ) -> Result<Self::Tensors, GpuError>;

    /// The sizes `t` was recorded for.
    fn sizes(&self, t: &Self::Tensors) -> LocalSizes;

    /// Whether twice `sites_per_crop` sites would hold more for `targets`.
    fn sites_grow(&self, targets: usize, sites_per_crop: usize) -> bool;

    /// Uploads one frame's items.
    fn write(
        &self,
        t: &Self::Tensors,
        p: &Program,
        items: &[Stage1Item],
    ) -> Result<Self::Pending, TrackerError>;

    /// Uploads one frame's shared sweeps and each item's source rows, for
    /// the GPU to cut (a step recorded with `sweep_rows` room for them).
    fn write_sweeps(
        &self,
        t: &Self::Tensors,
        p: &Program,
        sweeps: &[[f32; 4]],
        items: &[SweepItem],
    ) -> Result<Self::Pending, TrackerError>;

    /// Reads one frame's proposals after the program ran.
    fn read(
        &self,
        t: &Self::Tensors,
        p: &Program,
        pending: Self::Pending,
    ) -> Result<LocalRead, TrackerError>;
}

/// Stage 1 (P2P-voxel) as the local proposer.
impl LocalProposer for Stage1Weights {
    type Tensors = Stage1Tensors;
    type Pending = Vec<Box3>;

    fn range(&self) -> [f32; 6] {
        self.config.point_cloud_range
    }

    fn initial_sites(&self) -> usize {
        VOXELS_PER_ITEM
    }

    fn point_rows(&self, targets: usize, crops: &[usize]) -> usize {
        point_rows(targets, crops)
    }

    fn record(
        &self,
        b: &mut ProgramBuilder,
        targets: usize,
        sizes: LocalSizes,
    ) -> Result<Stage1Tensors, GpuError> {
        let spec = Stage1Spec {
            weights: self,
            targets,
            points: sizes.points,
            voxels_per_crop: sizes.sites_per_crop,
            read_crops: false,
            sweep_rows: sizes.sweep_rows,
        };
        Stage1Tensors::record(b, spec)
    }

    fn sizes(&self, t: &Stage1Tensors) -> LocalSizes {
        LocalSizes {
            points: t.points,
            sites_per_crop: t.voxels_per_crop,
            sweep_rows: t.sweep_rows,
        }
    }

    fn sites_grow(&self, targets: usize, sites_per_crop: usize) -> bool {
        let (cfg, batch) = (&self.config, 2 * targets);
        capacities(cfg, batch, 2 * sites_per_crop) != capacities(cfg, batch, sites_per_crop)
    }

    fn write(
        &self,
        t: &Stage1Tensors,
        p: &Program,
        items: &[Stage1Item],
    ) -> Result<Vec<Box3>, TrackerError> {
        Ok(t.write(p, items)?)
    }

    fn write_sweeps(
        &self,
        t: &Stage1Tensors,
        p: &Program,
        sweeps: &[[f32; 4]],
        items: &[SweepItem],
    ) -> Result<Vec<Box3>, TrackerError> {
        Ok(t.write_sweeps(p, sweeps, items)?)
    }

    fn read(
        &self,
        t: &Stage1Tensors,
        p: &Program,
        refs: Vec<Box3>,
    ) -> Result<LocalRead, TrackerError> {
        match t.read(p, refs) {
            Err(e @ Stage1Error::Overflow { .. }) => Ok(LocalRead::Overflow(e.into())),
            Err(Stage1Error::SweepOverflow { .. }) => Ok(LocalRead::SweepOverflow),
            out => Ok(LocalRead::Done(
                out?.iter()
                    .map(|o| LocalProposal {
                        local: o.local,
                        sigma_logits: [o.raw[3], o.raw[4]],
                        crop_points: o.crop_points,
                    })
                    .collect(),
            )),
        }
    }
}
