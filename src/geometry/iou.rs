//! 3D IoU (two height conventions) and center distance, docs/data-and-metrics.md §2.1–2.2.

use parry2d_f64::na::Point2;
use parry2d_f64::transformation::convex_polygons_intersection;

use super::Box3;
use super::box3::BOTTOM_CORNERS;

/// Which vertical interval a box occupies when computing 3D IoU.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum IouMode {
    /// The published protocol (Open3DSOT `estimateOverlap`): each box spans
    /// [c_z − h, c_z] (**QUIRK**, docs/data-and-metrics.md §2.2). Reported Success uses this.
    #[default]
    Open3dSot,
    /// The true geometric interval [c_z − h/2, c_z + h/2].
    Exact,
}

/// The bird's-eye-view footprint of `b`: its bottom corners (x, y) in ring
/// order [2, 3, 7, 6].
fn bev_polygon(b: &Box3) -> [Point2<f64>; 4] {
    let c = b.corners();
    BOTTOM_CORNERS.map(|k| Point2::new(c[k].x, c[k].y))
}

/// Two clipper vertices closer than this (metres) are the same vertex.
const SAME_VERTEX: f64 = 1e-9;

/// Area of the intersection of the two boxes' BEV footprints.
///
/// Both footprints are shifted by `a`'s center first, so that large global
/// coordinates do not cost precision. Parry's clipper can report a vertex
/// twice, or (for identical polygons) walk the ring twice: repeated
/// neighbours are skipped and the ring ends when its first vertex recurs.
pub fn bev_intersection_area(a: &Box3, b: &Box3) -> f64 {
    let origin = Point2::new(a.center.x, a.center.y);
    let shift = |p: [Point2<f64>; 4]| p.map(|v| Point2::from(v - origin));
    let pa = shift(bev_polygon(a));
    let pb = shift(bev_polygon(b));
    // Two convex quadrilaterals intersect in at most 8 vertices.
    let mut ring = [Point2::origin(); 8];
    let mut n = 0;
    let mut closed = false;
    convex_polygons_intersection(&pa, &pb, |loc_a, loc_b| {
        let point = match (loc_a, loc_b) {
            (Some(l), _) => l.to_point(&pa),
            (None, Some(l)) => l.to_point(&pb),
            (None, None) => return,
        };
        let same = |q: &Point2<f64>| (point - q).norm() < SAME_VERTEX;
        if closed || (n > 0 && same(&ring[n - 1])) {
            return;
        }
        if n > 0 && same(&ring[0]) || n == ring.len() {
            closed = true;
            return;
        }
        ring[n] = point;
        n += 1;
    });
    shoelace_area(&ring[..n])
}

/// Absolute area of a simple polygon given as a vertex ring.
fn shoelace_area(ring: &[Point2<f64>]) -> f64 {
    if ring.len() < 3 {
        return 0.0;
    }
    let twice: f64 = (0..ring.len())
        .map(|i| {
            let p = ring[i];
            let q = ring[(i + 1) % ring.len()];
            p.x * q.y - q.x * p.y
        })
        .sum();
    0.5 * twice.abs()
}

/// Overlap of the boxes' vertical intervals under `mode`.
fn vertical_overlap(a: &Box3, b: &Box3, mode: IouMode) -> f64 {
    let (a_lo, a_hi, b_lo, b_hi) = match mode {
        IouMode::Open3dSot => (
            a.center.z - a.h(),
            a.center.z,
            b.center.z - b.h(),
            b.center.z,
        ),
        IouMode::Exact => (
            a.center.z - 0.5 * a.h(),
            a.center.z + 0.5 * a.h(),
            b.center.z - 0.5 * b.h(),
            b.center.z + 0.5 * b.h(),
        ),
    };
    (a_hi.min(b_hi) - a_lo.max(b_lo)).max(0.0)
}

/// 3D IoU of two upright boxes: I = BEV-intersection · vertical overlap,
/// IoU = I / (V_a + V_b − I), volumes from w·l·h. Symmetric. Returns 0.0
/// when a box has a non-finite field or the union is not positive (the
/// reference's "any error gives 0.0").
pub fn iou_3d(a: &Box3, b: &Box3, mode: IouMode) -> f64 {
    if a.validated().is_err() || b.validated().is_err() {
        return 0.0;
    }
    let o_z = vertical_overlap(a, b, mode);
    if o_z == 0.0 {
        return 0.0;
    }
    let inter = bev_intersection_area(a, b) * o_z;
    let union = a.volume() + b.volume() - inter;
    if union > 0.0 { inter / union } else { 0.0 }
}

/// Euclidean distance between the two centers, z included (docs/data-and-metrics.md §2.1).
pub fn center_distance(a: &Box3, b: &Box3) -> f64 {
    a.center.distance(b.center)
}
