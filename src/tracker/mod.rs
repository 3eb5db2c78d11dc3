//! Trackers that follow objects through LiDAR frames.
//!
//! [`BatchTracker`] is what the evaluation drives: several independent
//! targets (slots) advanced in lockstep, one batch per frame. Only past and
//! current frames are ever given to a tracker, and never a ground-truth box
//! after the first frame.

pub mod kalman;
pub mod local;
pub mod refine;
pub mod search;
mod stream;
pub mod trajtrack;
pub mod zero;

pub use stream::{TargetOutput, Tracker, TrackerFrame};

use crate::geometry::{Box3, PointCloud};
use thiserror::Error;

/// Which estimate a tracker output for a frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Chosen {
    /// Frame 0: the given initial box.
    Init,
    /// The local (measurement-driven) estimate.
    Local,
    /// The global (motion-model) estimate.
    Global,
}

/// One target's result for one frame.
#[derive(Clone, Debug, PartialEq)]
pub struct StepOutput {
    /// The tracker's final box.
    pub pred: Box3,
    /// The local estimate (Stage 1 for TrajTrack, the filtered
    /// measurement for the Kalman baseline).
    pub local: Option<Box3>,
    /// The global, motion-model estimate, where the tracker has one.
    pub global: Option<Box3>,
    /// Which of the two became `pred`.
    pub chosen: Chosen,
    /// The motion model's sampled (x, y) for this frame, if it has any.
    pub samples: Vec<[f64; 2]>,
}

/// Independent targets in numbered slots, advanced together.
pub trait BatchTracker {
    /// The tracker's error type.
    type Error: std::error::Error + Send + Sync + 'static;

    /// A name for reports, e.g. `kalman`.
    fn label(&self) -> String;

    /// (Re)starts `slot` from a first-frame box and cloud, dropping
    /// whatever the slot tracked before. `key` identifies the target (e.g. a
    /// hash of its tracklet id): anything random about a target derives from
    /// it, never from the slot, so results do not depend on the batch.
    fn start(
        &mut self,
        slot: usize,
        key: u64,
        first: &Box3,
        cloud: &PointCloud,
    ) -> Result<(), Self::Error>;

    /// Advances each listed slot by one frame with its current cloud;
    /// returns one output per input, in order.
    fn step(&mut self, inputs: &[(usize, &PointCloud)]) -> Result<Vec<StepOutput>, Self::Error>;
}

/// A slot was stepped before it was started.
#[derive(Debug, Error)]
#[error("slot {0} is not tracking a target")]
pub struct UnknownSlot(pub usize);

/// Per-slot state of a host-side tracker (the Kalman and zero-motion
/// baselines): `None` until a slot is started.
#[derive(Clone, Debug)]
struct Slots<T>(Vec<Option<T>>);

impl<T> Default for Slots<T> {
    fn default() -> Self {
        Self(Vec::new())
    }
}

impl<T: Clone> Slots<T> {
    /// (Re)starts `slot` with `state`, growing the table as needed.
    fn start(&mut self, slot: usize, state: T) {
        if self.0.len() <= slot {
            self.0.resize(slot + 1, None);
        }
        self.0[slot] = Some(state);
    }

    /// The state of a started slot.
    fn get_mut(&mut self, slot: usize) -> Result<&mut T, UnknownSlot> {
        self.0
            .get_mut(slot)
            .and_then(Option::as_mut)
            .ok_or(UnknownSlot(slot))
    }
}
