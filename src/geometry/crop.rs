//! Point-in-box tests and the three crops of docs/data-and-metrics.md §1.3.

use glam::{DMat3, DVec3, Vec3};

use super::cloud::{rotate_f32, translate_f32};
use super::{Box3, PointCloud};

/// The search-range box (docs/data-and-metrics.md §1.3) `[x0, y0, z0, x1, y1, z1]` for
/// [`crop_pc_in_range`].
pub type CropRange = [f64; 6];

/// Inclusive points-in-box test (`points_in_box(B, P, f)`): corners of `b`
/// with size·`wlh_factor`; p1 = corner 0, i = c4 − p1, j = c1 − p1,
/// k = c3 − p1, v = p − p1; inside iff 0 ≤ i·v ≤ i·i and likewise for j, k.
/// Returns one flag per point of `cloud`.
pub fn points_in_box(b: &Box3, cloud: &PointCloud, wlh_factor: f64) -> Vec<bool> {
    let c = b.scaled_corners(wlh_factor);
    let p1 = c[0];
    let axes = [c[4] - p1, c[1] - p1, c[3] - p1];
    let norms = axes.map(|a| a.dot(a));
    (0..cloud.len())
        .map(|n| {
            let v = cloud.xyz(n) - p1;
            axes.iter().zip(norms).all(|(a, aa)| {
                let d = a.dot(v);
                0.0 <= d && d <= aa
            })
        })
        .collect()
}

/// Number of points of `cloud` inside `b` scaled by `wlh_factor`
/// (inclusive test of [`points_in_box`]).
pub fn count_points_in_box(b: &Box3, cloud: &PointCloud, wlh_factor: f64) -> usize {
    points_in_box(b, cloud, wlh_factor)
        .into_iter()
        .filter(|&inside| inside)
        .count()
}

/// `crop_pc_axis_aligned(pc, B, offset, scale)`: the per-world-axis min/max
/// over the 8 corners of `b` (size × `scale`), widened by ∓`offset`; keeps
/// points with min < p < max (strict) on x, y and z. The result stays in the
/// input frame.
pub fn crop_pc_axis_aligned(cloud: &PointCloud, b: &Box3, offset: f64, scale: f64) -> PointCloud {
    let corners = b.scaled_corners(scale);
    let lo = corners.iter().fold(DVec3::INFINITY, |m, c| m.min(*c)) - DVec3::splat(offset);
    let hi = corners.iter().fold(DVec3::NEG_INFINITY, |m, c| m.max(*c)) + DVec3::splat(offset);
    cloud.filter(|p| {
        let v = DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64);
        v.cmpgt(lo).all() && v.cmplt(hi).all()
    })
}

/// `crop_pc_in_range(pc, B, r)`: moves the points into `b`'s local frame
/// (translate by −c in f32, then rotate by Rᵀ in f64 rounded to f32, as the
/// reference's f32 arrays do),
/// then keeps x0 < x < x1, y0 < y < y1, z0 < z < z1 (strict, in f32 like
/// NumPy's array-vs-float comparison). The result is in
/// `b`'s local frame with intensity carried over.
pub fn crop_pc_in_range(cloud: &PointCloud, b: &Box3, range: &CropRange) -> PointCloud {
    // A Python float bound against an f32 array compares in f32.
    let lo = Vec3::new(range[0] as f32, range[1] as f32, range[2] as f32);
    let hi = Vec3::new(range[3] as f32, range[4] as f32, range[5] as f32);
    let to_local = DMat3::from_rotation_z(b.yaw).transpose();
    let shift = (-b.center).as_vec3();
    let kept = cloud
        .points()
        .iter()
        .filter_map(|p| {
            let moved = translate_f32([p[0], p[1], p[2]], shift);
            let [x, y, z] = rotate_f32(&to_local, [moved[0], moved[1], moved[2], 0.0]);
            let v = Vec3::new(x, y, z);
            let inside = v.cmpgt(lo).all() && v.cmplt(hi).all();
            inside.then_some([x, y, z, p[3]])
        })
        .collect();
    PointCloud::from_points(kept)
}
