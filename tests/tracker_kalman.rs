//! The Kalman baseline: convergence on a constant-velocity target, coasting
//! through empty frames, slot isolation and the unknown-slot error.

use glam::DVec3;
use trajtrack::geometry::{Box3, PointCloud};
use trajtrack::tracker::BatchTracker;
use trajtrack::tracker::kalman::{KalmanConfig, KalmanTracker};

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
