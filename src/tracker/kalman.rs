//! The classical baseline: a constant-velocity Kalman filter on the box
//! centre, fed by the frame-to-frame shift of the centroid of the points
//! inside the box. Size and yaw stay those of the first frame, as in the
//! learned trackers.
//!
//! What it measures: let x_{t-1} be the previous filtered centre and
//! c_{t-1} the centroid of frame t−1's points inside the previous filtered
//! box (at start: the first cloud's points inside the first box). At frame
//! t, after the predict step, c_t is the centroid of frame t's points inside
//! the predicted box, and the measurement is z_t = x_{t-1} + (c_t − c_{t-1}).
//! Both boxes are scaled by [`KalmanConfig::gate_scale`], so for a parked
//! object predicted at rest both centroids cover the same region and only
//! the scan's sampling shifts them. When either box holds no point the
//! update is skipped and the filter coasts. The absolute centroid is never
//! measured: it sits on the visible surface, nearer the sensor than the
//! centre, and would drag the box toward the sensor even for a parked car.
//!
//! A shift has no absolute anchor: an error made while the velocity is still
//! unknown (e.g. points cut off by the gate in the first frames) stays in
//! the position, and on an object of a handful of points the first noisy
//! shift largely becomes the velocity, at which the box can coast away.

use super::{BatchTracker, Chosen, Slots, StepOutput, UnknownSlot};
use crate::geometry::{Box3, PointCloud, points_in_box};
use glam::DVec3;

/// Noise settings of the filter, per frame step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KalmanConfig {
    /// Standard deviation of the unmodelled acceleration, m per frame².
    pub accel_std: f64,
    /// Standard deviation of a measured centre (previous centre plus
    /// centroid shift), m.
    pub measurement_std: f64,
    /// The predicted and the previous filtered box are scaled by this
    /// before collecting points.
    pub gate_scale: f64,
}

impl Default for KalmanConfig {
    /// Tuned by hand for 2 Hz key frames (vehicles accelerate ≈ 1 m/frame²
    /// there); not tuned on any validation split.
    fn default() -> Self {
        Self {
            accel_std: 1.0,
            measurement_std: 0.5,
            gate_scale: 1.25,
        }
    }
}

/// Position and velocity along one axis, with their 2×2 covariance.
#[derive(Clone, Copy, Debug)]
struct Axis {
    pos: f64,
    vel: f64,
    p: [[f64; 2]; 2],
}

impl Axis {
    fn new(pos: f64) -> Self {
        // Unknown initial velocity: a wide prior of ±3 m/frame.
        Self {
            pos,
            vel: 0.0,
            p: [[0.01, 0.0], [0.0, 9.0]],
        }
    }

    /// x ← F x, P ← F P Fᵀ + Q with F = [[1, 1], [0, 1]] and the
    /// piecewise-constant-acceleration Q.
    fn predict(&mut self, q: f64) {
        self.pos += self.vel;
        let [[a, b], [c, d]] = self.p;
        let (a, b, c) = (a + b + c + d, b + d, c + d);
        self.p = [[a + q / 4.0, b + q / 2.0], [c + q / 2.0, d + q]];
    }

    /// Standard update with H = [1, 0].
    fn update(&mut self, z: f64, r: f64) {
        let [[a, b], [c, d]] = self.p;
        let s = a + r;
        let (k0, k1) = (a / s, c / s);
        let y = z - self.pos;
        self.pos += k0 * y;
        self.vel += k1 * y;
        self.p = [[(1.0 - k0) * a, (1.0 - k0) * b], [c - k1 * a, d - k1 * b]];
    }
}

/// Centroid of the points of `cloud` inside `b` scaled by `gate_scale`;
/// `None` when there are none.
fn centroid_in_box(b: &Box3, cloud: &PointCloud, gate_scale: f64) -> Option<DVec3> {
    let inside = points_in_box(b, cloud, gate_scale);
    let (sum, n) = inside
        .iter()
        .enumerate()
        .filter(|(_, keep)| **keep)
        .fold((DVec3::ZERO, 0usize), |(s, n), (i, _)| {
            (s + cloud.xyz(i), n + 1)
        });
    (n > 0).then(|| sum / n as f64)
}

/// One target's filter.
#[derive(Clone, Debug)]
pub struct KalmanTarget {
    axes: [Axis; 3],
    template: Box3,
    /// c_{t-1}: the centroid of the last cloud's points inside the last
    /// filtered box (gated), `None` when it held none.
    last_centroid: Option<DVec3>,
}

impl KalmanTarget {
    /// Starts at the first-frame box, at rest, with c₀ the centroid of the
    /// points of `cloud` inside `first` (gated by `cfg`).
    pub fn new(first: &Box3, cloud: &PointCloud, cfg: &KalmanConfig) -> Self {
        let c = first.center;
        Self {
            axes: [Axis::new(c.x), Axis::new(c.y), Axis::new(c.z)],
            template: *first,
            last_centroid: centroid_in_box(first, cloud, cfg.gate_scale),
        }
    }

    fn boxed(&self) -> Box3 {
        let [x, y, z] = self.axes.map(|a| a.pos);
        Box3 {
            center: DVec3::new(x, y, z),
            ..self.template
        }
    }

    /// Predicts one frame ahead, measures z_t = x_{t-1} + (c_t − c_{t-1})
    /// (see the module doc) and updates, or coasts when either centroid
    /// has no points. Returns the filtered box.
    pub fn step(&mut self, cloud: &PointCloud, cfg: &KalmanConfig) -> Box3 {
        let previous = self.boxed().center;
        let q = cfg.accel_std * cfg.accel_std;
        self.axes.iter_mut().for_each(|a| a.predict(q));
        let current = centroid_in_box(&self.boxed(), cloud, cfg.gate_scale);
        self.last_centroid = match (current, self.last_centroid) {
            (Some(c), Some(last)) => {
                let z = previous + (c - last);
                let r = cfg.measurement_std * cfg.measurement_std;
                for (axis, zi) in self.axes.iter_mut().zip([z.x, z.y, z.z]) {
                    axis.update(zi, r);
                }
                centroid_in_box(&self.boxed(), cloud, cfg.gate_scale)
            }
            // No update: the filtered box is the predicted one.
            _ => current,
        };
        self.boxed()
    }
}

/// The Kalman baseline over many slots.
#[derive(Clone, Debug, Default)]
pub struct KalmanTracker {
    config: KalmanConfig,
    slots: Slots<KalmanTarget>,
}

impl KalmanTracker {
    /// A tracker with the given noise settings.
    pub fn new(config: KalmanConfig) -> Self {
        Self {
            config,
            slots: Slots::default(),
        }
    }
}

impl BatchTracker for KalmanTracker {
    type Error = UnknownSlot;

    fn label(&self) -> String {
        "kalman".to_string()
    }

    fn start(
        &mut self,
        slot: usize,
        _key: u64,
        first: &Box3,
        cloud: &PointCloud,
    ) -> Result<(), UnknownSlot> {
        self.slots
            .start(slot, KalmanTarget::new(first, cloud, &self.config));
        Ok(())
    }

    fn step(&mut self, inputs: &[(usize, &PointCloud)]) -> Result<Vec<StepOutput>, UnknownSlot> {
        let cfg = self.config;
        inputs
            .iter()
            .map(|&(slot, cloud)| {
                let b = self.slots.get_mut(slot)?.step(cloud, &cfg);
                Ok(StepOutput {
                    pred: b,
                    local: Some(b),
                    global: None,
                    chosen: Chosen::Local,
                    samples: Vec::new(),
                })
            })
            .collect()
    }
}
