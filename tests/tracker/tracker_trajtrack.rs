//! The TrajTrack tracker through its streaming API, with the tiny test
//! weights: target isolation, the refinement bookkeeping, and every
//! bad-input case of the issue (NaN points, empty frames, lost targets,
//! oversized crops, unknown ids, invalid boxes). Boxes of separate runs are
//! compared to 1e-5 m (GPU float summation order may differ with the batch).

use crate::common;
use crate::tracker_common;

use common::{gpu, variant_gpu};
use glam::DVec3;
use tracker_common::{car, frame, joined_weights};
use trajtrack::eval::oracle::{OracleError, OracleTracker};
use trajtrack::geometry::{Box3, PointCloud};
use trajtrack::model::stage1::program::{crop_item, near_box};
use trajtrack::ops::variant::KernelVariant;
use trajtrack::ops::voxelize::{CropItem, CropShape, crop_ref};
use trajtrack::tracker::refine::{BlendSettings, GlobalRule, Refinement};
use trajtrack::tracker::search::SearchCentre;
use trajtrack::tracker::trajtrack::{
    Proposal, TrackerError, TrajTrackBatch, TrajTrackConfig, TrajTrackModel, fit_rows,
};
use trajtrack::tracker::{Chosen, TargetOutput, Tracker};

fn model() -> TrajTrackModel {
    let dir = std::env::temp_dir().join(format!("trajtrack-tracker-{}", std::process::id()));
    TrajTrackModel::load(joined_weights(&dir)).unwrap()
}

fn config(capacity: usize) -> TrajTrackConfig {
    TrajTrackConfig {
        capacity,
        max_points: 512,
        ..TrajTrackConfig::default()
    }
}

/// Car a drives along +x at 1.2 m/frame, car b along +y at 0.8 m/frame.
fn boxes(t: usize) -> (Box3, Box3) {
    (
        car(8.0 + 1.2 * t as f64, 2.0),
        car(-6.0, -12.0 + 0.8 * t as f64),
    )
}

fn close(a: &Box3, b: &Box3) -> bool {
    (a.center - b.center).length() < 1e-5 && a.size == b.size && a.yaw == b.yaw
}

#[test]
fn targets_tracked_together_equal_each_tracked_alone() {
    let model = model();
    let frames: Vec<PointCloud> = (0..6)
        .map(|t| {
            let (a, b) = boxes(t);
            frame(&[a, b])
        })
        .collect();
    let (a0, b0) = boxes(0);
    let mut together = Tracker::new(gpu(), &model, config(3)).unwrap();
    together.add_target(7, a0, &frames[0]).unwrap();
    together.add_target(9, b0, &frames[0]).unwrap();
    let mut alone_a = Tracker::new(gpu(), &model, config(1)).unwrap();
    alone_a.add_target(7, a0, &frames[0]).unwrap();
    let mut alone_b = Tracker::new(gpu(), &model, config(1)).unwrap();
    alone_b.add_target(9, b0, &frames[0]).unwrap();
    for (t, cloud) in frames.iter().enumerate().skip(1) {
        let both = together.step(cloud).unwrap();
        let a = alone_a.step(cloud).unwrap();
        let b = alone_b.step(cloud).unwrap();
        assert_eq!(both.targets.len(), 2);
        assert_eq!((both.targets[0].id, both.targets[1].id), (7, 9));
        for (x, y) in [
            (&both.targets[0], &a.targets[0]),
            (&both.targets[1], &b.targets[0]),
        ] {
            assert!(
                close(&x.pred, &y.pred),
                "frame {t}: {:?} vs {:?}",
                x.pred,
                y.pred
            );
            assert!(close(&x.local, &y.local) && close(&x.global, &y.global));
            assert_eq!(x.chosen, y.chosen);
            assert!(x.pred.center.is_finite());
            // The output is one of the two estimates, as the rule says.
            let expected = if x.chosen == Chosen::Local {
                x.local
            } else {
                x.global
            };
            assert_eq!(x.pred, expected);
            let keep = x.iou_local_global >= 0.5 && x.crop_points[1] > 0;
            assert_eq!(x.chosen == Chosen::Local, keep);
            assert_eq!(x.samples.len(), 1, "prior-mean is one sample");
            // b_global keeps the previous output's size, z and yaw.
            assert_eq!((x.global.size, x.global.yaw), (a0.size, a0.yaw));
        }
    }
    // Removing one target leaves the other untouched.
    together.remove_target(7).unwrap();
    let (a6, b6) = boxes(6);
    let cloud = frame(&[a6, b6]);
    let after = together.step(&cloud).unwrap();
    let b = alone_b.step(&cloud).unwrap();
    assert_eq!(after.targets.len(), 1);
    assert!(close(&after.targets[0].pred, &b.targets[0].pred));
}

