//! Trajectory-guided refinement (the paper's rule, no ground truth): how
//! the IMM's K samples become one b_global, and how b_local and b_global
//! become the output box.

use super::Chosen;
use crate::geometry::{Box3, IouMode, iou_3d};
use crate::model::imm::Latent;

/// How b_local and b_global become the output box.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Refinement {
    /// The paper's rule: keep b_local if IoU(b_local, b_global) ≥ `lambda`
    /// (exact, centred 3D IoU), otherwise output b_global. A frame whose
    /// current crop holds no point also outputs b_global: Stage 1 then sees
    /// only the zero point, and the IMM carries the track.
    Paper {
        /// The IoU threshold λ (the paper's 0.5).
        lambda: f64,
    },
    /// Stage 1 alone (b_local always): the baseline of the paper's tables.
    None,
}

impl Default for Refinement {
    fn default() -> Self {
        Refinement::Paper { lambda: 0.5 }
    }
}

/// How one b_global is formed from the IMM's samples for the current frame.
#[derive(
    Clone,
    Copy,
    Debug,
    Default,
    PartialEq,
    Eq,
    serde::Serialize,
    serde::Deserialize,
    clap::ValueEnum,
)]
#[serde(rename_all = "kebab-case")]
pub enum GlobalRule {
    /// The mean of the K sampled positions.
    Mean,
    /// The sampled position nearest b_local's centre.
    NearestLocal,
    /// One trajectory decoded from the prior mean (z = μ).
    #[default]
    PriorMean,
}

impl GlobalRule {
    /// Every rule, for measurements.
    pub const ALL: [GlobalRule; 3] = [
        GlobalRule::Mean,
        GlobalRule::NearestLocal,
        GlobalRule::PriorMean,
    ];

    /// The latent the IMM must be run with for this rule.
    pub fn latent(&self) -> Latent<'static> {
        match self {
            GlobalRule::PriorMean => Latent::PriorMean,
            GlobalRule::Mean | GlobalRule::NearestLocal => Latent::Sampled,
        }
    }

    /// The rule's name on the command line.
    pub fn name(&self) -> &'static str {
        match self {
            GlobalRule::Mean => "mean",
            GlobalRule::NearestLocal => "nearest-local",
            GlobalRule::PriorMean => "prior-mean",
        }
    }

    /// One (x, y) from the sampled positions (at least one).
    pub fn pick(&self, samples: &[[f64; 2]], local: &Box3) -> [f64; 2] {
        match self {
            GlobalRule::Mean | GlobalRule::PriorMean => {
                let n = samples.len().max(1) as f64;
                let (x, y) = samples
                    .iter()
                    .fold((0.0, 0.0), |(x, y), s| (x + s[0], y + s[1]));
                [x / n, y / n]
            }
            GlobalRule::NearestLocal => {
                let d = |s: &[f64; 2]| (s[0] - local.center.x).hypot(s[1] - local.center.y);
                samples
                    .iter()
                    .copied()
                    .min_by(|a, b| d(a).total_cmp(&d(b)))
                    .unwrap_or([local.center.x, local.center.y])
            }
        }
    }
}

/// The box at (x, y) with the template's z, size and yaw (the template is
/// the previous output box).
pub fn global_box(template: &Box3, xy: [f64; 2]) -> Box3 {
    let mut b = *template;
    b.center.x = xy[0];
    b.center.y = xy[1];
    b
}

/// The refinement's decision for one target and frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Decision {
    /// The output box.
    pub pred: Box3,
    /// Which estimate it is.
    pub chosen: Chosen,
    /// IoU(b_local, b_global), exact and centred.
    pub iou_local_global: f64,
}

/// Applies `refinement` to one target's estimates; `current_points` is the
/// number of current-frame points inside its crop.
pub fn decide(
    refinement: Refinement,
    local: &Box3,
    global: &Box3,
    current_points: u32,
) -> Decision {
    let iou = iou_3d(local, global, IouMode::Exact);
    let keep_local = match refinement {
        Refinement::None => true,
        Refinement::Paper { lambda } => current_points > 0 && iou >= lambda,
    };
    let (pred, chosen) = if keep_local {
        (*local, Chosen::Local)
    } else {
        (*global, Chosen::Global)
    };
    Decision {
        pred,
        chosen,
        iou_local_global: iou,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec3;

    fn car(x: f64) -> Box3 {
        Box3::new(DVec3::new(x, 0.0, 0.0), DVec3::new(2.0, 4.0, 1.5), 0.0)
    }

    #[test]
    fn paper_rule_keeps_local_at_and_above_lambda() {
        // Shifts along the length l = 4 (local x): IoU = (4 − s)/(4 + s),
        // exactly 0.5 at s = 4/3; along the width w = 2 it is 0.2 there.
        let local = car(0.0);
        let d = decide(Refinement::default(), &local, &car(4.0 / 3.0 - 1e-6), 10);
        assert!(d.iou_local_global > 0.5);
        assert_eq!(d.chosen, Chosen::Local);
        let d = decide(Refinement::default(), &local, &car(4.0 / 3.0 + 1e-6), 10);
        assert!(d.iou_local_global < 0.5);
        assert_eq!((d.chosen, d.pred), (Chosen::Global, car(4.0 / 3.0 + 1e-6)));
        let sideways = Box3::new(DVec3::new(0.0, 4.0 / 3.0, 0.0), local.size, 0.0);
        let d = decide(Refinement::default(), &local, &sideways, 10);
        assert!((d.iou_local_global - 0.2).abs() < 1e-12);
        assert_eq!(d.chosen, Chosen::Global);
        // An empty current crop hands the frame to the IMM.
        assert_eq!(
            decide(Refinement::default(), &local, &local, 0).chosen,
            Chosen::Global
        );
        assert_eq!(
            decide(Refinement::None, &local, &car(9.0), 0).chosen,
            Chosen::Local
        );
    }

    #[test]
    fn global_rules_pick_as_documented() {
        let samples = [[0.0, 0.0], [4.0, 0.0], [1.0, 3.0]];
        let local = car(3.5);
        assert_eq!(GlobalRule::Mean.pick(&samples, &local), [5.0 / 3.0, 1.0]);
        assert_eq!(GlobalRule::NearestLocal.pick(&samples, &local), [4.0, 0.0]);
        assert_eq!(
            GlobalRule::PriorMean.pick(&samples[..1], &local),
            [0.0, 0.0]
        );
        let g = global_box(&car(1.0), [7.0, 8.0]);
        assert_eq!(
            (g.center, g.size, g.yaw),
            (DVec3::new(7.0, 8.0, 0.0), car(1.0).size, 0.0)
        );
    }
}
