//! TrajTrack on the GPU for a batch of independent targets in numbered
//! slots: the local proposer (Stage 1, see [`super::local`]) and the IMM of
//! every target recorded into one program, so a frame is one upload, one
//! compute pass, one submit and one read-back; the refinement runs on the
//! host in f64.

use std::collections::VecDeque;
use std::sync::Arc;
use std::time::Instant;

use super::local::{LocalProposer, LocalRead, LocalSizes};
use super::refine::{Decision, Evidence, GlobalRule, Refinement, decide, global_box, hold_within};
use super::search::SearchCentre;
use super::{BatchTracker, StepOutput};
use crate::geometry::{Box3, PointCloud};
use crate::gpu::{DispatchCounts, Gpu, GpuError, Program, ProgramBuilder};
use crate::model::imm::{
    ImmConfig, ImmError, ImmGpuTensors, ImmSpec, ImmTarget, ImmWeights, Latent,
};
use crate::model::stage1::load::Stage1Weights;
use crate::model::stage1::program::{Stage1Error, Stage1Item, near_box};
use crate::model::step::GpuStep;
/// The model and its weight-file fingerprint, re-exported where the tracker
/// used to define them.
pub use crate::model::trajtrack::{TrajTrackModel, fnv1a64};
use crate::ops::voxelize::MAX_SLOTS;
use crate::options::OptionValue;

mod sweep;

/// Largest cloud a frame may hold; larger ones are an error.
pub const MAX_CLOUD_POINTS: usize = 1 << 24;

