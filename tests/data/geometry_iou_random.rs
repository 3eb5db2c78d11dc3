//! 3D IoU against an independent estimate on random rotated boxes:
//! Sutherland–Hodgman clipping of the BEV rectangles (a different algorithm
//! from parry's O'Rourke traversal) for the exact value, and dense grid
//! sampling as a coarse cross-check of both.
//!
//! The seed is printed; set `TRAJTRACK_TEST_SEED=<u64>` to replay a run.

use glam::{DVec2, DVec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use trajtrack::geometry::{Box3, IouMode, bev_intersection_area, iou_3d};

fn seed() -> u64 {
    let seed = std::env::var("TRAJTRACK_TEST_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| {
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map(|d| d.as_nanos() as u64)
                .unwrap_or(7)
        });
    println!("TRAJTRACK_TEST_SEED={seed}");
    seed
}

/// BEV rectangle of a box as a counter-clockwise ring, built from the box's
/// own axes (not from `Box3::corners`).
fn rectangle(b: &Box3) -> Vec<DVec2> {
    let (s, c) = b.yaw.sin_cos();
    let ex = DVec2::new(c, s) * (b.size.y / 2.0);
    let ey = DVec2::new(-s, c) * (b.size.x / 2.0);
    let o = b.center.truncate();
    vec![o - ex - ey, o + ex - ey, o + ex + ey, o - ex + ey]
}

/// Sutherland–Hodgman: clip `subject` by each edge of the convex CCW `clip`.
fn clip_area(subject: Vec<DVec2>, clip: &[DVec2]) -> f64 {
    let mut poly = subject;
    for i in 0..clip.len() {
        let (a, b) = (clip[i], clip[(i + 1) % clip.len()]);
        let side = |p: DVec2| (b - a).perp_dot(p - a);
        let input = std::mem::take(&mut poly);
        for j in 0..input.len() {
            let (p, q) = (input[j], input[(j + 1) % input.len()]);
            let (sp, sq) = (side(p), side(q));
            if sp >= 0.0 {
                poly.push(p);
            }
            if (sp >= 0.0) != (sq >= 0.0) {
                poly.push(p + (q - p) * (sp / (sp - sq)));
            }
        }
        if poly.is_empty() {
            return 0.0;
        }
    }
    let n = poly.len();
    0.5 * (0..n)
        .map(|i| poly[i].perp_dot(poly[(i + 1) % n]))
        .sum::<f64>()
        .abs()
}

fn reference_iou(a: &Box3, b: &Box3, open3d: bool) -> f64 {
    let area = clip_area(rectangle(a), &rectangle(b));
    let span = |x: &Box3| {
        if open3d {
            (x.center.z - x.size.z, x.center.z)
        } else {
            (x.center.z - x.size.z / 2.0, x.center.z + x.size.z / 2.0)
        }
    };
    let (a0, a1) = span(a);
    let (b0, b1) = span(b);
    let oz = (a1.min(b1) - a0.max(b0)).max(0.0);
    let inter = area * oz;
    let union = a.size.x * a.size.y * a.size.z + b.size.x * b.size.y * b.size.z - inter;
    inter / union
}

fn random_box(rng: &mut ChaCha8Rng) -> Box3 {
    Box3::new(
        DVec3::new(
            rng.random_range(-2.0..2.0),
            rng.random_range(-2.0..2.0),
            rng.random_range(-1.0..1.0),
        ),
        DVec3::new(
            rng.random_range(0.3..3.0),
            rng.random_range(0.3..6.0),
            rng.random_range(0.3..3.0),
        ),
        rng.random_range(-std::f64::consts::PI..std::f64::consts::PI),
    )
}

#[test]
fn iou_matches_sutherland_hodgman_on_random_boxes() {
    let mut rng = ChaCha8Rng::seed_from_u64(seed());
    let mut overlapping = 0;
    for case in 0..5000 {
        let a = random_box(&mut rng);
        // Every fifth pair shares a center and size, differing only in yaw.
        let b = if case % 5 == 0 {
            Box3::new(a.center, a.size, rng.random_range(-3.2..3.2))
        } else {
            random_box(&mut rng)
        };
        for (mode, open3d) in [(IouMode::Open3dSot, true), (IouMode::Exact, false)] {
            let got = iou_3d(&a, &b, mode);
            let want = reference_iou(&a, &b, open3d);
            // Both are exact up to rounding: 1e-9 absolute.
            assert!(
                (got - want).abs() < 1e-9,
                "case {case}: {a:?} {b:?} {mode:?}: {got} vs {want}"
            );
            assert!((iou_3d(&b, &a, mode) - got).abs() < 1e-12, "not symmetric");
        }
        overlapping += usize::from(iou_3d(&a, &b, IouMode::Exact) > 0.0);
    }
    assert!(
        overlapping > 1000,
        "too few overlapping pairs: {overlapping}"
    );
}

#[test]
fn bev_area_matches_dense_sampling() {
    let mut rng = ChaCha8Rng::seed_from_u64(seed());
    for case in 0..20 {
        let a = random_box(&mut rng);
        let b = random_box(&mut rng);
        let inside = |bx: &Box3, p: DVec3| {
            let l = bx.to_local(p);
            l.x.abs() <= bx.size.y / 2.0 && l.y.abs() <= bx.size.x / 2.0
        };
        // 400×400 grid over [−6, 6]²: cell area 9e-4.
        let n = 400;
        let step = 12.0 / n as f64;
        let mut hits = 0usize;
        for i in 0..n {
            for j in 0..n {
                let p = DVec3::new(
                    -6.0 + (i as f64 + 0.5) * step,
                    -6.0 + (j as f64 + 0.5) * step,
                    0.0,
                );
                hits += usize::from(inside(&a, p) && inside(&b, p));
            }
        }
        let sampled = hits as f64 * step * step;
        let exact = bev_intersection_area(&a, &b);
        // Boundary error ≲ perimeter · step: at most ~ 2·(3+6)·2 · 0.03 ≈ 1.1;
        // the measured error is far smaller, 0.05 m² is a safe bound.
        assert!(
            (sampled - exact).abs() < 0.05,
            "case {case}: {sampled} vs {exact}"
        );
    }
}
