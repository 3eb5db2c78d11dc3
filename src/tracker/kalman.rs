//! The classical baseline: a constant-velocity Kalman filter on the box
//! centre, fed by the centroid of the points inside the predicted box.
//! Size and yaw stay those of the first frame, as in the learned trackers.

use super::{BatchTracker, Chosen, Slots, StepOutput, UnknownSlot};
use crate::geometry::{Box3, PointCloud, points_in_box};
use glam::DVec3;

/// Noise settings of the filter, per frame step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KalmanConfig {
    /// Standard deviation of the unmodelled acceleration, m per frame².
    pub accel_std: f64,
    /// Standard deviation of a centroid measurement, m.
    pub measurement_std: f64,
    /// The predicted box is scaled by this before collecting points.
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

/// One target's filter.
#[derive(Clone, Debug)]
pub struct KalmanTarget {
    axes: [Axis; 3],
    template: Box3,
}

impl KalmanTarget {
    /// Starts at the first-frame box, at rest.
    pub fn new(first: &Box3) -> Self {
        let c = first.center;
        Self {
            axes: [Axis::new(c.x), Axis::new(c.y), Axis::new(c.z)],
            template: *first,
        }
    }

    fn boxed(&self) -> Box3 {
        let [x, y, z] = self.axes.map(|a| a.pos);
        Box3 {
            center: DVec3::new(x, y, z),
            ..self.template
        }
    }

    /// Predicts one frame ahead, measures the centroid of the points inside
    /// the (gated) predicted box and updates. Returns the filtered box.
    pub fn step(&mut self, cloud: &PointCloud, cfg: &KalmanConfig) -> Box3 {
        let q = cfg.accel_std * cfg.accel_std;
        self.axes.iter_mut().for_each(|a| a.predict(q));
        let inside = points_in_box(&self.boxed(), cloud, cfg.gate_scale);
        let (sum, n) = inside
            .iter()
            .zip(cloud.points())
            .filter(|(keep, _)| **keep)
            .fold((DVec3::ZERO, 0usize), |(s, n), (_, p)| {
                (s + DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64), n + 1)
            });
        if n > 0 {
            let z = sum / n as f64;
            let r = cfg.measurement_std * cfg.measurement_std;
            for (axis, zi) in self.axes.iter_mut().zip([z.x, z.y, z.z]) {
                axis.update(zi, r);
            }
        }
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
        _cloud: &PointCloud,
    ) -> Result<(), UnknownSlot> {
        self.slots.start(slot, KalmanTarget::new(first));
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
