//! The Kalman baseline: the ICP shift on a non-periodic point set, a parked
//! car held exactly (as zero motion holds it) although its points change
//! every scan, a moving car followed once the still test fails, coasting
//! through empty frames, slot isolation and the unknown-slot error.
//!
//! The noisy tests print their seed; `TRAJTRACK_SEED=<u64>` replays one.
//! Test objects are sampled afresh at random every frame, as a scan samples
//! a surface: a regular grid would let ICP lock onto a shift of one grid
//! step.

use crate::common;

use glam::DVec3;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use trajtrack::geometry::{Box3, PointCloud};
use trajtrack::tracker::BatchTracker;
use trajtrack::tracker::kalman::{KalmanConfig, KalmanTracker, icp_shift};
use trajtrack::tracker::zero::ZeroTracker;

/// `n` points drawn uniformly on the two faces of `b` that face the sensor
/// (its −y side and −x end), above the bottom 0.4 m (so above the ground
/// clearance), with Gaussian noise of `std` m on every coordinate.
fn scan(b: &Box3, n: usize, std: f64, rng: &mut ChaCha8Rng) -> PointCloud {
    let points = (0..n)
        .map(|k| {
            let u: f64 = rng.random::<f64>() - 0.5;
            let v: f64 = 0.4 / b.h() + rng.random::<f64>() * (1.0 - 0.4 / b.h()) - 0.5;
            let local = if k % 2 == 0 {
                DVec3::new(u * b.l(), -b.w() / 2.0, v * b.h())
            } else {
                DVec3::new(-b.l() / 2.0, u * b.w(), v * b.h())
            };
            let mut jitter = || std * rng.sample::<f64, _>(StandardNormal);
            let p = b.to_parent(local) + DVec3::new(jitter(), jitter(), jitter());
            [p.x as f32, p.y as f32, p.z as f32, 1.0]
        })
        .collect();
    PointCloud::from_points(points)
}

/// A car-sized box at `center` heading along `yaw`.
fn car_at(center: DVec3, yaw: f64) -> Box3 {
    Box3::new(center, DVec3::new(1.9, 4.5, 1.6), yaw)
}

/// Tracks `truth[0]` through `clouds` (frame 0's first); the predicted
/// boxes of frames 1.. .
fn track(tracker: &mut impl BatchTracker, truth: &[Box3], clouds: &[PointCloud]) -> Vec<Box3> {
    tracker.start(0, 7, &truth[0], &clouds[0]).unwrap();
    clouds[1..]
        .iter()
        .map(|cloud| tracker.step(&[(0, cloud)]).unwrap()[0].pred)
        .collect()
}

fn mean_error(pred: &[Box3], truth: &[Box3]) -> f64 {
    let sum: f64 = pred
        .iter()
        .zip(&truth[1..])
        .map(|(p, gt)| (p.center - gt.center).length())
        .sum();
    sum / pred.len() as f64
}

#[test]
fn icp_recovers_a_translation_of_a_random_point_set() {
    let mut rng = common::rng("icp translation");
    let source: Vec<DVec3> = (0..400)
        .map(|_| {
            DVec3::new(
                rng.random::<f64>() * 4.0,
                rng.random::<f64>() * 2.0,
                rng.random::<f64>(),
            )
        })
        .collect();
    let t = DVec3::new(0.23, -0.17, 0.05);
    // The target is a different draw of points near the moved surface:
    // the moved source with 1 cm of noise, in another order.
    let mut target: Vec<DVec3> = source
        .iter()
        .map(|p| {
            *p + t
                + 0.01
                    * DVec3::new(
                        rng.sample(StandardNormal),
                        rng.sample(StandardNormal),
                        rng.sample(StandardNormal),
                    )
        })
        .collect();
    target.reverse();
    let shift = icp_shift(&source, &target, DVec3::ZERO, 0.5).expect("a shift");
    println!(
        "icp: {:?} (true {t:?}), {} of {} matched",
        shift.t, shift.matched, shift.used
    );
    // Tolerance: 2 cm, twice the noise, on every axis.
    assert!(
        (shift.t - t).abs().max_element() < 0.02,
        "{:?} vs {t:?}",
        shift.t
    );
    assert!(2 * shift.matched >= shift.used);
    assert_eq!(icp_shift(&[], &target, DVec3::ZERO, 0.5), None);
    assert_eq!(icp_shift(&source, &[], DVec3::ZERO, 0.5), None);
    // Nothing within the match distance: no shift.
    let far: Vec<DVec3> = target.iter().map(|p| *p + DVec3::splat(10.0)).collect();
    assert_eq!(icp_shift(&source, &far, DVec3::ZERO, 0.5), None);
}

#[test]
fn a_parked_car_is_held_exactly_although_its_points_change_every_scan() {
    // The absolute centroid of these points sits about 1.2 m from the
    // centre (on the two visible faces), and each scan samples other
    // points: a filter fed either the centroid or its shift wanders.
    let parked = car_at(DVec3::new(12.0, -4.0, 0.8), 0.4);
    let mut rng = common::rng("parked car");
    let clouds: Vec<PointCloud> = (0..40)
        .map(|_| scan(&parked, 200, 0.03, &mut rng))
        .collect();
    let truth = [parked; 40];
    let kalman = track(&mut KalmanTracker::default(), &truth, &clouds);
    let zero = track(&mut ZeroTracker::default(), &truth, &clouds);
    assert_eq!(kalman, zero, "the Kalman baseline moved a parked car");
}

