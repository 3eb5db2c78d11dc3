//! The classical baseline: a constant-velocity Kalman filter on the box
//! centre, fed by the frame-to-frame shift of the object's points, with a
//! still/moving switch. Size and yaw stay those of the first frame, as in
//! the learned trackers.
//!
//! What it measures. The points of a frame "in" a box are those inside the
//! box scaled by [`KalmanConfig::gate_scale`] and more than
//! [`KalmanConfig::ground_clearance`] above its bottom face (ground points do
//! not move with the object). The shift between two frames is a
//! translation-only ICP ([`icp_shift`]): the previous frame's points in the
//! previous box are moved onto the current frame's points in a search box
//! (the gate widened by [`KalmanConfig::search_margin`]), each iteration
//! adding the mean of the nearest-neighbour residuals closer than
//! [`KalmanConfig::match_distance`] (the mean, not the median: on a face
//! sliding along itself most residuals are zero, and only the points of the
//! perpendicular face carry the motion). The absolute centroid of the points is
//! never measured: it sits on the visible surface, nearer the sensor than
//! the centre, and a filter fed it drags the box toward the sensor even for a
//! parked car. A centroid *shift* is not enough either: as the sensor moves,
//! another part of a parked car is seen and its in-box centroid wanders.
//!
//! The switch. Every target starts *still*: its box is held exactly, as by
//! the zero-motion baseline, while ICP from zero shift between consecutive
//! frames in the held box finds a shift under [`KalmanConfig::still_shift`]
//! with at least half of the previous points matched (a test the held box
//! had fewer than 10 points for cannot tell and changes nothing). Beside it
//! a *moving* filter runs from the first frame, in the ground plane (the box
//! keeps its first-frame height); its measurement is the previous filtered
//! centre plus the ICP shift, started both from the predicted motion and
//! from the centroid shift (the start that matches more points wins). After
//! [`KalmanConfig::moving_frames`] failed still tests with no passed one
//! between them the target is moving for good and the moving filter's box is
//! reported. On a parked object the output therefore equals zero motion's
//! unless the test fails that many frames in a row.
//!
//! When a box holds no point the update is skipped and the filter coasts.
//! A shift has no absolute anchor: an error made while the velocity is
//! still unknown stays in the position.

use super::{BatchTracker, Chosen, Slots, StepOutput, UnknownSlot};
use crate::geometry::{Box3, PointCloud};
use glam::DVec3;

/// Settings of the filter and of its measurement, per frame step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KalmanConfig {
    /// Standard deviation of the unmodelled acceleration, m per frame².
    pub accel_std: f64,
    /// Standard deviation of a measured centre (previous centre plus
    /// shift), m.
    pub measurement_std: f64,
    /// Boxes are scaled by this before collecting an object's points.
    pub gate_scale: f64,
    /// Added to `gate_scale` for the box the current points are searched in.
    pub search_margin: f64,
    /// Points closer than this (m) to the box's bottom face are ground and
    /// left out.
    pub ground_clearance: f64,
    /// ICP pairs farther apart than this (m) are not matched.
    pub match_distance: f64,
    /// A still target's frame-to-frame shift stays under this (m, in the
    /// ground plane).
    pub still_shift: f64,
    /// Consecutive frames failing the still test after which a target is
    /// moving.
    pub moving_frames: usize,
}

impl Default for KalmanConfig {
    /// Chosen on the tuning splits of both simulator presets (see
    /// `assets/README.md`), never on the evaluation splits.
    fn default() -> Self {
        Self {
            accel_std: 0.2,
            measurement_std: 0.2,
            gate_scale: 1.25,
            search_margin: 0.25,
            ground_clearance: 0.3,
            match_distance: 0.5,
            still_shift: 0.15,
            moving_frames: 3,
        }
    }
}

