//! The Kalman baseline: convergence on a constant-velocity target, coasting
//! through empty frames, no drift on a parked object (against the
//! zero-motion baseline), following a moving object seen only on its
//! visible faces, slot isolation and the unknown-slot error.
//!
//! The noisy tests print their seed; `TRAJTRACK_SEED=<u64>` replays one.

use crate::common;
use crate::tracker_common;

use glam::DVec3;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use tracker_common::surface;
use trajtrack::geometry::{Box3, PointCloud};
use trajtrack::tracker::BatchTracker;
use trajtrack::tracker::kalman::{KalmanConfig, KalmanTracker};
use trajtrack::tracker::zero::ZeroTracker;

/// A symmetric blob of points around `c`, so its centroid is `c`.
fn blob(c: DVec3) -> PointCloud {
    let mut pts = Vec::new();
    for dx in [-0.5, 0.5] {
        for dy in [-0.3, 0.3] {
            for dz in [-0.2, 0.2] {
                pts.push([(c.x + dx) as f32, (c.y + dy) as f32, (c.z + dz) as f32, 1.0]);
            }
        }
    }
    PointCloud::from_points(pts)
}

#[test]
fn converges_to_a_constant_velocity_target_and_coasts() {
    let first = Box3::new(DVec3::new(0.0, 0.0, 0.5), DVec3::new(2.0, 4.0, 1.5), 0.0);
    let mut k = KalmanTracker::new(KalmanConfig::default());
    k.start(0, 0, &first, &blob(first.center)).unwrap();
    let v = DVec3::new(1.0, 0.2, 0.0);
    let mut last = first;
    for t in 1..=20 {
        let c = first.center + v * t as f64;
        last = k.step(&[(0, &blob(c))]).unwrap()[0].pred;
        assert_eq!(last.size, first.size);
        assert_eq!(last.yaw, first.yaw);
    }
    let truth = first.center + v * 20.0;
    assert!(
        (last.center - truth).length() < 0.05,
        "{:?} vs {truth:?}",
        last.center
    );
    // Empty frames: the filter coasts at the learned velocity.
    let empty = PointCloud::from_points(Vec::new());
    let coast = k.step(&[(0, &empty)]).unwrap()[0].pred;
    assert!(
        (coast.center - (truth + v)).length() < 0.1,
        "{:?}",
        coast.center
    );
}

/// The visible-face points of `b` ([`surface`]) with independent Gaussian
/// noise of `std` m on every coordinate.
fn noisy_surface(b: &Box3, std: f64, rng: &mut ChaCha8Rng) -> PointCloud {
    let points = surface(b)
        .into_iter()
        .map(|[x, y, z, i]| {
            let mut jitter = || (std * rng.sample::<f64, _>(StandardNormal)) as f32;
            [x + jitter(), y + jitter(), z + jitter(), i]
        })
        .collect();
    PointCloud::from_points(points)
}

/// Tracks `truth[0]` through `clouds` (frame 0's first) and returns the mean
/// centre error over the tracked frames 1.. .
fn mean_error(tracker: &mut impl BatchTracker, truth: &[Box3], clouds: &[PointCloud]) -> f64 {
    tracker.start(0, 7, &truth[0], &clouds[0]).unwrap();
    let errors: Vec<f64> = truth[1..]
        .iter()
        .zip(&clouds[1..])
        .map(|(gt, cloud)| {
            let pred = tracker.step(&[(0, cloud)]).unwrap()[0].pred;
            (pred.center - gt.center).length()
        })
        .collect();
    errors.iter().sum::<f64>() / errors.len() as f64
}

/// A car-sized box at `center` heading along `yaw`.
fn car_at(center: DVec3, yaw: f64) -> Box3 {
    Box3::new(center, DVec3::new(1.9, 4.5, 1.6), yaw)
}

/// The mean centre errors (Kalman, zero motion) on the boxes `truth`, seen
/// on their visible faces with 3 cm of noise drawn from test `name`'s
/// seeded generator.
fn kalman_and_zero_errors(name: &str, truth: &[Box3]) -> (f64, f64) {
    let mut rng = common::rng(name);
    let clouds: Vec<PointCloud> = truth
        .iter()
        .map(|b| noisy_surface(b, 0.03, &mut rng))
        .collect();
    let kalman = mean_error(&mut KalmanTracker::default(), truth, &clouds);
    let zero = mean_error(&mut ZeroTracker::default(), truth, &clouds);
    println!("{name}: mean centre error kalman {kalman:.4} m, zero motion {zero:.4} m");
    (kalman, zero)
}

/// Allowance of the parked-car test over zero motion's error, m.
const PARKED_TOLERANCE: f64 = 0.05;

#[test]
fn a_parked_car_seen_on_two_faces_does_not_drift() {
    // The absolute centroid of these points sits about 1.2 m from the
    // centre (on the two visible faces); a filter fed it slides there.
    let parked = car_at(DVec3::new(12.0, -4.0, 0.8), 0.4);
    let (kalman, zero) = kalman_and_zero_errors("parked car", &[parked; 20]);
    assert!(
        kalman <= zero + PARKED_TOLERANCE,
        "kalman {kalman} m vs zero motion {zero} m (+{PARKED_TOLERANCE} m allowed)"
    );
}

#[test]
fn a_moving_car_seen_on_two_faces_is_followed() {
    let yaw = 0.3f64;
    let v = 1.5 * DVec3::new(yaw.cos(), yaw.sin(), 0.0);
    let truth: Vec<Box3> = (0..12)
        .map(|t| car_at(DVec3::new(10.0, 3.0, 0.8) + v * t as f64, yaw))
        .collect();
    let (kalman, zero) = kalman_and_zero_errors("moving car", &truth);
    // Zero motion is off by 1.5 m per frame, 9 m on average; the filter
    // keeps the lag of its first frames (about 0.7 m), having no absolute
    // measurement.
    assert!(
        kalman < 0.1 * zero,
        "kalman {kalman} m is not clearly below zero motion's {zero} m"
    );
}

#[test]
fn slots_are_isolated_and_unknown_slots_are_errors() {
    let a = Box3::new(DVec3::new(0.0, 0.0, 0.0), DVec3::ONE, 0.0);
    let b = Box3::new(DVec3::new(30.0, 5.0, 0.0), DVec3::ONE, 1.0);
    let clouds_a: Vec<PointCloud> = (1..6)
        .map(|t| blob(a.center + DVec3::X * 0.5 * t as f64))
        .collect();
    let clouds_b: Vec<PointCloud> = (1..6)
        .map(|t| blob(b.center - DVec3::Y * 0.4 * t as f64))
        .collect();
    let mut together = KalmanTracker::new(KalmanConfig::default());
    together.start(0, 1, &a, &clouds_a[0]).unwrap();
    together.start(3, 2, &b, &clouds_b[0]).unwrap();
    let mut alone = KalmanTracker::new(KalmanConfig::default());
    alone.start(0, 1, &a, &clouds_a[0]).unwrap();
    for (ca, cb) in clouds_a.iter().zip(&clouds_b) {
        let both = together.step(&[(0, ca), (3, cb)]).unwrap();
        let single = alone.step(&[(0, ca)]).unwrap();
        assert_eq!(both[0], single[0]);
    }
    assert!(together.step(&[(1, &clouds_a[0])]).is_err());
    assert!(together.step(&[(99, &clouds_a[0])]).is_err());
}