/// What went wrong while tracking.
#[derive(Debug, thiserror::Error)]
pub enum TrackerError {
    /// Stage 1 failed on the GPU.
    #[error(transparent)]
    Stage1(#[from] Stage1Error),
    /// The IMM failed.
    #[error(transparent)]
    Imm(#[from] ImmError),
    /// The GPU failed.
    #[error(transparent)]
    Gpu(#[from] GpuError),
    /// No target with this id.
    #[error("unknown target id {0}")]
    UnknownTarget(u64),
    /// A target with this id is already tracked.
    #[error("target id {0} is already tracked")]
    DuplicateTarget(u64),
    /// A slot outside the tracker's capacity, or one not started.
    #[error("slot {slot} is not a running target (capacity {capacity})")]
    Slot {
        /// The slot asked for.
        slot: usize,
        /// Slots the tracker holds.
        capacity: usize,
    },
    /// Every slot is taken.
    #[error("the tracker is full ({capacity} targets)")]
    Full {
        /// Slots the tracker holds.
        capacity: usize,
    },
    /// An initial box with a non-finite field or a size that is not positive.
    #[error("invalid initial box {0:?}: every field must be finite and every size positive")]
    InvalidBox(Box3),
    /// A cloud with more points than [`MAX_CLOUD_POINTS`].
    #[error("a cloud of {points} points exceeds the limit of {limit}")]
    CloudTooLarge {
        /// Points in the cloud.
        points: usize,
        /// The limit.
        limit: usize,
    },
    /// [`TrajTrackBatch::commit_sweep`] before any
    /// [`TrajTrackBatch::propose_sweep`].
    #[error("commit_sweep needs a frame proposed from a shared sweep first")]
    NoSweep,
}

/// Settings of a [`TrajTrackBatch`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrajTrackConfig {
    /// How b_local and b_global become the output.
    pub refinement: Refinement,
    /// How the IMM's samples become one b_global.
    pub global_rule: GlobalRule,
    /// Targets in flight (the GPU batch).
    pub capacity: usize,
    /// Most point rows a frame's program may hold, shared by every target
    /// and both frames of each (the crops after the exact cut around the
    /// reference box, [`near_box`]). The program starts small and grows, in
    /// powers of two, to what a frame needs, up to this and the adapter's
    /// binding limits ([`TrajTrackBatch::point_limit`]). Only a frame that
    /// needs more is subsampled: every crop is cut to the largest common
    /// size that fits ([`fit_rows`], [`subsample`]) and the dropped points
    /// are counted in [`Proposal::subsampled`].
    pub max_points: usize,
    /// A target whose current crop is empty this many frames in a row is
    /// reported lost (it keeps being tracked until removed).
    pub lost_after: usize,
    /// The output's deadband, m: an output box (after the refinement) whose
    /// centre lies less than this from the reference box's (the last
    /// output) in the ground plane is replaced by the reference box itself
    /// ([`Proposal::decide`]). 0 (the paper) turns it off.
    pub deadband: f64,
    /// Where Stage 1 crops the current frame ([`SearchCentre`]); the
    /// paper's `Last` by default.
    pub search: SearchCentre,
}

impl TrajTrackConfig {
    /// The latent the IMM runs with: the global rule's, plus the K samples
    /// where the refinement weighs their spread (`Blend`).
    pub fn latent(&self) -> Latent<'static> {
        match self.global_rule.latent() {
            Latent::PriorMean if self.refinement.needs_samples() => Latent::PriorMeanAndSampled,
            latent => latent,
        }
    }
}

impl Default for TrajTrackConfig {
    fn default() -> Self {
        Self {
            refinement: Refinement::default(),
            global_rule: GlobalRule::default(),
            capacity: 1,
            max_points: MAX_SLOTS,
            lost_after: 5,
            deadband: 0.0,
            search: SearchCentre::Last,
        }
    }
}

/// Point rows the frame program holds before any frame asked for more.
const INITIAL_POINTS: usize = 1 << 14;

/// Keeps `max` of `points`, those at indices ⌊j·n/max⌋, j = 0..max (all of
/// them when they fit).
pub fn subsample(points: &[[f32; 4]], max: usize) -> Vec<[f32; 4]> {
    let n = points.len();
    if n <= max {
        return points.to_vec();
    }
    (0..max).map(|j| points[j * n / max]).collect()
}

/// The largest m with Σ min(nᵢ, m) ≤ `budget` over the crop sizes nᵢ, or
/// `None` when every crop fits whole.
pub fn fit_rows(sizes: &[usize], budget: usize) -> Option<usize> {
    if sizes.iter().sum::<usize>() <= budget {
        return None;
    }
    let mut sorted = sizes.to_vec();
    sorted.sort_unstable();
    let mut left = budget;
    for (i, &n) in sorted.iter().enumerate() {
        let rest = sorted.len() - i;
        if n * rest > left {
            return Some(left / rest);
        }
        left -= n;
    }
    None
}

/// Host and GPU time of the last frame, milliseconds.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StageTimings {
    /// Host: cutting, packing and uploading the inputs.
    pub upload_ms: f64,
    /// Submit to results on the host (recording, GPU work and read-back).
    pub gpu_ms: f64,
    /// Host, part of `gpu_ms`: recording the frame's pass and finishing it.
    pub record_ms: f64,
    /// Host, part of `gpu_ms`: the one `Queue::submit`.
    pub submit_ms: f64,
    /// Host: box update and refinement.
    pub fusion_ms: f64,
    /// GPU time per pass where the device writes timestamps
    /// ([`AdapterRequest::profile`](crate::gpu::AdapterRequest::profile)), µs: crop,
    /// voxelize, sparse stages, fuser, head, `imm.*`.
    pub passes: Vec<(String, f64)>,
}

/// What a frame needs of one slot besides its points: the reference box
/// (its last output), the search box, the IMM's input and which future
/// step is this frame.
#[derive(Clone, Debug)]
struct SlotFrame {
    reference: Box3,
    search: Box3,
    imm: ImmTarget,
    future: usize,
    history_outputs: usize,
}