#[test]
fn sampled_rules_and_no_refinement() {
    let model = model();
    let (a0, _) = boxes(0);
    for rule in [GlobalRule::Mean, GlobalRule::NearestLocal] {
        let cfg = TrajTrackConfig {
            global_rule: rule,
            ..config(1)
        };
        let mut tracker = Tracker::new(gpu(), &model, cfg).unwrap();
        tracker.add_target(1, a0, &frame(&[a0])).unwrap();
        let (a1, _) = boxes(1);
        let out = tracker.step(&frame(&[a1])).unwrap();
        let k = model.imm.config().num_samples;
        assert_eq!(out.targets[0].samples.len(), k, "{rule:?}");
        let g = out.targets[0].global.center;
        let picked = rule.pick(&out.targets[0].samples, &out.targets[0].local);
        assert_eq!([g.x, g.y], picked, "{rule:?}");
    }
    let cfg = TrajTrackConfig {
        refinement: Refinement::None,
        ..config(1)
    };
    track_car_a(&model, cfg, |o| {
        assert_eq!(o.chosen, Chosen::Local);
        assert_eq!(o.pred, o.local);
    });
}

/// Tracks car a alone over frames 1–3 under `cfg`, checking each output.
fn track_car_a(model: &TrajTrackModel, cfg: TrajTrackConfig, mut check: impl FnMut(&TargetOutput)) {
    let (a0, _) = boxes(0);
    let mut tracker = Tracker::new(gpu(), model, cfg).unwrap();
    tracker.add_target(1, a0, &frame(&[a0])).unwrap();
    for t in 1..4 {
        let (a, _) = boxes(t);
        let out = tracker.step(&frame(&[a])).unwrap();
        check(&out.targets[0]);
    }
}

/// The deadband: a b_local within it of the last output (in the ground
/// plane) outputs the last output unchanged, anything farther passes.
/// Checked against the previous output frame by frame at three widths: one
/// that holds every frame of the tiny weights' track (whose b_local is not
/// the first box: the test could fail), one that holds none, and one
/// between them.
#[test]
fn the_deadband_holds_small_steps_and_passes_large_ones() {
    let model = model();
    let (a0, _) = boxes(0);
    let mut steps = Vec::new();
    for deadband in [1e6, 0.0, 0.5] {
        let cfg = TrajTrackConfig {
            refinement: Refinement::None,
            deadband,
            ..config(1)
        };
        let mut previous = a0;
        let (mut held, mut passed) = (0, 0);
        track_car_a(&model, cfg, |o| {
            let step = (o.local.center - previous.center).truncate().length();
            if deadband == 1e6 {
                steps.push(step);
            }
            if step < deadband {
                assert_eq!(o.pred, previous, "deadband {deadband}, step {step}");
                held += 1;
            } else {
                assert_eq!(o.pred, o.local, "deadband {deadband}, step {step}");
                passed += 1;
            }
            previous = o.pred;
        });
        match deadband {
            1e6 => assert_eq!((held, passed), (3, 0)),
            0.0 => assert_eq!((held, passed), (0, 3)),
            _ => assert_eq!(held + passed, 3),
        }
    }
    assert!(steps.iter().all(|&s| s > 0.0), "b_local moved: {steps:?}");
}

