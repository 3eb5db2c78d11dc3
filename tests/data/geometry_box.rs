//! Box conventions, offsets, crops and IoU against the unit vectors of
//! `docs/data-and-metrics.md` §8 (tolerances stated per assertion).

use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};

use glam::DVec3;
use trajtrack::geometry::{
    Box3, GeometryError, IouMode, PointCloud, Pose, center_distance, count_points_in_box,
    crop_pc_axis_aligned, crop_pc_in_range, iou_3d, points_in_box,
};

const EPS: f64 = 1e-9;

fn b(c: [f64; 3], wlh: [f64; 3], yaw_deg: f64) -> Box3 {
    Box3::new(
        DVec3::from_array(c),
        DVec3::from_array(wlh),
        yaw_deg.to_radians(),
    )
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

#[test]
fn vector_1_shifted_boxes() {
    let a = b([0.0, 0.0, 0.0], [2.0, 4.0, 1.5], 0.0);
    let bb = b([1.0, 0.0, 0.0], [2.0, 4.0, 1.5], 0.0);
    assert!(close(iou_3d(&a, &bb, IouMode::Open3dSot), 0.6, EPS));
    assert!(close(iou_3d(&bb, &a, IouMode::Open3dSot), 0.6, EPS));
    assert!(close(center_distance(&a, &bb), 1.0, EPS));
}

#[test]
fn vector_2_octagon() {
    let a = b([0.0; 3], [2.0, 2.0, 2.0], 0.0);
    let bb = b([0.0; 3], [2.0, 2.0, 2.0], 45.0);
    let area = trajtrack::geometry::bev_intersection_area(&a, &bb);
    assert!(close(area, 8.0 * (2f64.sqrt() - 1.0), 1e-12), "{area}");
    let iou = iou_3d(&a, &bb, IouMode::Open3dSot);
    assert!(close(iou, 0.7071067811865472, 1e-12), "{iou}");
}

#[test]
fn vector_3_height_quirk() {
    let a = b([0.0; 3], [2.0, 4.0, 2.0], 0.0);
    let bb = b([0.0, 0.0, 0.5], [2.0, 4.0, 1.0], 0.0);
    assert!(close(iou_3d(&a, &bb, IouMode::Open3dSot), 0.2, EPS));
    assert!(close(iou_3d(&a, &bb, IouMode::Exact), 0.5, EPS));
}

#[test]
fn vector_4_rotated_shifted() {
    let a = b([0.0; 3], [2.0, 4.0, 1.5], 0.0);
    let bb = b([0.5, 0.5, 0.3], [2.0, 4.0, 1.5], 90.0);
    assert!(close(iou_3d(&a, &bb, IouMode::Open3dSot), 0.25, EPS));
    assert!(close(center_distance(&a, &bb), 0.59f64.sqrt(), EPS));
    assert!(close(center_distance(&a, &bb), 0.76811457, 1e-8));
}

#[test]
fn vector_5_zero_overlap() {
    let a = b([0.0; 3], [2.0, 4.0, 1.5], 0.0);
    for mode in [IouMode::Open3dSot, IouMode::Exact] {
        assert_eq!(
            iou_3d(&a, &b([5.0, 0.0, 0.0], [2.0, 4.0, 1.5], 0.0), mode),
            0.0
        );
        assert_eq!(
            iou_3d(&a, &b([0.0, 0.0, 2.0], [2.0, 4.0, 1.5], 0.0), mode),
            0.0
        );
    }
}

#[test]
fn self_iou_is_one_and_touching_is_zero() {
    let a = b([3.0, -2.0, 1.0], [1.7, 4.2, 1.6], 33.0);
    for mode in [IouMode::Open3dSot, IouMode::Exact] {
        assert!(close(iou_3d(&a, &a, mode), 1.0, 1e-12));
    }
    let touching = b([0.0, 2.0, 0.0], [2.0, 4.0, 1.5], 0.0);
    let base = b([0.0; 3], [2.0, 4.0, 1.5], 0.0);
    assert!(close(iou_3d(&base, &touching, IouMode::Exact), 0.0, 1e-12));
    // A box inside another: IoU = V_small / V_big.
    let inner = b([0.0; 3], [1.0, 2.0, 1.5], 0.0);
    assert!(close(iou_3d(&base, &inner, IouMode::Exact), 0.25, EPS));
}

#[test]
fn nan_box_gives_zero_iou_and_is_rejected() {
    let a = b([0.0; 3], [2.0, 4.0, 1.5], 0.0);
    let nan = b([f64::NAN, 0.0, 0.0], [2.0, 4.0, 1.5], 0.0);
    assert_eq!(iou_3d(&a, &nan, IouMode::Open3dSot), 0.0);
    assert!(matches!(nan.validated(), Err(GeometryError::NonFinite(_))));
    let neg = b([0.0; 3], [-2.0, 4.0, 1.5], 0.0);
    assert!(matches!(
        neg.validated(),
        Err(GeometryError::NegativeSize(_))
    ));
}

#[test]
fn vector_6_offset_box() {
    let r = b([10.0, 5.0, 1.0], [2.0, 4.0, 1.5], 90.0);
    let o1 = r.offset(DVec3::new(1.0, 0.0, 0.0), 0.0);
    assert!(o1.center.distance(DVec3::new(10.0, 6.0, 1.0)) < EPS);
    assert!(close(o1.yaw, FRAC_PI_2, EPS));
    let o2 = r.offset(DVec3::new(1.0, 2.0, 0.5), 30.0);
    assert!(o2.center.distance(DVec3::new(8.0, 6.0, 1.5)) < EPS);
    assert!(close(o2.yaw, 120f64.to_radians(), EPS));
    let q = o2.quaternion();
    let want = [0.5, 0.0, 0.0, 0.8660254037844386];
    assert!(
        q.iter().zip(want).all(|(a, b)| close(*a, b, 1e-12)),
        "{q:?}"
    );
}

#[test]
fn vector_7_crop_in_range() {
    let r = b([10.0, 5.0, 0.0], [2.0, 4.0, 1.5], 90.0);
    let car = [-4.8, -4.8, -1.5, 4.8, 4.8, 1.5];
    let pc = PointCloud::from_points(vec![
        [10.0, 8.0, 0.5, 7.0],
        [10.0, 10.0, 0.0, 1.0],
        [14.0, 5.0, 0.0, 2.0],
    ]);
    let out = crop_pc_in_range(&pc, &r, &car);
    assert_eq!(out.len(), 2);
    let [p0, p1] = [out.points()[0], out.points()[1]];
    let tol = 1e-5;
    assert!((p0[0] - 3.0).abs() < tol && p0[1].abs() < tol && (p0[2] - 0.5).abs() < tol);
    assert_eq!(p0[3], 7.0);
    assert!(p1[0].abs() < tol && (p1[1] + 4.0).abs() < tol && p1[2].abs() < tol);
}

#[test]
fn quaternion_round_trip_and_yaw_formula() {
    for deg in [-170.0, -90.0, 0.0, 12.5, 90.0, 179.0] {
        let bx = b([1.0, 2.0, 3.0], [1.0, 2.0, 3.0], deg);
        let back = Box3::from_quaternion(bx.center, bx.size, bx.quaternion()).unwrap();
        assert!(close(back.yaw, bx.yaw, 1e-12), "{deg}");
        // q and −q are the same rotation.
        let neg = bx.quaternion().map(|v| -v);
        let back = Box3::from_quaternion(bx.center, bx.size, neg).unwrap();
        assert!(close(back.yaw, bx.yaw, 1e-12), "{deg}");
    }
    // Unnormalised quaternions are normalised first.
    let q = [2.0 * (PI / 8.0).cos(), 0.0, 0.0, 2.0 * (PI / 8.0).sin()];
    let bx = Box3::from_quaternion(DVec3::ZERO, DVec3::ONE, q).unwrap();
    assert!(close(bx.yaw, FRAC_PI_4, 1e-12));
    let tilted = [0.9, 0.3, 0.0, 0.1];
    assert!(matches!(
        Box3::from_quaternion(DVec3::ZERO, DVec3::ONE, tilted),
        Err(GeometryError::NotUpright(_))
    ));
    assert!(Box3::from_quaternion(DVec3::ZERO, DVec3::ONE, [0.0; 4]).is_err());
    assert!(Box3::from_quaternion(DVec3::ZERO, DVec3::ONE, [f64::NAN, 0.0, 0.0, 1.0]).is_err());
}

#[test]
fn signed_angle_wraps_and_ignores_sign_of_q() {
    assert_eq!(b([0.0; 3], [1.0; 3], 0.0).signed_angle(), 0.0);
    assert!(close(
        b([0.0; 3], [1.0; 3], 30.0).signed_angle(),
        30f64.to_radians(),
        1e-12
    ));
    assert!(close(
        b([0.0; 3], [1.0; 3], -30.0).signed_angle(),
        -30f64.to_radians(),
        1e-12
    ));
    // 200° is −160° after wrapping.
    assert!(close(
        b([0.0; 3], [1.0; 3], 200.0).signed_angle(),
        -160f64.to_radians(),
        1e-12
    ));
}

#[test]
fn corners_follow_the_sign_order() {
    let bx = b([1.0, 2.0, 3.0], [2.0, 4.0, 6.0], 90.0);
    let c = bx.corners();
    // Local corner 0 = (+l/2, +w/2, +h/2) = (2, 1, 3); R(90°) maps (x, y) → (−y, x).
    let want0 = DVec3::new(1.0 - 1.0, 2.0 + 2.0, 6.0);
    assert!(c[0].distance(want0) < EPS, "{:?}", c[0]);
    // Corner 6 = (−l/2, −w/2, −h/2) = (−2, −1, −3) → (1, −2, −3) + c.
    assert!(c[6].distance(DVec3::new(2.0, 0.0, 0.0)) < EPS, "{:?}", c[6]);
    // Bottom ring [2, 3, 7, 6] is at z = c_z − h/2.
    for k in [2, 3, 6, 7] {
        assert!(close(c[k].z, 0.0, EPS));
    }
}

#[test]
fn box_into_reference_frame_is_canonical_for_itself() {
    let r = b([3.0, 4.0, 1.0], [2.0, 4.0, 1.5], 40.0);
    let own = r.in_frame_of(&r);
    assert!(own.center.length() < EPS && own.yaw.abs() < EPS);
    let x = r.offset(DVec3::new(1.0, -2.0, 0.5), 10.0);
    let local = x.in_frame_of(&r);
    assert!(local.center.distance(DVec3::new(1.0, -2.0, 0.5)) < EPS);
    assert!(close(local.yaw, 10f64.to_radians(), EPS));
}

#[test]
fn points_in_box_is_inclusive() {
    let bx = b([0.0; 3], [2.0, 4.0, 2.0], 0.0);
    let pc = PointCloud::from_points(vec![
        [2.0, 1.0, 1.0, 0.0],  // on a corner: inside
        [0.0, 0.0, 0.0, 0.0],  // center
        [2.01, 0.0, 0.0, 0.0], // just outside in x
        [0.0, 0.0, -1.0, 0.0], // on the bottom face
    ]);
    assert_eq!(points_in_box(&bx, &pc, 1.0), vec![true, true, false, true]);
    assert_eq!(count_points_in_box(&bx, &pc, 1.25), 4);
}

#[test]
fn axis_aligned_crop_is_strict_and_widened() {
    let bx = b([0.0; 3], [2.0, 2.0, 2.0], 45.0);
    // Rotated 45°, the corners reach ±√2 in x and y; z spans ±1.
    let s = 2f64.sqrt() as f32;
    let pc = PointCloud::from_points(vec![
        [s - 0.01, 0.0, 0.0, 1.0],
        [s + 0.01, 0.0, 0.0, 2.0],
        [0.0, 0.0, 1.0, 3.0], // on the z bound: strict test drops it
        [0.0, 0.0, 0.99, 4.0],
    ]);
    let out = crop_pc_axis_aligned(&pc, &bx, 0.0, 1.0);
    let kept: Vec<f32> = out.points().iter().map(|p| p[3]).collect();
    assert_eq!(kept, vec![1.0, 4.0]);
    let wide = crop_pc_axis_aligned(&pc, &bx, 0.5, 1.0);
    assert_eq!(wide.len(), 4);
}

#[test]
fn cloud_drops_and_counts_non_finite_rows() {
    let pc = PointCloud::from_points(vec![
        [1.0, 2.0, 3.0, 4.0],
        [f32::NAN, 0.0, 0.0, 0.0],
        [0.0, f32::INFINITY, 0.0, 0.0],
        [0.0, 0.0, 0.0, f32::NEG_INFINITY],
    ]);
    assert_eq!(pc.len(), 1);
    assert_eq!(pc.dropped(), 3);
}

#[test]
fn pose_compose_inverse_and_box_transform() {
    let p = Pose::from_yaw(DVec3::new(1.0, 2.0, 0.0), 0.7);
    let q = Pose::from_wxyz([0.5, -1.0, 1.8], [0.7, 0.0, 0.0, -0.7]).unwrap();
    let pq = p.compose(&q);
    let x = DVec3::new(3.0, -4.0, 5.0);
    assert!(pq.apply(x).distance(p.apply(q.apply(x))) < 1e-12);
    assert!(pq.inverse().apply(pq.apply(x)).distance(x) < 1e-12);
    let bx = b([1.0, 1.0, 1.0], [1.0, 2.0, 1.0], 20.0);
    let moved = pq.apply_box(&bx).unwrap();
    assert!(moved.center.distance(pq.apply(bx.center)) < 1e-12);
    let back = pq.inverse().apply_box(&moved).unwrap();
    assert!(back.center.distance(bx.center) < 1e-12);
    assert!(close(back.yaw, bx.yaw, 1e-12));
    let tilt = Pose::from_wxyz([0.0; 3], [0.9, 0.4, 0.0, 0.0]).unwrap();
    assert!(tilt.apply_box(&bx).is_err());
    assert!(Pose::from_wxyz([f64::NAN, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]).is_err());
}