/// Both estimates of one target for one frame, before the refinement.
#[derive(Clone, Debug, PartialEq)]
pub struct Proposal {
    /// The box Stage 1 cropped the previous frame around: the target's
    /// last output.
    pub reference: Box3,
    /// The box Stage 1 cropped the current frame around
    /// ([`TrajTrackConfig::search`]): the reference box in the paper.
    pub search: Box3,
    /// b_local from Stage 1.
    pub local: Box3,
    /// b_global under the configured rule.
    pub global: Box3,
    /// The IMM's sampled positions for this frame (one under `prior-mean`).
    pub samples: Vec<[f64; 2]>,
    /// Previous- and current-frame points inside the crop.
    pub crop_points: [u32; 2],
    /// Points of the previous and current crop dropped because the frame's
    /// crops needed more rows than [`TrajTrackBatch::point_limit`] (0 below it).
    pub subsampled: usize,
    /// Stage 1's raw σ logits for x and y (the head's outputs 3 and 4).
    pub sigma_logits: [f32; 2],
    /// Distinct outputs in the IMM's history (1 at frame 1, when it has
    /// seen no motion;
    /// [`crate::model::imm::HistoryWindow::distinct_outputs`]).
    pub history_outputs: usize,
}

impl Proposal {
    /// What the refinement may weigh: point count, Stage 1's σ, the
    /// samples' spread, the history's length.
    pub fn evidence(&self) -> Evidence {
        Evidence::new(
            self.crop_points[1],
            self.sigma_logits,
            &self.samples,
            self.history_outputs,
        )
    }

    /// `config`'s refinement applied to b_local and b_global, with the
    /// output held at the reference box where it lies within `config`'s
    /// deadband of it ([`TrajTrackConfig::deadband`], [`hold_within`]).
    pub fn decide(&self, config: &TrajTrackConfig) -> Decision {
        let mut d = decide(
            config.refinement,
            &self.local,
            &self.global,
            &self.evidence(),
        );
        d.pred = hold_within(d.pred, &self.reference, config.deadband);
        d
    }
}

/// One slot's state: its recent outputs and its previous frame's points.
#[derive(Clone, Debug)]
struct Slot {
    key: u64,
    /// The newest outputs, oldest first; `frames` outputs in all.
    history: VecDeque<Box3>,
    frames: usize,
    /// Previous-frame points near the last output (the next reference),
    /// whole: the point budget is applied frame by frame.
    prev: Prev,
    empty_streak: usize,
}

/// A slot's previous frame: the points the host cut near its last output,
/// or, after a frame fed from a shared sweep ([`TrajTrackBatch::step_sweep`]),
/// that whole sweep, shared by every slot of the frame and cut when used.
#[derive(Clone, Debug)]
enum Prev {
    Cut(Vec<[f32; 4]>),
    Sweep(Arc<Vec<[f32; 4]>>),
}

impl Prev {
    /// The points near `reference` (the slot's last output).
    fn near(&self, reference: &Box3, range: &[f32; 6]) -> Vec<[f32; 4]> {
        match self {
            Prev::Cut(points) => points.clone(),
            Prev::Sweep(sweep) => near_box(sweep, reference, range),
        }
    }
}

impl Slot {
    fn last(&self) -> Box3 {
        *self.history.back().expect("a slot holds its first box")
    }

    fn output(&self, frame: usize) -> Box3 {
        let first = self.frames - self.history.len();
        self.history[frame.saturating_sub(first).min(self.history.len() - 1)]
    }
}

/// TrajTrack for up to `capacity` targets at once, over the local proposer
/// `P` (Stage 1 unless told otherwise).
pub struct TrajTrackBatch<'g, P: LocalProposer = Stage1Weights> {
    gpu: &'g Gpu,
    /// Kept to rebuild the program when a frame needs more point rows or sites.
    local: P,
    imm_weights: ImmWeights,
    point_limit: usize,
    program: Program<'g>,
    local_tensors: P::Tensors,
    imm: ImmGpuTensors,
    imm_config: ImmConfig,
    range: [f32; 6],
    config: TrajTrackConfig,
    samples: usize,
    slots: Vec<Option<Slot>>,
    timings: StageTimings,
    /// Whether the last frame's crops were cut on the GPU from a shared sweep.
    cut_on_gpu: bool,
    /// The last shared sweep proposed from ([`TrajTrackBatch::propose_sweep`]),
    /// the previous frame of the slots committed with it.
    sweep: Option<Arc<Vec<[f32; 4]>>>,
}

