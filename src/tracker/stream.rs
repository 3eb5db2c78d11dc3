//! The streaming API a robot runs: targets added and removed by id, one
//! cloud per frame shared by all of them, one GPU submit per frame.
//!
//! ```no_run
//! use trajtrack::geometry::{Box3, PointCloud};
//! use trajtrack::gpu::Gpu;
//! use trajtrack::tracker::Tracker;
//! use trajtrack::model::trajtrack::TrajTrackModel;
//! use trajtrack::tracker::trajtrack::TrajTrackConfig;
//!
//! # fn sweep() -> PointCloud { PointCloud::default() }
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let gpu = Gpu::from_env()?;
//! let model = TrajTrackModel::load("assets/lite-car.safetensors")?;
//! let config = TrajTrackConfig { capacity: 8, ..Default::default() };
//! let mut tracker = Tracker::new(&gpu, &model, config)?;
//! let first = Box3::new([10.0, 2.0, 0.8].into(), [1.9, 4.5, 1.6].into(), 0.0);
//! tracker.add_target(1, first, &sweep())?;
//! loop {
//!     let frame = tracker.step(&sweep())?;
//!     for t in &frame.targets {
//!         println!("{}: {:?} ({:?})", t.id, t.pred.center, t.chosen);
//!     }
//! #   break;
//! }
//! # Ok(())
//! # }
//! ```

use super::Chosen;
use super::trajtrack::{StageTimings, TrackerError, TrajTrackBatch, TrajTrackConfig};
use crate::geometry::{Box3, PointCloud};
use crate::gpu::Gpu;
use crate::model::trajtrack::TrajTrackModel;

/// One target's result for one frame.
#[derive(Clone, Debug, PartialEq)]
pub struct TargetOutput {
    /// The caller's id of the target.
    pub id: u64,
    /// The final box.
    pub pred: Box3,
    /// b_local from Stage 1.
    pub local: Box3,
    /// b_global from the IMM.
    pub global: Box3,
    /// IoU(b_local, b_global), exact and centred.
    pub iou_local_global: f64,
    /// Which of the two became `pred`.
    pub chosen: Chosen,
    /// The IMM's sampled (x, y) for this frame.
    pub samples: Vec<[f64; 2]>,
    /// Previous- and current-frame points inside the target's crop.
    pub crop_points: [u32; 2],
    /// Points of the target's two crops dropped by the deterministic
    /// subsample, because the frame needed more point rows than the
    /// tracker's limit (`TrajTrackConfig::max_points`, capped by the adapter;
    /// 0 below it).
    pub subsampled: usize,
    /// The crop has been empty for `lost_after` frames in a row: the target
    /// probably left the sensor's range (it is still tracked until removed).
    pub lost: bool,
}

/// One frame's results.
#[derive(Clone, Debug, PartialEq)]
pub struct TrackerFrame {
    /// One output per target, in the order the targets were added.
    pub targets: Vec<TargetOutput>,
    /// NaN/Inf points the cloud dropped when it was built.
    pub dropped_points: usize,
    /// Whether the GPU cut every target's crops from the sweep (false: the
    /// host did, on lavapipe or because they needed more point rows than
    /// the tracker's program holds; the boxes are the same either way).
    pub cut_on_gpu: bool,
    /// Host and GPU time of the frame, shared by all targets (one submit).
    pub timings: StageTimings,
}

/// TrajTrack for a robot: only past and current frames are ever seen.
pub struct Tracker<'g> {
    engine: TrajTrackBatch<'g>,
    /// (slot, id) in the order the targets were added.
    targets: Vec<(usize, u64)>,
}

impl<'g> Tracker<'g> {
    /// Compiles the frame program for up to `config.capacity` targets.
    /// `config.refinement` is `paper` (the default) or `none`.
    pub fn new(
        gpu: &'g Gpu,
        model: &TrajTrackModel,
        config: TrajTrackConfig,
    ) -> Result<Self, TrackerError> {
        Ok(Self {
            engine: TrajTrackBatch::new(gpu, model, config)?,
            targets: Vec::new(),
        })
    }

    /// Starts tracking `id` from its box in the frame of `cloud`.
    pub fn add_target(
        &mut self,
        id: u64,
        first: Box3,
        cloud: &PointCloud,
    ) -> Result<(), TrackerError> {
        if self.targets.iter().any(|&(_, i)| i == id) {
            return Err(TrackerError::DuplicateTarget(id));
        }
        let capacity = self.engine.config().capacity;
        let slot = (0..capacity)
            .find(|s| self.targets.iter().all(|&(t, _)| t != *s))
            .ok_or(TrackerError::Full { capacity })?;
        self.engine.start_slot(slot, id, &first, cloud)?;
        self.targets.push((slot, id));
        Ok(())
    }

    /// Stops tracking `id`.
    pub fn remove_target(&mut self, id: u64) -> Result<(), TrackerError> {
        let i = self
            .targets
            .iter()
            .position(|&(_, t)| t == id)
            .ok_or(TrackerError::UnknownTarget(id))?;
        let (slot, _) = self.targets.remove(i);
        self.engine.clear_slot(slot);
        Ok(())
    }

    /// Ids of the tracked targets, in the order they were added.
    pub fn target_ids(&self) -> impl Iterator<Item = u64> + '_ {
        self.targets.iter().map(|&(_, id)| id)
    }

    /// Bytes of GPU memory the tracker holds.
    pub fn allocated_bytes(&self) -> u64 {
        self.engine.allocated_bytes()
    }

    /// Advances every target by one frame; the previous frame's points are
    /// kept by the tracker. With the `tiled` kernels (hardware adapters) the
    /// sweep is uploaded once and every target's crops are cut from it on
    /// the GPU ([`TrajTrackBatch::step_sweep`]); on lavapipe the host cuts
    /// them ([`TrajTrackBatch::prefers_sweep_cut`]); the boxes are the same.
    /// With no target, nothing runs.
    pub fn step(&mut self, cloud: &PointCloud) -> Result<TrackerFrame, TrackerError> {
        let mut outputs = Vec::with_capacity(self.targets.len());
        if !self.targets.is_empty() {
            let slots: Vec<usize> = self.targets.iter().map(|&(slot, _)| slot).collect();
            let results = if self.engine.prefers_sweep_cut() {
                self.engine.step_sweep(&slots, cloud)?
            } else {
                let inputs: Vec<(usize, &PointCloud)> = slots.iter().map(|&s| (s, cloud)).collect();
                self.engine.step_refined(&inputs)?
            };
            for (&(slot, id), (p, d)) in self.targets.iter().zip(results) {
                outputs.push(TargetOutput {
                    id,
                    pred: d.pred,
                    local: p.local,
                    global: p.global,
                    iou_local_global: d.iou_local_global,
                    chosen: d.chosen,
                    samples: p.samples,
                    crop_points: p.crop_points,
                    subsampled: p.subsampled,
                    lost: self.engine.is_lost(slot),
                });
            }
        }
        Ok(TrackerFrame {
            targets: outputs,
            dropped_points: cloud.dropped(),
            cut_on_gpu: !self.targets.is_empty() && self.engine.cut_on_gpu(),
            timings: self.engine.timings().clone(),
        })
    }
}
