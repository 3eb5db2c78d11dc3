//! What one tracker frame records, pinned: a change that adds dispatches,
//! indirect dispatches or pipelines to the lite or full frame program fails
//! here and shows up in review (update the table with the printed counts
//! and say why in the change). Also: the indirect arguments every indirect
//! dispatch reads stay within the device's dispatch limit for any count,
//! which is what lets trajtrack skip wgpu's validation dispatch before each
//! (`trajtrack::gpu::instance_descriptor`), and timestamps are opt-in.

use crate::common;

use common::{gpu, rng, variant_gpu};
use glam::DVec3;
use rand::Rng;
use trajtrack::geometry::{Box3, PointCloud};
use trajtrack::gpu::{AdapterRequest, Gpu, GpuError, ProgramBuilder};
use trajtrack::model::imm::ImmConfig;
use trajtrack::model::stage1::Stage1Config;
use trajtrack::ops::indirect::{dispatch_args, dispatch_args_ref};
use trajtrack::ops::variant::KernelVariant;
use trajtrack::tracker::trajtrack::{TrajTrackBatch, TrajTrackConfig, TrajTrackModel};

/// (configuration, batch, dispatches, indirect, pipelines) per frame with
/// the `lavapipe` kernels: Stage 1's 74 and the unfused IMM's 357.
const PINNED: [(&str, usize, usize, usize, usize); 4] = [
    ("lite", 1, 431, 32, 33),
    ("lite", 8, 431, 32, 33),
    ("full", 1, 431, 32, 31),
    ("full", 8, 431, 32, 31),
];

/// The same with the `tiled` kernels on a hardware adapter: Stage 1's 74
/// and the fused IMM's one (`ops::rowwise`). The pipelines depend on the
/// batch: the tiled conv2d's plan (`ops::conv2d::TiledPlan`) follows the
/// pixel count, the tiled sparse conv's split (`tiled_slices`) the set's capacity.
const PINNED_TILED: [(&str, usize, usize, usize, usize); 4] = [
    ("lite", 1, 75, 32, 24),
    ("lite", 8, 75, 32, 28),
    ("full", 1, 75, 32, 25),
    ("full", 8, 75, 32, 28),
];

/// Extra IMM dispatches of the `tiled` kernels on a software adapter
/// (`ops::rowwise::dispatch_plan`: llvmpipe's loop cap), lite and full.
const SOFTWARE_SPLIT: [(&str, usize); 2] = [("lite", 0), ("full", 4)];

/// Random weights of the bench's `lite` and `full` configurations.
fn model(name: &str) -> TrajTrackModel {
    let (stage1, imm) = match name {
        "lite" => ("lite-car", ImmConfig::lite()),
        _ => ("nuscenes-car", ImmConfig::released()),
    };
    TrajTrackModel::random(&Stage1Config::preset(stage1).unwrap(), imm, 0).unwrap()
}

#[test]
fn frame_program_counts_are_pinned() {
    let mut failures = Vec::new();
    for v in KernelVariant::ALL {
        let gpu = variant_gpu(v);
        let software = gpu.is_software();
        let pins = match v {
            KernelVariant::Lavapipe => PINNED,
            KernelVariant::Tiled => PINNED_TILED,
        };
        for (name, batch, dispatches, indirect, pipelines) in pins {
            let split = SOFTWARE_SPLIT
                .iter()
                .find(|(n, _)| *n == name)
                .map_or(0, |s| s.1);
            let dispatches = dispatches
                + if software && v == KernelVariant::Tiled {
                    split
                } else {
                    0
                };
            let config = TrajTrackConfig {
                capacity: batch,
                ..TrajTrackConfig::default()
            };
            let tracker = TrajTrackBatch::new(gpu, &model(name), config).unwrap();
            let c = tracker.dispatch_counts();
            println!(
                "{v} {name} batch {batch}: {} dispatches, {} indirect, {} pipelines, {} wgpu validation, {} timestamp writes",
                c.dispatches, c.indirect, c.pipelines, c.wgpu_validation, c.timestamp_writes
            );
            if (c.dispatches, c.indirect, c.pipelines) != (dispatches, indirect, pipelines) {
                failures.push(format!(
                    "{v} {name} batch {batch}: ({}, {}, {}), pinned ({dispatches}, {indirect}, {pipelines})",
                    c.dispatches, c.indirect, c.pipelines
                ));
            }
            let validation = if gpu.validates_indirect() {
                indirect
            } else {
                0
            };
            assert_eq!(c.wgpu_validation, validation, "{v} {name} batch {batch}");
            let stamps = if gpu.timestamps { c.dispatches + 1 } else { 0 };
            assert_eq!(c.timestamp_writes, stamps, "{v} {name} batch {batch}");
        }
    }
    assert!(
        failures.is_empty(),
        "(dispatches, indirect, pipelines) per frame changed:\n{}",
        failures.join("\n")
    );
}

/// The sweep gather a frame fed from a shared sweep adds in front of the
/// crop (`ops::sweep`: count, scan, scatter), with either kernel variant.
const SWEEP_DISPATCHES: usize = 3;