impl<'g> TrajTrackBatch<'g> {
    /// Compiles the frame program for `config.capacity` targets: Stage 1 and
    /// the IMM of `model`.
    pub fn new(
        gpu: &'g Gpu,
        model: &TrajTrackModel,
        config: TrajTrackConfig,
    ) -> Result<Self, TrackerError> {
        Self::with_proposer(gpu, model.stage1.clone(), &model.imm, config)
    }
}

impl<'g, P: LocalProposer> TrajTrackBatch<'g, P> {
    /// Compiles the frame program for `config.capacity` targets: the local
    /// proposer `local` and the IMM of `imm`.
    pub fn with_proposer(
        gpu: &'g Gpu,
        local: P,
        imm: &ImmWeights,
        config: TrajTrackConfig,
    ) -> Result<Self, TrackerError> {
        let capacity = config.capacity.max(1);
        let imm_config = imm.config().clone();
        let samples = config.latent().sample_count(&imm_config);
        let limits = gpu.device.limits();
        let binding = limits
            .max_storage_buffer_binding_size
            .min(limits.max_buffer_size);
        // The largest per-point tensors hold 4 f32 (16 bytes) a row.
        let point_limit = config
            .max_points
            .min(MAX_SLOTS)
            .min(usize::try_from(binding / 16).unwrap_or(usize::MAX));
        if point_limit < 2 * capacity {
            return Err(Stage1Error::CloudTooLarge {
                points: 2 * capacity,
                capacity: point_limit,
            }
            .into());
        }
        let sizes = LocalSizes {
            points: INITIAL_POINTS.max(2 * capacity).min(point_limit),
            sites_per_crop: local.initial_sites(),
            sweep_rows: 0,
        };
        let (program, local_tensors, imm_tensors) =
            build_frame(gpu, &local, imm, (capacity, samples), sizes)?;
        Ok(Self {
            gpu,
            range: local.range(),
            local,
            imm_weights: imm.clone(),
            point_limit,
            program,
            local_tensors,
            imm: imm_tensors,
            imm_config,
            config: TrajTrackConfig { capacity, ..config },
            samples,
            slots: vec![None; capacity],
            timings: StageTimings::default(),
            cut_on_gpu: false,
            sweep: None,
        })
    }

    /// Most point rows a frame may hold, all targets and both frames
    /// together: `max_points`, [`MAX_SLOTS`] and the adapter's storage
    /// binding and buffer sizes (16 bytes a row), whichever is smallest.
    pub fn point_limit(&self) -> usize {
        self.point_limit
    }

    /// Point rows the frame program holds now (it grows up to
    /// [`point_limit`](Self::point_limit) as frames need).
    pub fn point_capacity(&self) -> usize {
        self.sizes().points
    }

    /// Voxels (sites) per crop the frame program's site capacities hold now
    /// (shared by all crops; doubled when a frame overflows them).
    pub fn voxels_per_crop(&self) -> usize {
        self.sizes().sites_per_crop
    }

    fn sizes(&self) -> LocalSizes {
        self.local.sizes(&self.local_tensors)
    }

    /// Rebuilds the frame program with room for `rows` point rows (the next
    /// power of two, within the limit) if it holds fewer.
    fn reserve_points(&mut self, rows: usize) -> Result<(), TrackerError> {
        let sizes = self.sizes();
        let points = rows.next_power_of_two().min(self.point_limit);
        if points <= sizes.points {
            return Ok(());
        }
        self.rebuild(LocalSizes { points, ..sizes })
    }