/// ICP iterations per shift estimate.
const ICP_ITERATIONS: usize = 8;
/// At most this many previous (moved) points enter ICP, every k-th kept.
const ICP_SOURCE_POINTS: usize = 300;
/// At most this many current (target) points enter ICP, every k-th kept.
const ICP_TARGET_POINTS: usize = 600;
/// With fewer previous points in the held box the still test cannot tell
/// and keeps the still hypothesis.
const STILL_TEST_MIN_POINTS: usize = 10;
/// Fewer matched pairs than this and ICP gives no shift.
const ICP_MIN_MATCHES: usize = 3;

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

/// The points of `cloud` inside `b` scaled by `scale` and more than
/// `ground_clearance` above its bottom face.
fn object_points(b: &Box3, cloud: &PointCloud, scale: f64, ground_clearance: f64) -> Vec<DVec3> {
    points_in(
        b,
        (0..cloud.len()).map(|i| cloud.xyz(i)),
        scale,
        ground_clearance,
    )
}

/// [`object_points`] over any points, in their order.
fn points_in(
    b: &Box3,
    points: impl Iterator<Item = DVec3>,
    scale: f64,
    ground_clearance: f64,
) -> Vec<DVec3> {
    let half = b.size * (0.5 * scale);
    let floor = ground_clearance - 0.5 * b.h();
    points
        .filter(|&p| {
            let l = b.to_local(p);
            l.x.abs() <= half.x && l.y.abs() <= half.y && l.z.abs() <= half.z && l.z > floor
        })
        .collect()
}

/// Every k-th point, so that at most `max` remain.
fn thinned(points: &[DVec3], max: usize) -> Vec<DVec3> {
    let step = points.len().div_ceil(max).max(1);
    points.iter().step_by(step).copied().collect()
}

fn mean(points: &[DVec3]) -> Option<DVec3> {
    (!points.is_empty()).then(|| points.iter().sum::<DVec3>() / points.len() as f64)
}

/// A translation estimated by ICP, with the number of source points matched
/// at its last iteration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Shift {
    /// Translation moving the source points onto the target points, m.
    pub t: DVec3,
    /// Source points with a target point within the match distance.
    pub matched: usize,
    /// Source points used (after thinning).
    pub used: usize,
}

/// Translation-only ICP from `start`: `source` (thinned to 300 points) is
/// moved onto `target` (thinned to 600) by the mean of the
/// nearest-neighbour residuals under `match_distance`, 8 times. `None` when
/// either set is empty or fewer than 3 pairs match at some iteration.
pub fn icp_shift(
    source: &[DVec3],
    target: &[DVec3],
    start: DVec3,
    match_distance: f64,
) -> Option<Shift> {
    let source = thinned(source, ICP_SOURCE_POINTS);
    let target = thinned(target, ICP_TARGET_POINTS);
    if source.is_empty() || target.is_empty() {
        return None;
    }
    let max_d2 = match_distance * match_distance;
    let mut t = start;
    let mut matched = 0;
    let mut residuals: [Vec<f64>; 3] = Default::default();
    for _ in 0..ICP_ITERATIONS {
        residuals.iter_mut().for_each(Vec::clear);
        for p in &source {
            let moved = *p + t;
            let nearest = target
                .iter()
                .map(|q| *q - moved)
                .min_by(|a, b| a.length_squared().total_cmp(&b.length_squared()))?;
            if nearest.length_squared() < max_d2 {
                for (axis, r) in residuals.iter_mut().zip(nearest.to_array()) {
                    axis.push(r);
                }
            }
        }
        matched = residuals[0].len();
        if matched < ICP_MIN_MATCHES {
            return None;
        }
        let [x, y, z] = &mut residuals;
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        t += DVec3::new(mean(x), mean(y), mean(z));
    }
    Some(Shift {
        t,
        matched,
        used: source.len(),
    })
}

/// One target's state.
#[derive(Clone, Debug)]
pub struct KalmanTarget {
    /// x and y; the box keeps its first-frame height.
    axes: [Axis; 2],
    template: Box3,
    /// The moving filter's previous points: the last cloud's object points
    /// in its last filtered box.
    moving_points: Vec<DVec3>,
    /// The still hypothesis' previous points: the last cloud's object
    /// points in the held (first) box.
    held_points: Vec<DVec3>,
    /// Consecutive frames that failed the still test.
    failed: usize,
    /// Set for good once `failed` reaches `moving_frames`.
    moving: bool,
}

