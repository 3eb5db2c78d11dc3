//! Trajectory-guided refinement (the paper's rule, no ground truth): how
//! the IMM's K samples become one b_global, and how b_local and b_global
//! become the output box.

use super::Chosen;
use crate::geometry::{Box3, IouMode, iou_3d};
use crate::model::imm::Latent;
use crate::options::{ParseOptionError, option_values};
use std::str::FromStr;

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
    /// An inverse-variance blend of b_local and b_global in (x, y), from
    /// what the models output: Stage 1's σ, the crop's point count and the
    /// spread of the IMM's K samples (see [`BlendSettings`]). No ground truth.
    Blend(BlendSettings),
}

/// Settings of [`Refinement::Blend`]. b_local's variance is
/// (`local_scale`·σ)²·(1 + `points_half`/n), σ the mean of Stage 1's x and
/// y σ (the sigmoid of the head's last outputs, which the RLE loss trains)
/// and n the current crop's point count: it doubles at n = `points_half`.
/// b_global's variance is `global_floor`² + (`spread_scale`·s)², s the RMS
/// distance of the IMM's samples from their mean; under the `prior-mean`
/// rule b_global itself is the prior mean's trajectory, not the samples'
/// mean ([`GlobalRule::global_and_samples`]). The output takes b_local's
/// z, size and yaw and the variance-weighted mean of the two centres in
/// (x, y); an empty crop outputs b_global, as in the paper's rule, and at
/// frame 1 (one output in the IMM's history) a non-empty crop outputs
/// b_local.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BlendSettings {
    /// Multiplies Stage 1's σ (m).
    pub local_scale: f64,
    /// Crop point count at which b_local's variance doubles.
    pub points_half: f64,
    /// Smallest standard deviation of b_global, m.
    pub global_floor: f64,
    /// Multiplies the samples' spread (m).
    pub spread_scale: f64,
}

impl Default for BlendSettings {
    /// Chosen on the tuning split (simulator seed 31, `assets/README.md`),
    /// never on evaluation data: of b_global floors 0.3, 1, 3 and 10 m the
    /// tuning cars and pedestrians scored best with 10 m (Success 46.9 and
    /// 29.1 against 10.5 and 10.0 at 0.3 m), because today's IMM is less
    /// accurate than Stage 1; retune with a better IMM.
    fn default() -> Self {
        Self {
            local_scale: 1.0,
            points_half: 20.0,
            global_floor: 10.0,
            spread_scale: 1.0,
        }
    }
}

impl FromStr for BlendSettings {
    type Err = ParseOptionError;

    /// `a,b,c,d`: the four settings in field order, each a finite
    /// non-negative number.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let invalid = || ParseOptionError {
            option: "blend setting",
            value: s.to_string(),
            expected: vec![
                "four non-negative numbers: sigma scale, points, floor (m), spread scale",
            ],
        };
        let v: Vec<f64> = s
            .split(',')
            .map(|x| x.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|_| invalid())?;
        match v[..] {
            [local_scale, points_half, global_floor, spread_scale]
                if v.iter().all(|x| x.is_finite() && *x >= 0.0) =>
            {
                Ok(Self {
                    local_scale,
                    points_half,
                    global_floor,
                    spread_scale,
                })
            }
            _ => Err(invalid()),
        }
    }
}

impl Refinement {
    /// Whether the rule needs the IMM's K samples (not only one trajectory).
    pub fn needs_samples(&self) -> bool {
        matches!(self, Refinement::Blend(_))
    }
}

/// What the models say about their own estimates for one target and frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Evidence {
    /// Current-frame points inside the crop.
    pub current_points: u32,
    /// Stage 1's σ in (x, y), m (mean of the two).
    pub local_sigma: f64,
    /// RMS distance of the IMM's samples for this frame from their mean, m
    /// (0 for a single trajectory).
    pub global_spread: f64,
    /// Distinct past outputs the IMM read (1 at frame 1: its history is
    /// the first box repeated, so b_global holds no motion).
    pub history_outputs: usize,
}

impl Evidence {
    /// The evidence of Stage 1's raw σ logits (x, y), the IMM's samples and
    /// the count of distinct outputs in its history.
    pub fn new(
        current_points: u32,
        sigma_logits: [f32; 2],
        samples: &[[f64; 2]],
        history_outputs: usize,
    ) -> Self {
        let sigmoid = |v: f32| 1.0 / (1.0 + (-f64::from(v)).exp());
        let [mx, my] = mean_xy(samples);
        let var = samples
            .iter()
            .map(|s| (s[0] - mx).powi(2) + (s[1] - my).powi(2))
            .sum::<f64>()
            / samples.len().max(1) as f64;
        Self {
            current_points,
            local_sigma: 0.5 * (sigmoid(sigma_logits[0]) + sigmoid(sigma_logits[1])),
            global_spread: var.sqrt(),
            history_outputs,
        }
    }
}