    /// Rebuilds the frame program with twice the sites per crop. False
    /// when no site capacity would grow (they are all the grid's size) or
    /// the larger program does not fit the adapter; the old one stays.
    fn grow_sites(&mut self) -> bool {
        let sizes = self.sizes();
        let sites_per_crop = 2 * sizes.sites_per_crop;
        let grows = self
            .local
            .sites_grow(self.config.capacity, sizes.sites_per_crop);
        grows
            && self
                .rebuild(LocalSizes {
                    sites_per_crop,
                    ..sizes
                })
                .is_ok()
    }

    fn rebuild(&mut self, sizes: LocalSizes) -> Result<(), TrackerError> {
        let (program, local, imm) = build_frame(
            self.gpu,
            &self.local,
            &self.imm_weights,
            (self.config.capacity, self.samples),
            sizes,
        )?;
        (self.program, self.local_tensors, self.imm) = (program, local, imm);
        Ok(())
    }

    /// The settings in force.
    pub fn config(&self) -> &TrajTrackConfig {
        &self.config
    }

    /// Timings of the last frame.
    pub fn timings(&self) -> &StageTimings {
        &self.timings
    }

    /// Whether the GPU cut the last frame's crops from its shared sweep
    /// ([`step_sweep`](Self::step_sweep)); false after a frame cut on the host.
    pub fn cut_on_gpu(&self) -> bool {
        self.cut_on_gpu
    }

    /// Bytes of GPU memory the frame program holds.
    pub fn allocated_bytes(&self) -> u64 {
        self.program.allocated_bytes()
    }

    /// What one frame records: dispatches, indirect ones, pipelines, wgpu's
    /// validation dispatches and timestamp writes (the frame program's
    /// [`Program::counts`]).
    pub fn dispatch_counts(&self) -> DispatchCounts {
        self.program.counts()
    }

    /// (Re)starts `slot` at `first` in the frame of `cloud`; `key` seeds the
    /// target's latent samples, so they do not depend on the slot or batch.
    pub fn start_slot(
        &mut self,
        slot: usize,
        key: u64,
        first: &Box3,
        cloud: &PointCloud,
    ) -> Result<(), TrackerError> {
        self.check_slot(slot, false)?;
        let valid = first.validated().is_ok() && first.size.min_element() > 0.0;
        if !valid {
            return Err(TrackerError::InvalidBox(*first));
        }
        check_cloud(cloud)?;
        let mut history = VecDeque::with_capacity(self.history_keep());
        history.push_back(*first);
        let prev = Prev::Cut(self.cut(cloud, first));
        self.slots[slot] = Some(Slot {
            key,
            history,
            frames: 1,
            prev,
            empty_streak: 0,
        });
        Ok(())
    }

    /// Frees `slot`.
    pub fn clear_slot(&mut self, slot: usize) {
        if let Some(s) = self.slots.get_mut(slot) {
            *s = None;
        }
    }

    /// Whether `slot`'s current crop has been empty for `lost_after` frames.
    pub fn is_lost(&self, slot: usize) -> bool {
        self.slots
            .get(slot)
            .and_then(Option::as_ref)
            .is_some_and(|s| s.empty_streak >= self.config.lost_after)
    }

    /// Outputs a slot must keep: the IMM window's span.
    fn history_keep(&self) -> usize {
        self.imm_config.history_len + self.imm_config.alignment.current_future_index + 1
    }

    /// The points of `cloud` near `reference` (exact cut, [`near_box`]).
    fn cut(&self, cloud: &PointCloud, reference: &Box3) -> Vec<[f32; 4]> {
        near_box(cloud.points(), reference, &self.range)
    }

    fn check_slot(&self, slot: usize, running: bool) -> Result<(), TrackerError> {
        let ok = slot < self.slots.len() && (!running || self.slots[slot].is_some());
        if ok {
            Ok(())
        } else {
            Err(TrackerError::Slot {
                slot,
                capacity: self.slots.len(),
            })
        }
    }

