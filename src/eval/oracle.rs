//! The `oracle` evaluation mode: the released code's refinement, which
//! picks among b_local and the IMM's samples with the current frame's
//! ground truth (docs/deviations.md §1). It exists only to compare with
//! the published numbers; every report of it says "oracle (uses ground
//! truth)". It is no [`crate::tracker::BatchTracker`]: only the
//! evaluation ([`EvalTracker`]) gives the ground truth, through the
//! engine's [`TrajTrackBatch::step_with`] seam.

use super::ope::EvalTracker;
use crate::geometry::{Box3, IouMode, PointCloud, iou_3d};
use crate::gpu::Gpu;
use crate::model::trajtrack::TrajTrackModel;
use crate::tracker::refine::{Decision, GlobalRule, global_box};
use crate::tracker::trajtrack::{TrackerError, TrajTrackBatch, TrajTrackConfig, step_output};
use crate::tracker::{Chosen, StepOutput};

/// The label of every oracle output and report.
const ORACLE_LABEL: &str = "oracle (uses ground truth)";

/// The released trigger: refine when IoU(GT, b_local) ≤ this.
const TRIGGER: f64 = 0.5;

/// Failure of the oracle.
#[derive(Debug, thiserror::Error)]
pub enum OracleError {
    /// The engine failed.
    #[error(transparent)]
    Tracker(#[from] TrackerError),
    /// Not one ground-truth box per input.
    #[error("{inputs} inputs but {truth} ground-truth boxes")]
    TruthCount {
        /// Inputs of the step.
        inputs: usize,
        /// Ground-truth boxes given.
        truth: usize,
    },
}

/// TrajTrack with the released code's ground-truth selection.
pub struct OracleTracker<'g> {
    engine: TrajTrackBatch<'g>,
}

impl<'g> OracleTracker<'g> {
    /// Builds the engine with K sampled trajectories per target.
    pub fn new(
        gpu: &'g Gpu,
        model: &TrajTrackModel,
        config: TrajTrackConfig,
    ) -> Result<Self, TrackerError> {
        let config = TrajTrackConfig {
            global_rule: GlobalRule::Mean,
            ..config
        };
        Ok(Self {
            engine: TrajTrackBatch::new(gpu, model, config)?,
        })
    }
}

/// The released selection for one frame: b_local unless IoU(GT, b_local)
/// ≤ 0.5, then the first maximum of IoU(GT, ·) over [b_local, sample boxes]
/// (each sample box is `template` moved to the sample's x, y).
fn oracle_choice(
    truth: &Box3,
    local: &Box3,
    template: &Box3,
    samples: &[[f64; 2]],
) -> (Box3, Chosen) {
    let score = |b: &Box3| iou_3d(truth, b, IouMode::Open3dSot);
    let mut best = (*local, Chosen::Local, score(local));
    if best.2 > TRIGGER {
        return (best.0, best.1);
    }
    for &s in samples {
        let b = global_box(template, s);
        let iou = score(&b);
        if iou > best.2 {
            best = (b, Chosen::Global, iou);
        }
    }
    (best.0, best.1)
}

impl EvalTracker for OracleTracker<'_> {
    type Error = OracleError;

    fn label(&self) -> String {
        ORACLE_LABEL.to_string()
    }

    fn start(
        &mut self,
        slot: usize,
        key: u64,
        first: &Box3,
        cloud: &PointCloud,
    ) -> Result<(), OracleError> {
        Ok(self.engine.start_slot(slot, key, first, cloud)?)
    }

    fn step(
        &mut self,
        inputs: &[(usize, &PointCloud)],
        truth: &[Box3],
    ) -> Result<Vec<StepOutput>, OracleError> {
        if truth.len() != inputs.len() {
            return Err(OracleError::TruthCount {
                inputs: inputs.len(),
                truth: truth.len(),
            });
        }
        let steps = self.engine.step_with(inputs, |i, p| {
            // b_global carries the previous output's z, size and yaw.
            let (pred, chosen) = oracle_choice(&truth[i], &p.local, &p.global, &p.samples);
            Decision {
                pred,
                chosen,
                iou_local_global: iou_3d(&p.local, &p.global, IouMode::Exact),
                local_weight: if chosen == Chosen::Local { 1.0 } else { 0.0 },
            }
        })?;
        Ok(steps.iter().map(|(p, d)| step_output(p, d)).collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec3;

    #[test]
    fn oracle_picks_the_best_box_against_the_truth_only_when_triggered() {
        let at = |x: f64| Box3::new(DVec3::new(x, 0.0, 0.0), DVec3::new(2.0, 4.0, 1.5), 0.0);
        let truth = at(0.0);
        // IoU(truth, local) = (4 − 1)/(4 + 1) = 0.6 > 0.5: no refinement.
        let (b, c) = oracle_choice(&truth, &at(1.0), &at(3.0), &[[0.0, 0.0]]);
        assert_eq!((b, c), (at(1.0), Chosen::Local));
        // IoU 2/6 ≤ 0.5: the sample at the truth wins; ties keep the first.
        let (b, c) = oracle_choice(
            &truth,
            &at(2.0),
            &at(3.0),
            &[[3.0, 0.0], [0.0, 0.0], [0.0, 0.0]],
        );
        assert_eq!((b, c), (at(0.0), Chosen::Global));
        let (b, c) = oracle_choice(&truth, &at(2.0), &at(3.0), &[[2.0, 0.0]]);
        assert_eq!((b, c), (at(2.0), Chosen::Local));
    }
}
