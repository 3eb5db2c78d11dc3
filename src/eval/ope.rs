//! The one-pass evaluation (OPE) loop: every tracklet is started from its
//! first-frame ground-truth box and then tracked without re-initialisation;
//! many tracklets run at once through the tracker's batch slots.

use super::SuccessPrecision;
use crate::data::{DataError, Tracklet};
use crate::geometry::{Box3, IouMode, PointCloud, center_distance, iou_3d};
use crate::model::trajtrack::fnv1a64;
use crate::tracker::{BatchTracker, Chosen, StepOutput};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// A box as [x, y, z, w, l, h, yaw], the layout of the results file.
pub fn box_record(b: &Box3) -> [f64; 7] {
    [
        b.center.x, b.center.y, b.center.z, b.size.x, b.size.y, b.size.z, b.yaw,
    ]
}

/// One evaluated frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FrameRecord {
    /// Index of the frame within its tracklet.
    pub frame: usize,
    /// Ground truth.
    pub gt: [f64; 7],
    /// The tracker's output.
    pub pred: [f64; 7],
    /// Its local estimate, where it has one.
    pub local: Option<[f64; 7]>,
    /// Its global estimate, where it has one.
    pub global: Option<[f64; 7]>,
    /// IoU(gt, pred), Open3DSOT protocol.
    pub iou: f64,
    /// Centre distance, m.
    pub dist: f64,
    /// Which estimate became `pred`.
    pub chosen: Chosen,
    /// The motion model's sampled (x, y) for the frame, if any.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub samples: Vec<[f64; 2]>,
}

/// All frames of one tracklet.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrackletRecord {
    /// Tracklet id (nuScenes instance token or KITTI "SSSS/track").
    pub id: String,
    /// Category name.
    pub category: String,
    /// Frame 0 first.
    pub frames: Vec<FrameRecord>,
}

/// What the evaluation drives: every [`BatchTracker`], which never sees
/// the ground truth after frame 0, and the `oracle` mode
/// ([`super::oracle::OracleTracker`]), the one tracker that reads it.
pub trait EvalTracker {
    /// The tracker's error type.
    type Error: std::error::Error + Send + Sync + 'static;

    /// A name for reports.
    fn label(&self) -> String;

    /// (Re)starts `slot` from a first-frame box and cloud (see
    /// [`BatchTracker::start`]).
    fn start(
        &mut self,
        slot: usize,
        key: u64,
        first: &Box3,
        cloud: &PointCloud,
    ) -> Result<(), Self::Error>;

    /// Advances each listed slot by one frame; `truth[i]` is input i's
    /// current ground-truth box. One output per input, in order.
    fn step(
        &mut self,
        inputs: &[(usize, &PointCloud)],
        truth: &[Box3],
    ) -> Result<Vec<StepOutput>, Self::Error>;
}

impl<T: BatchTracker> EvalTracker for T {
    type Error = T::Error;

    fn label(&self) -> String {
        BatchTracker::label(self)
    }

    fn start(
        &mut self,
        slot: usize,
        key: u64,
        first: &Box3,
        cloud: &PointCloud,
    ) -> Result<(), Self::Error> {
        BatchTracker::start(self, slot, key, first, cloud)
    }

    /// [`BatchTracker::step`]: the ground truth is not passed on.
    fn step(
        &mut self,
        inputs: &[(usize, &PointCloud)],
        _truth: &[Box3],
    ) -> Result<Vec<StepOutput>, Self::Error> {
        BatchTracker::step(self, inputs)
    }
}