/// `Blend` runs the IMM with its K samples whatever the global rule, and
/// outputs b_local's z, size and yaw at a point on the segment from
/// b_global's to b_local's centre in (x, y).
#[test]
fn the_blend_weighs_k_samples_and_stays_between_the_estimates() {
    let model = model();
    let cfg = TrajTrackConfig {
        refinement: Refinement::Blend(BlendSettings::default()),
        global_rule: GlobalRule::PriorMean,
        ..config(1)
    };
    let k = model.imm.config().num_samples;
    let mut first: Option<TargetOutput> = None;
    track_car_a(&model, cfg, |o| {
        first.get_or_insert_with(|| o.clone());
        assert_eq!(o.samples.len(), k);
        let (l, g, p) = (o.local.center, o.global.center, o.pred.center);
        assert_eq!(
            (p.z, o.pred.size, o.pred.yaw),
            (l.z, o.local.size, o.local.yaw)
        );
        // p = w·l + (1 − w)·g in x and y with one w in [0, 1].
        let d = (l - g).truncate();
        let w = if d.length() > 1e-9 {
            (p - g).truncate().dot(d) / d.length_squared()
        } else {
            1.0
        };
        assert!((-1e-9..=1.0 + 1e-9).contains(&w), "weight {w}");
        let on_segment = g.truncate() + d * w;
        assert!((on_segment - p.truncate()).length() < 1e-9);
    });
    // Frame 1: the IMM's history is the first box repeated, so the blend
    // outputs b_local whole; its b_global is the prior mean's, the one the
    // single-trajectory rule gives, not the samples' mean.
    let first = first.expect("three frames");
    assert_eq!(first.pred, first.local);
    let mut single = None;
    let none = TrajTrackConfig {
        refinement: Refinement::None,
        ..config(1)
    };
    track_car_a(&model, none, |o| {
        single.get_or_insert(o.global);
    });
    let single = single.expect("three frames");
    assert!(close(&first.global, &single), "{first:?} vs {single:?}");
    let mean = GlobalRule::Mean.pick(&first.samples, &first.local);
    let off = (mean[0] - single.center.x).hypot(mean[1] - single.center.y);
    assert!(off > 1e-4, "the samples' mean is the prior mean: {off}");
}

/// The deadband holds the refined output, not b_local: a blend that lands
/// within it of the last output keeps the last output even where b_local
/// alone would pass, and a b_local beyond it passes under `none`.
#[test]
fn the_deadband_holds_the_refined_output() {
    let reference = car(0.0, 0.0);
    let proposal = Proposal {
        reference,
        search: reference,
        local: car(1.0, 0.0),
        global: reference,
        samples: vec![[0.0, 0.0], [0.2, 0.0]],
        crop_points: [100, 3],
        subsampled: 0,
        sigma_logits: [0.0, 0.0],
        history_outputs: 4,
    };
    // σ 0.5, n 3: var_local = 0.25·(1 + 20/3); var_global = 0.3² + 0.1².
    let blend = Refinement::Blend(BlendSettings {
        global_floor: 0.3,
        ..BlendSettings::default()
    });
    let decide = |refinement, deadband| {
        proposal
            .decide(&TrajTrackConfig {
                refinement,
                deadband,
                ..config(1)
            })
            .pred
    };
    let fused = decide(blend, 0.0);
    assert!(fused.center.x > 0.01 && fused.center.x < 0.75, "{fused:?}");
    assert_eq!(decide(blend, 0.75), reference);
    assert_eq!(decide(blend, fused.center.x * 0.999), fused);
    assert_eq!(decide(Refinement::None, 0.75), proposal.local);
    assert_eq!(decide(Refinement::None, 1.01), reference);
}

