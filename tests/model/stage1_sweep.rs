//! A Stage 1 step fed from shared sweeps (`model::stage1::sweep`, the GPU
//! cutting every target's crops) against the same step fed the host's cuts
//! (`run_clouds`): bit for bit, on the dense fixture (more than 8,192
//! points in a crop) with points far from every box, two targets and an
//! unused slot; and the typed errors of a step without room.

use crate::common::gpu;
use crate::stage1_common::{clouds, dense_fixture, fixture, to_global};
use glam::DVec3;
use trajtrack::geometry::{Box3, PointCloud};
use trajtrack::model::stage1::program::{Stage1Error, Stage1Spec, Stage1Tensors};
use trajtrack::model::stage1::sweep::SweepItem;
use trajtrack::model::step::Standalone;
use trajtrack::ops::sweep::Source;

/// `pts` with 777 rows on a ring 40–60 m from the origin of `reference`.
fn with_far_rows(reference: &Box3, pts: PointCloud) -> PointCloud {
    let mut v = pts.points().to_vec();
    for i in 0..777 {
        let (a, r) = (i as f64 * 0.731, 40.0 + (i % 20) as f64);
        let c = reference.center;
        v.push([
            (c.x + r * a.cos()) as f32,
            (c.y + r * a.sin()) as f32,
            0.3,
            7.0,
        ]);
    }
    PointCloud::from_points(v)
}

#[test]
fn a_step_fed_from_sweeps_equals_the_step_fed_host_cuts() {
    let (w, _) = fixture();
    let io = dense_fixture();
    let (prev, this) = clouds(&io);
    let a = Box3::new(DVec3::new(12.0, -3.0, 0.8), DVec3::new(1.9, 4.5, 1.6), -0.2);
    let b = Box3::new(DVec3::new(14.5, -1.0, 0.8), DVec3::new(1.9, 4.5, 1.6), 0.4);
    let prev = with_far_rows(&a, to_global(&a, prev));
    let this = with_far_rows(&a, to_global(&a, this));
    let rows = 2 * (prev.len() + this.len()) + 8;
    let sweep_rows = prev.len() + this.len();
    let refs = [a, b];
    let mut host = Standalone::<Stage1Tensors>::new(gpu(), Stage1Spec::new(&w, 3, rows)).unwrap();
    let want = host.run_clouds(&prev, &this, &refs).unwrap();
    let spec = Stage1Spec {
        sweep_rows,
        ..Stage1Spec::new(&w, 3, rows)
    };
    let mut swept = Standalone::<Stage1Tensors>::new(gpu(), spec).unwrap();
    let got = swept.run_sweeps(&prev, &this, &refs).unwrap();
    assert_eq!(got, want, "sweep-fed step vs host cuts");
    assert!(want[0].crop_points[1] > 8192, "{:?}", want[0].crop_points);
    assert!(want[1].crop_points[1] > 0, "{:?}", want[1].crop_points);
    // The same program fed the host's cuts again (the gather off) still agrees.
    assert_eq!(swept.run_clouds(&prev, &this, &refs).unwrap(), want);
    assert_eq!(swept.run_sweeps(&prev, &this, &refs).unwrap(), want);
}

#[test]
fn a_sweep_fed_step_without_room_is_a_typed_error() {
    let (w, _) = fixture();
    let io = dense_fixture();
    let (prev, this) = clouds(&io);
    let a = Box3::new(DVec3::new(12.0, -3.0, 0.8), DVec3::new(1.9, 4.5, 1.6), -0.2);
    let (prev, this) = (to_global(&a, prev), to_global(&a, this));
    let sweep_rows = prev.len() + this.len();
    // Too few point rows for the crops: the GPU flags it, nothing runs on them.
    let spec = Stage1Spec {
        sweep_rows,
        ..Stage1Spec::new(&w, 1, this.len() / 2)
    };
    let mut small = Standalone::<Stage1Tensors>::new(gpu(), spec).unwrap();
    match small.run_sweeps(&prev, &this, &[a]) {
        Err(Stage1Error::SweepOverflow { rows, capacity }) => {
            assert_eq!(capacity, this.len() / 2);
            assert_eq!(rows, prev.len() + this.len(), "every row is near the box");
        }
        other => panic!("expected SweepOverflow, got {other:?}"),
    }
    // More sweep rows than recorded, a source past the rows given, no gather.
    let item = |first, count| SweepItem {
        reference: a,
        search: a,
        sources: [Source { first, count }, Source { first, count }],
    };
    let rows = vec![[0.0f32; 4]; sweep_rows + 1];
    let step = small.step();
    for (sweeps, items) in [
        (&rows[..], vec![item(0, 1)]),
        (&rows[..4], vec![item(2, 3)]),
    ] {
        let e = step
            .write_sweeps(small.program(), sweeps, &items)
            .unwrap_err();
        assert!(matches!(e, Stage1Error::SweepTooLarge { .. }), "{e}");
    }
    let host = Standalone::<Stage1Tensors>::new(gpu(), Stage1Spec::new(&w, 1, 64)).unwrap();
    let e = host
        .step()
        .write_sweeps(host.program(), &rows[..4], &[item(0, 1)])
        .unwrap_err();
    assert!(
        matches!(e, Stage1Error::SweepTooLarge { capacity: 0, .. }),
        "{e}"
    );
}
