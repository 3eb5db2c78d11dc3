//! A Stage 1 step whose current frame is cropped around a search box other
//! than the reference box (`Stage1Item::search`, the tracker's
//! `SearchCentre::Velocity`): the previous frame is still cropped around
//! the reference, the current one around the search box, and b_local is
//! relative to the search box. Moving the search box and the current
//! cloud by the same v must give the same network output, bit for bit,
//! and b_local moved by v. The points and boxes lie on a 1/1024 m grid and
//! the yaw is 0, so every coordinate the crop computes is exact in f32 in
//! both runs; any other pairing of boxes and frames changes the output.

use crate::common::gpu;
use crate::stage1_common::{clouds, fixture};
use glam::DVec3;
use trajtrack::geometry::{Box3, PointCloud};
use trajtrack::model::stage1::program::{Stage1Item, Stage1Spec, Stage1Tensors};
use trajtrack::model::step::Standalone;

/// `pts` (box-frame points) on the 1/1024 m grid, moved by `at`.
fn on_grid(pts: &PointCloud, at: DVec3) -> Vec<[f32; 4]> {
    let q = |x: f32, o: f64| ((f64::from(x) * 1024.0).round() / 1024.0 + o) as f32;
    pts.points()
        .iter()
        .map(|p| [q(p[0], at.x), q(p[1], at.y), q(p[2], at.z), p[3]])
        .collect()
}

#[test]
fn the_search_box_crops_the_current_frame_and_anchors_b_local() {
    let (w, io) = fixture();
    let (prev, this) = clouds(&io);
    let size = DVec3::new(1.9, 4.5, 1.6);
    let a = Box3::new(DVec3::new(16.0, -8.0, 0.5), size, 0.0);
    let b = Box3::new(DVec3::new(-3.0, 5.0, 0.25), size, 0.0);
    let v = DVec3::new(2.0, -1.0, 0.0);
    let moved = Box3::new(a.center + v, size, 0.0);
    let (prev_a, this_a) = (on_grid(&prev, a.center), on_grid(&this, a.center));
    let this_moved = on_grid(&this, a.center + v);
    let (prev_b, this_b) = (on_grid(&prev, b.center), on_grid(&this, b.center));
    let rows = 2 * (prev_a.len() + this_a.len() + prev_b.len() + this_b.len()) + 8;
    let mut step = Standalone::<Stage1Tensors>::new(gpu(), Stage1Spec::new(&w, 3, rows)).unwrap();
    let run = |step: &mut Standalone<Stage1Tensors>, search: Box3, this: &[[f32; 4]]| {
        let items = [
            Stage1Item {
                reference: a,
                search,
                prev: &prev_a,
                this,
            },
            Stage1Item {
                reference: b,
                search: b,
                prev: &prev_b,
                this: &this_b,
            },
        ];
        step.run(&items).unwrap()
    };
    let want = run(&mut step, a, &this_a);
    let got = run(&mut step, moved, &this_moved);
    assert!(
        want[0].crop_points.iter().all(|&n| n > 0),
        "{:?}",
        want[0].crop_points
    );
    assert_eq!(got[0].raw, want[0].raw, "the network's output, bit for bit");
    assert_eq!(got[0].crop_points, want[0].crop_points);
    let shift = got[0].local.center - want[0].local.center;
    assert!(
        (shift - v).length() < 1e-9,
        "b_local moved by {shift}, not {v}"
    );
    assert_eq!(
        (got[0].local.size, got[0].local.yaw),
        (want[0].local.size, want[0].local.yaw)
    );
    assert_eq!(got[1], want[1], "the other target is untouched");
    // The search box moved without the cloud: the current crop is cut
    // around it, so the output changes.
    let off = run(&mut step, moved, &this_a);
    assert_ne!(off[0].raw, want[0].raw);
}