#[test]
fn bad_input_is_reported_and_never_mixes_targets() {
    let model = model();
    let (a0, b0) = boxes(0);
    let first = frame(&[a0, b0]);
    let mut tracker = Tracker::new(gpu(), &model, config(2)).unwrap();
    tracker.add_target(1, a0, &first).unwrap();
    assert!(matches!(
        tracker.add_target(1, b0, &first),
        Err(TrackerError::DuplicateTarget(1))
    ));
    tracker.add_target(2, b0, &first).unwrap();
    assert!(matches!(
        tracker.add_target(3, b0, &first),
        Err(TrackerError::Full { capacity: 2 })
    ));
    assert!(matches!(
        tracker.remove_target(42),
        Err(TrackerError::UnknownTarget(42))
    ));
    let nan = Box3::new(DVec3::new(f64::NAN, 0.0, 0.0), a0.size, 0.0);
    let flat = Box3::new(a0.center, DVec3::new(1.9, 0.0, 1.6), 0.0);
    let mut other = Tracker::new(gpu(), &model, config(2)).unwrap();
    for bad in [nan, flat] {
        assert!(matches!(
            other.add_target(5, bad, &first),
            Err(TrackerError::InvalidBox(_))
        ));
    }
    assert_eq!(
        other.target_ids().count(),
        0,
        "a refused target is not kept"
    );
    assert!(other.step(&first).unwrap().targets.is_empty());

    // NaN/Inf points are dropped and counted; the rest is tracked.
    let (a1, b1) = boxes(1);
    let mut rows = frame(&[a1, b1]).into_points();
    rows.extend([[f32::NAN, 0.0, 0.0, 1.0], [1.0, f32::INFINITY, 0.0, 1.0]]);
    let out = tracker.step(&PointCloud::from_points(rows)).unwrap();
    assert_eq!(out.dropped_points, 2);
    assert!(out.targets.iter().all(|t| t.pred.center.is_finite()));

    // Empty frames: Stage 1 sees the zero point, the IMM carries the track,
    // and after `lost_after` of them the targets are reported lost.
    let lost_after = config(2).lost_after;
    let mut out = out;
    for k in 0..lost_after {
        out = tracker.step(&PointCloud::default()).unwrap();
        for t in &out.targets {
            assert_eq!(t.crop_points[1], 0);
            assert_eq!(t.chosen, Chosen::Global, "empty frame {k}");
            assert!(t.pred.center.is_finite());
            assert_eq!(t.lost, k + 1 >= lost_after);
        }
    }
    // Points come back where the targets are: they are not lost any more.
    let last: Vec<Box3> = out.targets.iter().map(|t| t.pred).collect();
    let out = tracker.step(&frame(&last)).unwrap();
    assert!(out.targets.iter().all(|t| !t.lost && t.crop_points[1] > 0));

    // An oversized frame: after an empty frame (empty previous crops), 2000
    // points inside the first target's crop need more than the 512 rows
    // allowed, so every crop is cut deterministically to the largest
    // common size that fits (fit_rows) and the drops are counted.
    let out = tracker.step(&PointCloud::default()).unwrap();
    let c = out.targets[0].pred.center;
    let dense: Vec<[f32; 4]> = (0..2000)
        .map(|i| {
            let f = i as f64 / 2000.0;
            [
                (c.x - 2.0 + 4.0 * f) as f32,
                (c.y + (f * 7.0).sin()) as f32,
                c.z as f32,
                1.0,
            ]
        })
        .collect();
    let big = PointCloud::from_points(dense);
    let range = model.stage1.config.point_cloud_range;
    let near: Vec<usize> = out
        .targets
        .iter()
        .map(|t| near_box(big.points(), &t.pred, &range).len())
        .collect();
    assert_eq!(near[0], 2000);
    let rows: Vec<usize> = near.iter().flat_map(|&n| [1, n.max(1)]).collect();
    let m = fit_rows(&rows, 512).expect("the frame is over the budget");
    let out = tracker.step(&big).unwrap();
    for (t, &n) in out.targets.iter().zip(&near) {
        assert_eq!(t.subsampled, n - n.min(m), "target {}", t.id);
    }
    assert_eq!(
        out.targets[0].crop_points[1] as usize, m,
        "the kept points are all in the crop"
    );
    assert!(out.targets.iter().all(|t| t.pred.center.is_finite()));
}

#[test]
fn the_oracle_refuses_to_run_without_ground_truth() {
    use trajtrack::eval::ope::EvalTracker;
    let model = model();
    let (a0, _) = boxes(0);
    let mut oracle = OracleTracker::new(gpu(), &model, config(1)).unwrap();
    assert!(oracle.label().contains("oracle (uses ground truth)"));
    oracle.start(0, 1, &a0, &frame(&[a0])).unwrap();
    let (a1, _) = boxes(1);
    let cloud = frame(&[a1]);
    assert!(matches!(
        oracle.step(&[(0, &cloud)], &[]),
        Err(OracleError::TruthCount {
            inputs: 1,
            truth: 0
        })
    ));
    let out = oracle.step(&[(0, &cloud)], &[a1]).unwrap();
    assert_eq!(out[0].samples.len(), model.imm.config().num_samples);
}