    /// Runs Stage 1 and the IMM for each listed slot on its current cloud:
    /// one GPU submit. Returns one proposal per input, in order; call
    /// [`TrajTrackBatch::commit`] for each before the next frame.
    pub fn propose(
        &mut self,
        inputs: &[(usize, &PointCloud)],
    ) -> Result<Vec<Proposal>, TrackerError> {
        let t0 = Instant::now();
        let mut frame = Vec::with_capacity(inputs.len());
        let mut currents = Vec::with_capacity(inputs.len());
        for &(slot, cloud) in inputs {
            check_cloud(cloud)?;
            let f = self.slot_frame(slot)?;
            currents.push(self.cut(cloud, &f.search));
            frame.push(f);
        }
        // Both crops of every input, whole: previous, current.
        let mut crops: Vec<Vec<[f32; 4]>> = Vec::with_capacity(2 * inputs.len());
        for (&(slot, _), this) in inputs.iter().zip(currents) {
            let s = self.slots[slot].as_ref().expect("checked");
            crops.push(s.prev.near(&s.last(), &self.range));
            crops.push(this);
        }
        let sizes: Vec<usize> = crops.iter().map(Vec::len).collect();
        let capacity = self.config.capacity;
        self.reserve_points(self.local.point_rows(capacity, &sizes))?;
        // Past the limit every crop is cut to a common size; the unused
        // targets' empty-crop rows come off the budget first.
        let budget = self.sizes().points - 2 * capacity.saturating_sub(inputs.len());
        let rows: Vec<usize> = sizes.iter().map(|&n| n.max(1)).collect();
        if let Some(m) = fit_rows(&rows, budget) {
            for c in crops.iter_mut().filter(|c| c.len() > m) {
                *c = subsample(c, m);
            }
        }
        let dropped: Vec<usize> = crops
            .chunks_exact(2)
            .zip(sizes.chunks_exact(2))
            .map(|(c, n)| n[0] + n[1] - c[0].len() - c[1].len())
            .collect();
        let items: Vec<Stage1Item> = frame
            .iter()
            .zip(crops.chunks_exact(2))
            .map(|(f, c)| Stage1Item {
                reference: f.reference,
                search: f.search,
                prev: &c[0],
                this: &c[1],
            })
            .collect();
        self.cut_on_gpu = false;
        let proposals = self.run_frame(t0, &frame, &dropped, |local, t, p| {
            local.write(t, p, &items)
        })?;
        Ok(proposals.expect("a frame cut on the host packs no sweep"))
    }

    /// What a frame needs of `slot` besides its points.
    fn slot_frame(&self, slot: usize) -> Result<SlotFrame, TrackerError> {
        self.check_slot(slot, true)?;
        let s = self.slots[slot].as_ref().expect("checked");
        let window = self.imm_config.window(s.frames).expect("frame ≥ 1");
        let history = window
            .frames
            .iter()
            .map(|&f| {
                let b = s.output(f);
                [b.center.x, b.center.y]
            })
            .collect();
        let before = s.history.len().checked_sub(2).map(|i| &s.history[i]);
        Ok(SlotFrame {
            reference: s.last(),
            search: self.config.search.search_box(&s.last(), before),
            imm: ImmTarget {
                history,
                heading: s.output(*window.frames.last().expect("history")).yaw,
                stream: s.key.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ s.frames as u64,
            },
            future: window.future_index,
            history_outputs: window.distinct_outputs(),
        })
    }