impl BlendSettings {
    /// b_local's weight in (x, y), in [0, 1]: 1 while the IMM's history
    /// holds one output (b_global has seen no motion to extrapolate).
    pub fn local_weight(&self, e: &Evidence) -> f64 {
        if e.history_outputs < 2 {
            return 1.0;
        }
        let n = f64::from(e.current_points.max(1));
        let var_local = (self.local_scale * e.local_sigma).powi(2) * (1.0 + self.points_half / n);
        let var_global = self.global_floor.powi(2) + (self.spread_scale * e.global_spread).powi(2);
        let total = var_local + var_global;
        if total > 0.0 && total.is_finite() {
            var_global / total
        } else {
            0.5
        }
    }
}

impl Default for Refinement {
    fn default() -> Self {
        Refinement::Paper { lambda: 0.5 }
    }
}

/// How one b_global is formed from the IMM's samples for the current frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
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

option_values!(GlobalRule, "global rule", {
    Mean => "mean",
    NearestLocal => "nearest-local",
    PriorMean => "prior-mean",
});

impl GlobalRule {
    /// The latent the IMM must be run with for this rule.
    pub fn latent(&self) -> Latent<'static> {
        match self {
            GlobalRule::PriorMean => Latent::PriorMean,
            GlobalRule::Mean | GlobalRule::NearestLocal => Latent::Sampled,
        }
    }

    /// One (x, y) from the sampled positions (at least one).
    pub fn pick(&self, samples: &[[f64; 2]], local: &Box3) -> [f64; 2] {
        match self {
            GlobalRule::Mean | GlobalRule::PriorMean => mean_xy(samples),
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

    /// b_global's (x, y) and the samples whose spread the refinement may
    /// weigh, from the IMM's positions for this frame run with `latent`.
    /// Under [`Latent::PriorMeanAndSampled`] the first position is the
    /// prior mean's, which is b_global, and the rest are the K samples;
    /// otherwise every position is a sample and [`GlobalRule::pick`] forms
    /// b_global.
    pub fn global_and_samples(
        &self,
        latent: &Latent,
        mut positions: Vec<[f64; 2]>,
        local: &Box3,
    ) -> ([f64; 2], Vec<[f64; 2]>) {
        if matches!(latent, Latent::PriorMeanAndSampled) && !positions.is_empty() {
            let prior_mean = positions.remove(0);
            (prior_mean, positions)
        } else {
            (self.pick(&positions, local), positions)
        }
    }
}

/// The mean of sampled (x, y) positions ([0, 0] for none).
fn mean_xy(samples: &[[f64; 2]]) -> [f64; 2] {
    let n = samples.len().max(1) as f64;
    let (x, y) = samples
        .iter()
        .fold((0.0, 0.0), |(x, y), s| (x + s[0], y + s[1]));
    [x / n, y / n]
}

/// The box at (x, y) with the template's z, size and yaw (the template is
/// the previous output box).
pub fn global_box(template: &Box3, xy: [f64; 2]) -> Box3 {
    let mut b = *template;
    b.center.x = xy[0];
    b.center.y = xy[1];
    b
}

/// `pred`, or `reference` where `pred`'s centre lies less than `deadband`
/// (m, in the ground plane) from the reference's: the deadband on the
/// refined output ([`crate::tracker::trajtrack::TrajTrackConfig::deadband`]).
pub fn hold_within(pred: Box3, reference: &Box3, deadband: f64) -> Box3 {
    if (pred.center - reference.center).truncate().length() < deadband {
        *reference
    } else {
        pred
    }
}

/// The refinement's decision for one target and frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Decision {
    /// The output box.
    pub pred: Box3,
    /// Which estimate it is (under `Blend`, the one with the larger weight).
    pub chosen: Chosen,
    /// IoU(b_local, b_global), exact and centred.
    pub iou_local_global: f64,
    /// b_local's weight in the output's (x, y): 1 or 0 for the selecting
    /// rules, in between for `Blend`.
    pub local_weight: f64,
}