/// Failure of an evaluation run.
#[derive(Debug, thiserror::Error)]
pub enum OpeError<E: std::error::Error + 'static> {
    /// A frame's cloud could not be loaded.
    #[error(transparent)]
    Data(#[from] DataError),
    /// The tracker failed.
    #[error("tracker: {0}")]
    Tracker(#[source] E),
}

fn record(frame: usize, gt: &Box3, out: &StepOutput) -> FrameRecord {
    FrameRecord {
        frame,
        gt: box_record(gt),
        pred: box_record(&out.pred),
        local: out.local.as_ref().map(box_record),
        global: out.global.as_ref().map(box_record),
        iou: iou_3d(gt, &out.pred, IouMode::Open3dSot),
        dist: center_distance(gt, &out.pred),
        chosen: out.chosen,
        samples: out.samples.clone(),
    }
}

/// A tracklet in progress in one slot.
struct Active {
    tracklet: usize,
    next: usize,
    record: TrackletRecord,
}

/// Runs OPE over `tracklets` with up to `batch` of them in flight, calling
/// `done` with each finished tracklet's record (in completion order) and
/// `progress` with the number of frames evaluated so far. Clouds are
/// released as soon as they are used, so memory stays bounded.
pub fn run_ope<T: EvalTracker>(
    tracker: &mut T,
    tracklets: &mut [Tracklet],
    batch: usize,
    mut done: impl FnMut(TrackletRecord),
    mut progress: impl FnMut(u64),
) -> Result<(), OpeError<T::Error>> {
    let batch = batch.max(1);
    let mut slots: Vec<Option<Active>> = (0..batch).map(|_| None).collect();
    let mut queue = 0..tracklets.len();
    let mut frames_done = 0u64;
    loop {
        // Fill free slots with new tracklets; frame 0 is the given box.
        for (slot, state) in slots.iter_mut().enumerate() {
            while state.is_none() {
                let Some(t) = queue.next() else { break };
                let tracklet = &mut tracklets[t];
                let Some(first) = tracklet.frames.first() else {
                    continue;
                };
                let gt = first.gt;
                let key = fnv1a64(tracklet.id.as_bytes());
                tracker
                    .start(slot, key, &gt, first.cloud()?)
                    .map_err(OpeError::Tracker)?;
                let init = StepOutput {
                    pred: gt,
                    local: None,
                    global: None,
                    chosen: Chosen::Init,
                    samples: Vec::new(),
                };
                let rec = TrackletRecord {
                    id: tracklet.id.clone(),
                    category: tracklet.category.name().to_string(),
                    frames: vec![record(0, &gt, &init)],
                };
                tracklet.frames[0].release_cloud();
                frames_done += 1;
                if tracklet.frames.len() == 1 {
                    done(rec);
                } else {
                    *state = Some(Active {
                        tracklet: t,
                        next: 1,
                        record: rec,
                    });
                }
            }
        }
        let work: Vec<(usize, usize, usize)> = slots
            .iter()
            .enumerate()
            .filter_map(|(s, a)| a.as_ref().map(|a| (s, a.tracklet, a.next)))
            .collect();
        if work.is_empty() {
            break;
        }
        let outputs = {
            let mut inputs = Vec::with_capacity(work.len());
            for &(slot, t, f) in &work {
                inputs.push((slot, tracklets[t].frames[f].cloud()?));
            }
            let truth: Vec<Box3> = work
                .iter()
                .map(|&(_, t, f)| tracklets[t].frames[f].gt)
                .collect();
            tracker.step(&inputs, &truth).map_err(OpeError::Tracker)?
        };
        for (&(slot, t, f), out) in work.iter().zip(&outputs) {
            let frame = &mut tracklets[t].frames[f];
            let active = slots[slot].as_mut().expect("slot in the work list");
            active.record.frames.push(record(f, &frame.gt, out));
            frame.release_cloud();
            active.next += 1;
            frames_done += 1;
            if active.next == tracklets[t].frames.len() {
                let finished = slots[slot].take().expect("active slot");
                done(finished.record);
            }
        }
        progress(frames_done);
    }
    Ok(())
}

/// Success/Precision per category, recomputed from per-frame records.
pub fn summarize<'a>(
    records: impl IntoIterator<Item = &'a TrackletRecord>,
) -> BTreeMap<String, SuccessPrecision> {
    let mut by_category: BTreeMap<String, SuccessPrecision> = BTreeMap::new();
    for r in records {
        let acc = by_category.entry(r.category.clone()).or_default();
        for f in &r.frames {
            acc.add(f.iou, f.dist);
        }
    }
    by_category
}