    /// Runs one frame whose local inputs `write_local` uploads: the IMM's
    /// inputs, one submit, and the proposals (`dropped`: each target's
    /// subsampled points). `None` when the sweep gather overflowed (the
    /// frame is to be cut on the host). `t0`: when the frame's host work began.
    fn run_frame(
        &mut self,
        t0: Instant,
        frame: &[SlotFrame],
        dropped: &[usize],
        write_local: impl Fn(&P, &P::Tensors, &Program) -> Result<P::Pending, TrackerError>,
    ) -> Result<Option<Vec<Proposal>>, TrackerError> {
        let latent = self.config.latent();
        let imm_targets: Vec<ImmTarget> = frame.iter().map(|f| f.imm.clone()).collect();
        // A frame with more voxels than the sites hold runs again on a
        // program with twice the voxels per crop, while that can grow.
        let (local, call, t1, t2) = loop {
            let pending = write_local(&self.local, &self.local_tensors, &self.program)?;
            let call = self.imm.write(&self.program, (&imm_targets, &latent))?;
            let t1 = Instant::now();
            self.program.run()?;
            let t2 = Instant::now();
            match self
                .local
                .read(&self.local_tensors, &self.program, pending)?
            {
                LocalRead::Overflow(_) if self.grow_sites() => continue,
                LocalRead::Overflow(e) => return Err(e),
                LocalRead::SweepOverflow => return Ok(None),
                LocalRead::Done(local) => break (local, call, t1, t2),
            }
        };
        let trajectories = self.imm.read(&self.program, call)?;
        let proposals = local
            .iter()
            .zip(&trajectories)
            .zip(frame.iter().zip(dropped))
            .map(|((s1, traj), (f, dropped))| {
                let positions: Vec<[f64; 2]> = (0..traj.samples)
                    .filter_map(|j| traj.position(j, f.future))
                    .collect();
                let (xy, samples) = self
                    .config
                    .global_rule
                    .global_and_samples(&latent, positions, &s1.local);
                Proposal {
                    reference: f.reference,
                    search: f.search,
                    local: s1.local,
                    global: global_box(&f.reference, xy),
                    samples,
                    crop_points: s1.crop_points,
                    subsampled: *dropped,
                    sigma_logits: s1.sigma_logits,
                    history_outputs: f.history_outputs,
                }
            })
            .collect();
        self.timings = StageTimings {
            upload_ms: (t1 - t0).as_secs_f64() * 1e3,
            gpu_ms: (t2 - t1).as_secs_f64() * 1e3,
            record_ms: self.program.last_run().record_ms,
            submit_ms: self.program.last_run().submit_ms,
            fusion_ms: t2.elapsed().as_secs_f64() * 1e3,
            passes: self
                .program
                .profile()
                .map(|p| p.passes.clone())
                .unwrap_or_default(),
        };
        Ok(Some(proposals))
    }

    /// Records `pred` as `slot`'s output for the frame of `current`, which
    /// becomes the slot's previous frame.
    pub fn commit(
        &mut self,
        slot: usize,
        pred: Box3,
        current: &PointCloud,
        current_points: u32,
    ) -> Result<(), TrackerError> {
        self.check_slot(slot, true)?;
        let prev = Prev::Cut(self.cut(current, &pred));
        self.record_output(slot, pred, prev, current_points);
        Ok(())
    }

    /// Appends `pred` to `slot`'s outputs with `prev` its new previous frame.
    fn record_output(&mut self, slot: usize, pred: Box3, prev: Prev, current_points: u32) {
        let keep = self.history_keep();
        let s = self.slots[slot].as_mut().expect("checked");
        s.history.push_back(pred);
        while s.history.len() > keep {
            s.history.pop_front();
        }
        s.frames += 1;
        s.prev = prev;
        s.empty_streak = if current_points == 0 {
            s.empty_streak + 1
        } else {
            0
        };
    }

    /// [`step_with`](Self::step_with) the configured refinement.
    pub fn step_refined(
        &mut self,
        inputs: &[(usize, &PointCloud)],
    ) -> Result<Vec<(Proposal, Decision)>, TrackerError> {
        let config = self.config;
        self.step_with(inputs, |_, p| p.decide(&config))
    }

