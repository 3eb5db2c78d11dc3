//! IoU and crop costs. Target: `iou_3d` of two boxes under 2 µs.

use criterion::{Criterion, criterion_group, criterion_main};
use glam::DVec3;
use std::hint::black_box;
use trajtrack::geometry::{Box3, IouMode, PointCloud, crop_pc_in_range, iou_3d};

fn iou(c: &mut Criterion) {
    let a = Box3::new(DVec3::new(0.0, 0.0, 0.0), DVec3::new(1.9, 4.6, 1.7), 0.3);
    let b = Box3::new(DVec3::new(0.4, -0.3, 0.1), DVec3::new(1.9, 4.6, 1.7), 0.8);
    c.bench_function("iou_3d open3dsot, overlapping rotated", |bench| {
        bench.iter(|| iou_3d(black_box(&a), black_box(&b), IouMode::Open3dSot))
    });
    c.bench_function("iou_3d exact, identical", |bench| {
        bench.iter(|| iou_3d(black_box(&a), black_box(&a), IouMode::Exact))
    });
}

fn crop(c: &mut Criterion) {
    let points: Vec<[f32; 4]> = (0..35_000)
        .map(|i| {
            let t = i as f32 * 0.001;
            [30.0 * t.sin(), 30.0 * (1.3 * t).cos(), (7.0 * t).sin(), 0.5]
        })
        .collect();
    let pc = PointCloud::from_points(points);
    let b = Box3::new(DVec3::new(5.0, 3.0, 0.0), DVec3::new(1.9, 4.6, 1.7), 0.3);
    let range = [-4.8, -4.8, -1.5, 4.8, 4.8, 1.5];
    c.bench_function("crop_pc_in_range 35k points", |bench| {
        bench.iter(|| crop_pc_in_range(black_box(&pc), black_box(&b), &range))
    });
}

criterion_group!(benches, iou, crop);
criterion_main!(benches);