#[test]
fn a_dense_crop_grows_the_program_and_is_never_cut() {
    // 70,001 points on the ground under and around a car (a close car in a
    // 128-beam sweep holds about as many), in ~14,000 voxels: the default
    // program starts smaller in points and voxels, grows to what the frame
    // needs and keeps every point.
    let model = model();
    let a = car(8.0, 2.0);
    let mut batch = TrajTrackBatch::new(gpu(), &model, TrajTrackConfig::default()).unwrap();
    batch.start_slot(0, 1, &a, &frame(&[a])).unwrap();
    let (before, voxels) = (batch.point_capacity(), batch.voxels_per_crop());
    let n = 70_001;
    let dense: Vec<[f32; 4]> = (0..n)
        .map(|i| {
            let (u, v) = (
                (i % 331) as f64 / 330.0 - 0.5,
                (i / 331) as f64 / 212.0 - 0.5,
            );
            let g = a.to_parent(DVec3::new(9.0 * u, 9.0 * v, -0.7));
            [g.x as f32, g.y as f32, g.z as f32, 0.5]
        })
        .collect();
    let out = batch
        .step_refined(&[(0, &PointCloud::from_points(dense))])
        .unwrap();
    let (p, _) = &out[0];
    eprintln!(
        "point rows: {before} -> {} (limit {}), voxels per crop: {voxels} -> {}",
        batch.point_capacity(),
        batch.point_limit(),
        batch.voxels_per_crop()
    );
    assert!(before < n && batch.point_capacity() > n);
    assert!(batch.voxels_per_crop() > voxels);
    assert!(p.local.center.is_finite());
    assert_eq!(p.subsampled, 0);
    assert_eq!(p.crop_points[1] as usize, n);
}

/// Two cars on ground points that scatter over ±30 m (deterministic);
/// frame 4 is empty (a dropped sweep), frame 5 carries NaN rows.
fn street(t: usize) -> PointCloud {
    if t == 4 {
        return PointCloud::from_points(Vec::new());
    }
    let (a, b) = boxes(t);
    let mut points = frame(&[a, b]).points().to_vec();
    for i in 0..1_500u32 {
        let u = f64::from(i.wrapping_mul(2_654_435_761) % 6_007) / 6_007.0;
        let v = f64::from(i.wrapping_mul(40_503) % 5_003) / 5_003.0;
        let w = (t as f32 * 0.37 + i as f32 * 0.11).sin();
        points.push([
            (60.0 * u - 30.0) as f32,
            (60.0 * v - 30.0) as f32,
            0.05 * w,
            9.0,
        ]);
        if t == 5 && i % 100 == 0 {
            points.push([f32::NAN, 1.0, 0.0, 9.0]);
        }
    }
    PointCloud::from_points(points)
}

/// The stream cuts its crops from the shared sweep on the GPU; the batch
/// engine's host path cuts them on the CPU. The boxes, crops and samples
/// must be the same bit for bit, with a point budget both fit (GPU cut) and
/// one the crops overflow (the stream falls back to the host cut, which
/// subsamples), with a target added after the first frame (its previous
/// frame a host cut, the others' the shared sweep), an empty sweep and one
/// with NaN rows.
#[test]
fn a_shared_sweep_cut_on_the_gpu_equals_the_host_cuts() {
    let model = model();
    let runs = [
        (8_192, true, SearchCentre::Last),
        (300, false, SearchCentre::Last),
        (8_192, true, SearchCentre::Velocity { gain: 0.5 }),
    ];
    for (max_points, all_on_gpu, search) in runs {
        let mut cut_on = Vec::new();
        let cfg = TrajTrackConfig {
            max_points,
            search,
            ..config(3)
        };
        // The tiled kernels: the stream cuts on the GPU (on lavapipe's own
        // kernels it would cut on the host).
        let tiled = variant_gpu(KernelVariant::Tiled);
        let mut stream = Tracker::new(tiled, &model, cfg).unwrap();
        let mut batch = TrajTrackBatch::new(tiled, &model, cfg).unwrap();
        assert!(batch.prefers_sweep_cut());
        assert!(
            !TrajTrackBatch::new(variant_gpu(KernelVariant::Lavapipe), &model, cfg)
                .unwrap()
                .prefers_sweep_cut()
        );
        let a0 = boxes(0).0;
        stream.add_target(7, a0, &street(0)).unwrap();
        batch.start_slot(0, 7, &a0, &street(0)).unwrap();
        for t in 1..6 {
            let cloud = street(t);
            if t == 2 {
                let b1 = boxes(1).1;
                stream.add_target(9, b1, &street(1)).unwrap();
                batch.start_slot(1, 9, &b1, &street(1)).unwrap();
            }
            let inputs: Vec<(usize, &PointCloud)> = (0..if t >= 2 { 2 } else { 1 })
                .map(|s| (s, &cloud))
                .collect();
            let got = stream.step(&cloud).unwrap();
            let want = batch.step_refined(&inputs).unwrap();
            cut_on.push(got.cut_on_gpu);
            assert_eq!(got.targets.len(), want.len());
            assert_eq!(got.dropped_points, if t == 5 { 15 } else { 0 });
            for (g, (p, d)) in got.targets.iter().zip(&want) {
                let what = format!(
                    "budget {max_points}, search {search}, frame {t}, target {}",
                    g.id
                );
                assert_eq!(
                    (g.pred, g.local, g.global),
                    (d.pred, p.local, p.global),
                    "{what}"
                );
                assert_eq!(
                    (g.crop_points, g.subsampled),
                    (p.crop_points, p.subsampled),
                    "{what}"
                );
                assert_eq!(g.samples, p.samples, "{what}");
            }
            if t == 1 {
                let c = got.targets[0].crop_points;
                assert!(c[0] > 50 && c[1] > 50, "crops are not trivial: {c:?}");
            }
        }
        // 300 rows do not hold every frame's crops: some are cut on the host.
        let on_gpu = cut_on.iter().all(|&g| g);
        assert_eq!(
            on_gpu, all_on_gpu,
            "budget {max_points}: cut on the GPU {cut_on:?}"
        );
    }
}