impl KalmanTarget {
    /// Starts at the first-frame box, still, at rest.
    pub fn new(first: &Box3, cloud: &PointCloud, cfg: &KalmanConfig) -> Self {
        let c = first.center;
        let points = object_points(first, cloud, cfg.gate_scale, cfg.ground_clearance);
        Self {
            axes: [Axis::new(c.x), Axis::new(c.y)],
            template: *first,
            moving_points: points.clone(),
            held_points: points,
            failed: 0,
            moving: false,
        }
    }

    fn filtered(&self) -> Box3 {
        let [x, y] = self.axes.map(|a| a.pos);
        Box3 {
            center: DVec3::new(x, y, self.template.center.z),
            ..self.template
        }
    }

    /// Whether the points in the held box stayed put since the last frame
    /// (see the module doc); `None` when the held box held too few points
    /// last frame to tell.
    fn still_test(&mut self, cloud: &PointCloud, cfg: &KalmanConfig) -> Option<bool> {
        let search = object_points(
            &self.template,
            cloud,
            cfg.gate_scale + cfg.search_margin,
            cfg.ground_clearance,
        );
        let still = (self.held_points.len() >= STILL_TEST_MIN_POINTS).then(|| {
            icp_shift(&self.held_points, &search, DVec3::ZERO, cfg.match_distance).is_some_and(
                |s| 2 * s.matched >= s.used && s.t.truncate().length() < cfg.still_shift,
            )
        });
        // The gated box lies inside the search box: its points are a subset.
        self.held_points = points_in(
            &self.template,
            search.into_iter(),
            cfg.gate_scale,
            cfg.ground_clearance,
        );
        still
    }

    /// One step of the moving filter: predict, measure the shift, update.
    fn moving_step(&mut self, cloud: &PointCloud, cfg: &KalmanConfig) {
        let previous = self.filtered().center;
        let q = cfg.accel_std * cfg.accel_std;
        self.axes.iter_mut().for_each(|a| a.predict(q));
        let predicted = self.filtered();
        let search = object_points(
            &predicted,
            cloud,
            cfg.gate_scale + cfg.search_margin,
            cfg.ground_clearance,
        );
        let starts = [
            Some(predicted.center - previous),
            mean(&search)
                .zip(mean(&self.moving_points))
                .map(|(c, last)| c - last),
        ];
        let best = starts
            .into_iter()
            .flatten()
            .filter_map(|start| icp_shift(&self.moving_points, &search, start, cfg.match_distance))
            .max_by_key(|s| s.matched);
        if let Some(shift) = best {
            let z = previous + shift.t;
            let r = cfg.measurement_std * cfg.measurement_std;
            for (axis, zi) in self.axes.iter_mut().zip([z.x, z.y]) {
                axis.update(zi, r);
            }
        }
        self.moving_points = object_points(
            &self.filtered(),
            cloud,
            cfg.gate_scale,
            cfg.ground_clearance,
        );
    }

    /// Runs the moving filter and the still test on `cloud`; returns the
    /// held box while the target is still, else the moving filter's box.
    pub fn step(&mut self, cloud: &PointCloud, cfg: &KalmanConfig) -> Box3 {
        self.moving_step(cloud, cfg);
        if !self.moving {
            match self.still_test(cloud, cfg) {
                Some(true) => self.failed = 0,
                Some(false) => {
                    self.failed += 1;
                    self.moving = self.failed >= cfg.moving_frames;
                }
                None => {}
            }
        }
        if self.moving {
            self.filtered()
        } else {
            self.template
        }
    }
}

/// The Kalman baseline over many slots.
#[derive(Clone, Debug, Default)]
pub struct KalmanTracker {
    config: KalmanConfig,
    slots: Slots<KalmanTarget>,
}

impl KalmanTracker {
    /// A tracker with the given settings.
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