/// The first frame (1-based) whose box is not the first box.
fn first_move(pred: &[Box3], first: &Box3) -> Option<usize> {
    pred.iter().position(|b| b != first).map(|i| i + 1)
}

#[test]
fn a_moving_car_is_followed_once_the_still_test_fails() {
    // 0.8 m per frame (8 m/s at KITTI's 10 Hz), seen on two flat faces: the
    // hardest case for a shift measurement, since ICP between scans of a
    // face sliding along itself finds no shift and only the end face
    // carries the motion.
    let yaw = 0.3f64;
    let v = 0.8 * DVec3::new(yaw.cos(), yaw.sin(), 0.0);
    let truth: Vec<Box3> = (0..30)
        .map(|t| car_at(DVec3::new(10.0, 3.0, 0.8) + v * t as f64, yaw))
        .collect();
    let mut rng = common::rng("moving car");
    let clouds: Vec<PointCloud> = truth.iter().map(|b| scan(b, 200, 0.03, &mut rng)).collect();
    let cfg = KalmanConfig::default();
    let kalman = track(&mut KalmanTracker::new(cfg), &truth, &clouds);
    let zero = track(&mut ZeroTracker::default(), &truth, &clouds);
    let (k, z) = (mean_error(&kalman, &truth), mean_error(&zero, &truth));
    let moved = first_move(&kalman, &truth[0]);
    let last = (kalman[kalman.len() - 1].center - truth[truth.len() - 1].center).length();
    println!(
        "moving car: mean centre error kalman {k:.3} m, zero motion {z:.3} m; \
         box first moved at frame {moved:?}, last frame off by {last:.3} m"
    );
    // Held at least until `moving_frames` still tests failed, and moving
    // within the first third of the track.
    let moved = moved.expect("the box never moved");
    assert!(
        (cfg.moving_frames..=10).contains(&moved),
        "first moved at frame {moved}"
    );
    // Zero motion is off by 12 m on average; the Kalman box by a fifth of it
    // at most (its early frames are held, and the shift it missed while the
    // velocity was unknown stays in the position).
    assert!(
        k < 0.2 * z,
        "kalman {k} m is not clearly below zero motion's {z} m"
    );
    assert!(last < 2.5, "last frame off by {last} m");
    // Height and size stay the first frame's.
    assert!(
        kalman
            .iter()
            .all(|b| b.center.z == truth[0].center.z && b.size == truth[0].size)
    );
}

#[test]
fn a_moving_car_coasts_through_empty_frames() {
    let v = DVec3::new(0.6, 0.1, 0.0);
    let truth: Vec<Box3> = (0..25)
        .map(|t| car_at(DVec3::new(8.0, -2.0, 0.8) + v * t as f64, 0.0))
        .collect();
    let mut rng = common::rng("coasting car");
    let mut clouds: Vec<PointCloud> = truth.iter().map(|b| scan(b, 150, 0.02, &mut rng)).collect();
    clouds.push(PointCloud::from_points(Vec::new()));
    clouds.push(PointCloud::from_points(Vec::new()));
    let pred = track(&mut KalmanTracker::default(), &truth, &clouds);
    let n = pred.len();
    let last_seen = pred[n - 3];
    let steps = [
        pred[n - 2].center - last_seen.center,
        pred[n - 1].center - pred[n - 2].center,
    ];
    println!(
        "coasting car: last seen at {:?} (truth {:?}), coasted {steps:?}",
        last_seen.center, truth[24].center
    );
    assert!(first_move(&pred, &truth[0]).is_some(), "never moved");
    // The empty frames: the box moves on at the learned velocity (10 cm).
    for step in steps {
        assert!(
            (step - v).length() < 0.1,
            "coasted {step:?}, velocity {v:?}"
        );
    }
}

#[test]
fn slots_are_isolated_and_unknown_slots_are_errors() {
    let a = car_at(DVec3::new(0.0, 0.0, 0.8), 0.0);
    let b = car_at(DVec3::new(30.0, 5.0, 0.8), 1.0);
    let mut rng = common::rng("kalman slots");
    let clouds_a: Vec<PointCloud> = (0..8)
        .map(|t| {
            scan(
                &car_at(a.center + DVec3::X * 0.5 * t as f64, 0.0),
                120,
                0.02,
                &mut rng,
            )
        })
        .collect();
    let clouds_b: Vec<PointCloud> = (0..8)
        .map(|t| {
            scan(
                &car_at(b.center - DVec3::Y * 0.4 * t as f64, 1.0),
                120,
                0.02,
                &mut rng,
            )
        })
        .collect();
    let mut together = KalmanTracker::new(KalmanConfig::default());
    together.start(0, 1, &a, &clouds_a[0]).unwrap();
    together.start(3, 2, &b, &clouds_b[0]).unwrap();
    let mut alone = KalmanTracker::new(KalmanConfig::default());
    alone.start(0, 1, &a, &clouds_a[0]).unwrap();
    for (ca, cb) in clouds_a[1..].iter().zip(&clouds_b[1..]) {
        let both = together.step(&[(0, ca), (3, cb)]).unwrap();
        let single = alone.step(&[(0, ca)]).unwrap();
        assert_eq!(both[0], single[0]);
    }
    assert!(together.step(&[(1, &clouds_a[0])]).is_err());
    assert!(together.step(&[(99, &clouds_a[0])]).is_err());
}