#[test]
fn the_velocity_search_crops_the_current_frame_ahead_of_the_last_box() {
    let model = model();
    let range = model.stage1.config.point_cloud_range;
    for search in [SearchCentre::Last, SearchCentre::Velocity { gain: 0.5 }] {
        let cfg = TrajTrackConfig {
            search,
            ..config(1)
        };
        let mut batch = TrajTrackBatch::new(gpu(), &model, cfg).unwrap();
        let a0 = boxes(0).0;
        let mut clouds = vec![frame(&[a0])];
        batch.start_slot(0, 7, &a0, &clouds[0]).unwrap();
        let mut outputs = vec![a0];
        for t in 1..5 {
            let last = outputs[t - 1];
            let mut step = match (search, t) {
                (SearchCentre::Velocity { gain }, 2..) => {
                    gain * (last.center - outputs[t - 2].center)
                }
                _ => DVec3::ZERO,
            };
            step.z = 0.0;
            let want = Box3::new(last.center + step, last.size, last.yaw);
            // The car, and a point 0.1 m inside each corner of the crop
            // around the expected search box: the farthest from the last
            // box falls outside a cut around the last box (`near_box`'s
            // disc, 1 mm past the crop's corners) once the crop moves
            // ahead by more than about 0.15 m.
            let mut points = frame(&[boxes(t).0]).points().to_vec();
            let z = 0.5 * f64::from(range[2] + range[5]);
            for (x, y) in [
                (range[0], range[1]),
                (range[0], range[4]),
                (range[3], range[1]),
                (range[3], range[4]),
            ] {
                let inward = |v: f32| f64::from(v) - 0.1 * f64::from(v).signum();
                let g = want.to_parent(DVec3::new(inward(x), inward(y), z));
                points.push([g.x as f32, g.y as f32, g.z as f32, 0.5]);
            }
            clouds.push(PointCloud::from_points(points));
            let cloud = &clouds[t];
            let (p, d) = batch.step_refined(&[(0, cloud)]).unwrap().remove(0);
            let what = format!("search {search}, frame {t}");
            assert_eq!(p.reference, last, "{what}");
            assert!(
                (p.search.center - want.center).length() < 1e-12,
                "{what}: {:?}",
                p.search
            );
            assert_eq!((p.search.size, p.search.yaw), (last.size, last.yaw));
            // The current frame is cropped around the search box, the
            // previous one around the reference.
            assert_eq!(
                p.crop_points,
                [
                    in_crop(&clouds[t - 1], &p.reference, &range),
                    in_crop(cloud, &p.search, &range)
                ],
                "{what}"
            );
            outputs.push(d.pred);
        }
        if search != SearchCentre::Last {
            let moved = (outputs[3].center - outputs[2].center).truncate().length();
            assert!(moved > 0.4, "the crop moved ahead by {} m", 0.5 * moved);
        }
    }
}

/// The points of `cloud` that Stage 1's crop around `b` keeps: the
/// crop's CPU reference (`crop_ref`, the kernel's f32 arithmetic).
fn in_crop(cloud: &PointCloud, b: &Box3, range: &[f32; 6]) -> u32 {
    let item = CropItem {
        count: cloud.len() as u32,
        ..crop_item(b)
    };
    let shape = CropShape {
        batch: 1,
        cloud_points: cloud.len(),
        range: *range,
    };
    let flat: Vec<f32> = cloud.points().iter().flatten().copied().collect();
    crop_ref(&shape, &flat, &[item])[0].1 as u32
}