    /// One frame: [`propose`](Self::propose), then for each input `decide`
    /// (given the input's index and its proposal) picks the output, which
    /// is [`commit`](Self::commit)ted.
    pub fn step_with(
        &mut self,
        inputs: &[(usize, &PointCloud)],
        mut decide: impl FnMut(usize, &Proposal) -> Decision,
    ) -> Result<Vec<(Proposal, Decision)>, TrackerError> {
        let proposals = self.propose(inputs)?;
        let t = Instant::now();
        let mut out = Vec::with_capacity(inputs.len());
        for (i, (p, &(slot, cloud))) in proposals.into_iter().zip(inputs).enumerate() {
            let d = decide(i, &p);
            self.commit(slot, d.pred, cloud, p.crop_points[1])?;
            out.push((p, d));
        }
        self.timings.fusion_ms += t.elapsed().as_secs_f64() * 1e3;
        Ok(out)
    }
}

fn check_cloud(cloud: &PointCloud) -> Result<(), TrackerError> {
    if cloud.len() > MAX_CLOUD_POINTS {
        return Err(TrackerError::CloudTooLarge {
            points: cloud.len(),
            limit: MAX_CLOUD_POINTS,
        });
    }
    Ok(())
}

/// The output record of one refined proposal.
pub fn step_output(p: &Proposal, d: &Decision) -> StepOutput {
    StepOutput {
        pred: d.pred,
        local: Some(p.local),
        global: Some(p.global),
        chosen: d.chosen,
        samples: p.samples.clone(),
    }
}

impl<P: LocalProposer> BatchTracker for TrajTrackBatch<'_, P> {
    type Error = TrackerError;

    fn label(&self) -> String {
        let deadband = self.config.deadband;
        let mut gate = if deadband > 0.0 {
            format!(" + deadband {deadband} m")
        } else {
            String::new()
        };
        if self.config.search != SearchCentre::Last {
            gate.push_str(&format!(" + search {}", self.config.search));
        }
        let rule = match self.config.refinement {
            Refinement::Paper { lambda } => {
                format!(
                    "trajtrack paper (lambda {lambda}, {})",
                    self.config.global_rule.value_name()
                )
            }
            Refinement::None => "trajtrack none (Stage 1 only)".to_string(),
            Refinement::Blend(b) => format!(
                "trajtrack blend (sigma x{}, points {}, floor {} m, spread x{}, {})",
                b.local_scale,
                b.points_half,
                b.global_floor,
                b.spread_scale,
                self.config.global_rule.value_name()
            ),
        };
        format!("{rule}{gate}")
    }

    fn start(
        &mut self,
        slot: usize,
        key: u64,
        first: &Box3,
        cloud: &PointCloud,
    ) -> Result<(), TrackerError> {
        self.start_slot(slot, key, first, cloud)
    }

    fn step(&mut self, inputs: &[(usize, &PointCloud)]) -> Result<Vec<StepOutput>, TrackerError> {
        Ok(self
            .step_refined(inputs)?
            .iter()
            .map(|(p, d)| step_output(p, d))
            .collect())
    }
}

/// The frame program: the IMM with `samples`, then the local proposer for
/// `capacity` targets of `sizes`, in one compute pass. No data flows
/// between the two within a frame (the IMM reads the history the host
/// writes, which ends before this frame), so wgpu puts no barrier between
/// them; recorded first, the IMM (one dispatch with the `tiled` kernels)
/// need not wait behind Stage 1's chain of dependent dispatches.
fn build_frame<'g, P: LocalProposer>(
    gpu: &'g Gpu,
    local: &P,
    imm: &ImmWeights,
    (capacity, samples): (usize, usize),
    sizes: LocalSizes,
) -> Result<(Program<'g>, P::Tensors, ImmGpuTensors), TrackerError> {
    let mut b = ProgramBuilder::new(gpu);
    let imm = ImmGpuTensors::record(
        &mut b,
        ImmSpec {
            weights: imm,
            targets: capacity,
            samples,
        },
    )?;
    let local = local.record(&mut b, capacity, sizes)?;
    Ok((b.build()?, local, imm))
}
