//! Point-in-box tests and the three crops of spec §1.

use glam::DVec3;

use super::{Box3, PointCloud};

/// The spec's search-range box `[x0, y0, z0, x1, y1, z1]` for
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

/// `crop_pc_in_range(pc, B, r)`: moves the points into `b`'s local frame,
/// then keeps x0 < x < x1, y0 < y < y1, z0 < z < z1 (strict). The result is in
/// `b`'s local frame with intensity carried over.
pub fn crop_pc_in_range(cloud: &PointCloud, b: &Box3, range: &CropRange) -> PointCloud {
    let lo = DVec3::new(range[0], range[1], range[2]);
    let hi = DVec3::new(range[3], range[4], range[5]);
    let kept = cloud
        .points()
        .iter()
        .filter_map(|p| {
            let v = b.to_local(DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64));
            let inside = v.cmpgt(lo).all() && v.cmplt(hi).all();
            inside.then(|| [v.x as f32, v.y as f32, v.z as f32, p[3]])
        })
        .collect();
    PointCloud::from_points(kept)
}