/// Applies `refinement` to one target's estimates.
pub fn decide(
    refinement: Refinement,
    local: &Box3,
    global: &Box3,
    evidence: &Evidence,
) -> Decision {
    let iou = iou_3d(local, global, IouMode::Exact);
    let empty = evidence.current_points == 0;
    let w = match refinement {
        Refinement::None => 1.0,
        Refinement::Paper { lambda } if !empty && iou >= lambda => 1.0,
        Refinement::Blend(b) if !empty => b.local_weight(evidence),
        Refinement::Paper { .. } | Refinement::Blend(_) => 0.0,
    };
    // The selecting rules output one box whole; a blend moves b_local in (x, y).
    let pred = if w >= 1.0 {
        *local
    } else if w <= 0.0 {
        *global
    } else {
        let mut b = *local;
        b.center.x = w * local.center.x + (1.0 - w) * global.center.x;
        b.center.y = w * local.center.y + (1.0 - w) * global.center.y;
        b
    };
    Decision {
        pred,
        chosen: if w >= 0.5 {
            Chosen::Local
        } else {
            Chosen::Global
        },
        iou_local_global: iou,
        local_weight: w,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec3;

    fn car(x: f64) -> Box3 {
        Box3::new(DVec3::new(x, 0.0, 0.0), DVec3::new(2.0, 4.0, 1.5), 0.0)
    }

    fn points(n: u32) -> Evidence {
        Evidence {
            current_points: n,
            local_sigma: 0.5,
            global_spread: 0.0,
            history_outputs: 4,
        }
    }

    #[test]
    fn blend_weights_follow_the_variances() {
        let b = BlendSettings {
            local_scale: 1.0,
            points_half: 20.0,
            global_floor: 0.5,
            spread_scale: 1.0,
        };
        // σ = 0.5, n = 20: var_local = 0.25·2 = 0.5; var_global = 0.25 + 0.25 = 0.5.
        let e = Evidence {
            current_points: 20,
            local_sigma: 0.5,
            global_spread: 0.5,
            history_outputs: 4,
        };
        assert!((b.local_weight(&e) - 0.5).abs() < 1e-12);
        let d = decide(Refinement::Blend(b), &car(0.0), &car(2.0), &e);
        assert!((d.pred.center.x - 1.0).abs() < 1e-12);
        assert_eq!((d.pred.size, d.pred.yaw), (car(0.0).size, 0.0));
        // More points or a wider IMM spread move the output toward b_local.
        let many = Evidence {
            current_points: 2000,
            ..e
        };
        let wide = Evidence {
            global_spread: 3.0,
            ..e
        };
        assert!(b.local_weight(&many) > 0.6 && b.local_weight(&wide) > 0.9);
        // Fewer points move it toward b_global; an empty crop outputs b_global.
        let few = Evidence {
            current_points: 1,
            ..e
        };
        assert!(b.local_weight(&few) < 0.1);
        let none = Evidence {
            current_points: 0,
            ..e
        };
        let d = decide(Refinement::Blend(b), &car(0.0), &car(2.0), &none);
        assert_eq!(
            (d.pred, d.chosen, d.local_weight),
            (car(2.0), Chosen::Global, 0.0)
        );
        // At frame 1 (one output in the history) b_global has seen no
        // motion: b_local whole, unless the crop is empty.
        let first = Evidence {
            history_outputs: 1,
            ..few
        };
        assert_eq!(b.local_weight(&first), 1.0);
        let d = decide(Refinement::Blend(b), &car(0.0), &car(2.0), &first);
        assert_eq!((d.pred, d.chosen), (car(0.0), Chosen::Local));
        let first_empty = Evidence {
            current_points: 0,
            ..first
        };
        let d = decide(Refinement::Blend(b), &car(0.0), &car(2.0), &first_empty);
        assert_eq!(d.pred, car(2.0));
    }

    #[test]
    fn evidence_reads_sigma_logits_and_sample_spread() {
        let e = Evidence::new(7, [0.0, 0.0], &[[0.0, 0.0], [2.0, 0.0]], 3);
        assert_eq!(e.current_points, 7);
        assert!((e.local_sigma - 0.5).abs() < 1e-12);
        assert!((e.global_spread - 1.0).abs() < 1e-12);
        assert_eq!(
            Evidence::new(1, [0.0; 2], &[[5.0, 5.0]], 3).global_spread,
            0.0
        );
    }

    #[test]
    fn paper_rule_keeps_local_at_and_above_lambda() {
        // Shifts along the length l = 4 (local x): IoU = (4 − s)/(4 + s),
        // exactly 0.5 at s = 4/3; along the width w = 2 it is 0.2 there.
        let local = car(0.0);
        let d = decide(
            Refinement::default(),
            &local,
            &car(4.0 / 3.0 - 1e-6),
            &points(10),
        );
        assert!(d.iou_local_global > 0.5);
        assert_eq!(d.chosen, Chosen::Local);
        let d = decide(
            Refinement::default(),
            &local,
            &car(4.0 / 3.0 + 1e-6),
            &points(10),
        );
        assert!(d.iou_local_global < 0.5);
        assert_eq!((d.chosen, d.pred), (Chosen::Global, car(4.0 / 3.0 + 1e-6)));
        let sideways = Box3::new(DVec3::new(0.0, 4.0 / 3.0, 0.0), local.size, 0.0);
        let d = decide(Refinement::default(), &local, &sideways, &points(10));
        assert!((d.iou_local_global - 0.2).abs() < 1e-12);
        assert_eq!(d.chosen, Chosen::Global);
        // An empty current crop hands the frame to the IMM.
        assert_eq!(
            decide(Refinement::default(), &local, &local, &points(0)).chosen,
            Chosen::Global
        );
        assert_eq!(
            decide(Refinement::None, &local, &car(9.0), &points(0)).chosen,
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
