//! One-pass-evaluation Success and Precision, accumulated incrementally
//! (docs/data-and-metrics.md §2.3).

use super::thresholds::{NUM_THRESHOLDS, precision_thresholds, success_thresholds};

/// Counts, per threshold, the frames that pass — all the state Success and
/// Precision need, so frames can be fed one at a time.
///
/// Pool every frame of every tracklet of a category (frame 0 included) into
/// one accumulator: the curves are frame-weighted, not per-tracklet means.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SuccessPrecision {
    iou_passes: [u64; NUM_THRESHOLDS],
    distance_passes: [u64; NUM_THRESHOLDS],
    frames: u64,
}

impl Default for SuccessPrecision {
    fn default() -> Self {
        Self::new()
    }
}

impl SuccessPrecision {
    /// An empty accumulator.
    pub fn new() -> Self {
        Self {
            iou_passes: [0; NUM_THRESHOLDS],
            distance_passes: [0; NUM_THRESHOLDS],
            frames: 0,
        }
    }

    /// Adds one frame's IoU and center distance. A frame passes τᵢ iff
    /// IoU ≥ τᵢ and δᵢ iff d ≤ δᵢ, compared in f64 against the f32
    /// thresholds widened; NaN passes nothing.
    pub fn add(&mut self, iou: f64, distance: f64) {
        for (count, tau) in self.iou_passes.iter_mut().zip(success_thresholds()) {
            *count += u64::from(iou >= f64::from(tau));
        }
        for (count, delta) in self.distance_passes.iter_mut().zip(precision_thresholds()) {
            *count += u64::from(distance <= f64::from(delta));
        }
        self.frames += 1;
    }

    /// Adds every frame counted by `other`.
    pub fn merge(&mut self, other: &SuccessPrecision) {
        for (a, b) in self.iou_passes.iter_mut().zip(other.iou_passes) {
            *a += b;
        }
        for (a, b) in self.distance_passes.iter_mut().zip(other.distance_passes) {
            *a += b;
        }
        self.frames += other.frames;
    }

    /// Number of frames added, the N of the curves.
    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// The success curve sᵢ = #{IoU ≥ τᵢ}/N (zeros when N = 0).
    pub fn success_curve(&self) -> [f64; NUM_THRESHOLDS] {
        self.fractions(&self.iou_passes)
    }

    /// The precision curve pᵢ = #{d ≤ δᵢ}/N (zeros when N = 0).
    pub fn precision_curve(&self) -> [f64; NUM_THRESHOLDS] {
        self.fractions(&self.distance_passes)
    }

    /// The (threshold, percent) points of the success curve (τ in 0..1) and
    /// of the precision curve (δ in 0..2 m), for plots.
    pub fn curve_points(&self) -> ([[f64; 2]; NUM_THRESHOLDS], [[f64; 2]; NUM_THRESHOLDS]) {
        let points = |curve: [f64; NUM_THRESHOLDS], x: [f32; NUM_THRESHOLDS]| {
            std::array::from_fn(|i| [f64::from(x[i]), 100.0 * curve[i]])
        };
        (
            points(self.success_curve(), success_thresholds()),
            points(self.precision_curve(), precision_thresholds()),
        )
    }

    /// Success in percent: 100·trapz(s, τ)/1.
    pub fn success(&self) -> f64 {
        100.0 * trapz(&self.success_curve(), &success_thresholds()) / 1.0
    }

    /// Precision in percent: 100·trapz(p, δ)/2.
    pub fn precision(&self) -> f64 {
        100.0 * trapz(&self.precision_curve(), &precision_thresholds()) / 2.0
    }

    /// Counts divided by N.
    fn fractions(&self, counts: &[u64; NUM_THRESHOLDS]) -> [f64; NUM_THRESHOLDS] {
        let n = self.frames.max(1) as f64;
        counts.map(|c| c as f64 / n)
    }
}

/// Trapezoid rule Σ (x_{i+1} − x_i)(y_i + y_{i+1})/2, x widened from f32.
fn trapz(y: &[f64; NUM_THRESHOLDS], x: &[f32; NUM_THRESHOLDS]) -> f64 {
    (0..NUM_THRESHOLDS - 1)
        .map(|i| (f64::from(x[i + 1]) - f64::from(x[i])) * (y[i] + y[i + 1]) / 2.0)
        .sum()
}

/// One category's result, for reports.
#[derive(Clone, Debug, PartialEq)]
pub struct CategoryScore {
    /// Category name.
    pub name: String,
    /// Frames evaluated (N).
    pub frames: u64,
    /// Success, percent.
    pub success: f64,
    /// Precision, percent.
    pub precision: f64,
}

impl CategoryScore {
    /// The score of a named accumulator.
    pub fn of(name: impl Into<String>, acc: &SuccessPrecision) -> Self {
        Self {
            name: name.into(),
            frames: acc.frames(),
            success: acc.success(),
            precision: acc.precision(),
        }
    }

    /// "Success / Precision" with two decimals, e.g. "64.50 / 69.00".
    pub fn formatted(&self) -> String {
        format!("{:.2} / {:.2}", self.success, self.precision)
    }
}

/// The multi-category "Mean": per-category values averaged with weights
/// N_c (frame-weighted). `None` when there are no frames.
pub fn frame_weighted_mean(scores: &[CategoryScore]) -> Option<CategoryScore> {
    let frames: u64 = scores.iter().map(|s| s.frames).sum();
    if frames == 0 {
        return None;
    }
    let weighted = |f: fn(&CategoryScore) -> f64| {
        scores.iter().map(|s| s.frames as f64 * f(s)).sum::<f64>() / frames as f64
    };
    Some(CategoryScore {
        name: "Mean".to_string(),
        frames,
        success: weighted(|s| s.success),
        precision: weighted(|s| s.precision),
    })
}