#[test]
fn a_frame_fed_from_a_shared_sweep_adds_the_gather() {
    let car = Box3::new(DVec3::new(8.0, 2.0, 0.8), DVec3::new(1.9, 4.5, 1.6), 0.0);
    let cloud = PointCloud::from_points(vec![[8.5, 2.0, 0.5, 1.0], [7.5, 1.0, 0.9, 1.0]]);
    for v in KernelVariant::ALL {
        let gpu = variant_gpu(v);
        let mut tracker =
            TrajTrackBatch::new(gpu, &model("lite"), TrajTrackConfig::default()).unwrap();
        let host = tracker.dispatch_counts();
        tracker.start_slot(0, 1, &car, &cloud).unwrap();
        tracker.step_sweep(&[0], &cloud).unwrap();
        assert!(tracker.cut_on_gpu());
        let swept = tracker.dispatch_counts();
        assert_eq!(swept.dispatches, host.dispatches + SWEEP_DISPATCHES, "{v}");
        assert_eq!(
            swept.indirect,
            host.indirect + 2,
            "{v}: count and scatter are indirect"
        );
        assert_eq!(swept.pipelines, host.pipelines + SWEEP_DISPATCHES, "{v}");
    }
}

#[test]
fn timestamps_are_opt_in() {
    let off = Gpu::new(&AdapterRequest::from_env().with_profile(false)).unwrap();
    assert!(!off.timestamps);
    for (device, profiled) in [(&off, false), (gpu(), gpu().timestamps)] {
        let mut b = ProgramBuilder::new(device);
        let (count, args) = (b.tensor("count", 1), b.tensor("args", 3));
        dispatch_args(&mut b, count, args, 64, 10).unwrap();
        let mut p = b.build().unwrap();
        p.write(count, &[100u32]).unwrap();
        p.run().unwrap();
        assert_eq!(p.profile().is_some(), profiled);
        assert_eq!(p.counts().timestamp_writes, if profiled { 2 } else { 0 });
    }
}

/// Counts at the edges of every `per_group`, the top of the u32 range (where
/// a ceiling taken as (n + per − 1) / per wraps) and random ones.
fn counts(r: &mut impl Rng, per: u32) -> Vec<u32> {
    let mut v = vec![
        0,
        1,
        per - 1,
        per,
        per + 1,
        1 << 31,
        u32::MAX - per,
        u32::MAX - 1,
        u32::MAX,
    ];
    v.extend((0..4).map(|_| r.random_range(0..1u32 << 24)));
    v.extend((0..2).map(|_| r.random::<u32>()));
    v
}

#[test]
fn indirect_arguments_never_exceed_the_dispatch_limit() {
    let mut r = rng("indirect limit");
    let limit = gpu().device.limits().max_compute_workgroups_per_dimension;
    let shapes: Vec<(u32, u32)> = [1u32, 3, 7, 64, 65, 1000]
        .iter()
        .flat_map(|&per| [(per, 1), (per, 5), (per, 65_535.min(limit)), (per, limit)])
        .collect();
    let mut b = ProgramBuilder::new(gpu());
    let mut steps = Vec::new();
    for &(per, max) in &shapes {
        let (count, args) = (b.tensor("count", 1), b.tensor("args", 3));
        dispatch_args(&mut b, count, args, per as usize, max as usize).unwrap();
        b.read_back(args);
        steps.push((count, args, counts(&mut r, per)));
    }
    let mut p = b.build().unwrap();
    let runs = steps[0].2.len();
    for run in 0..runs {
        for (count, args, n) in &steps {
            p.write(*count, &[n[run]]).unwrap();
            p.write(*args, &[f32::NAN; 3]).unwrap();
        }
        p.run().unwrap();
        for (&(per, max), (_, args, n)) in shapes.iter().zip(&steps) {
            let got = p.read::<u32>(*args);
            let want = dispatch_args_ref(n[run], per as usize, max as usize);
            assert_eq!(got, [want, 1, 1], "count {} per {per} max {max}", n[run]);
            assert!(got[0] <= limit, "count {} per {per}: {got:?}", n[run]);
        }
    }
}

#[test]
fn a_cap_over_the_dispatch_limit_is_a_typed_error() {
    let limit = gpu().device.limits().max_compute_workgroups_per_dimension;
    let mut b = ProgramBuilder::new(gpu());
    let (count, args) = (b.tensor("count", 1), b.tensor("args", 3));
    assert!(dispatch_args(&mut b, count, args, 64, limit as usize).is_ok());
    if limit < u32::MAX {
        let over = dispatch_args(&mut b, count, args, 64, limit as usize + 1);
        assert!(
            matches!(over, Err(GpuError::Dispatch { groups: [g, 1, 1], limit: l, .. }) if g == limit + 1 && l == limit),
            "{over:?}"
        );
        assert!(dispatch_args(&mut b, count, args, 64, usize::MAX).is_err());
    }
}
