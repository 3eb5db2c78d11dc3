//! Point-file parsing cost. Target: one 35k-point KITTI `.bin` well under
//! 1 ms (read from the page cache and parsed).

use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use trajtrack::data::{
    KITTI_VALUES_PER_POINT, NUSCENES_VALUES_PER_POINT, PointCloud, encode_point_bin,
    parse_point_bin, read_point_bin, write_point_bin,
};

fn cloud(n: usize) -> PointCloud {
    PointCloud::from_points(
        (0..n)
            .map(|i| {
                let t = i as f32 * 0.01;
                [t.sin() * 40.0, t.cos() * 40.0, (t * 3.0).sin(), 0.3]
            })
            .collect(),
    )
}

fn bins(c: &mut Criterion) {
    let pc = cloud(35_000);
    let path = std::env::temp_dir().join(format!("trajtrack-bench-{}.bin", std::process::id()));
    write_point_bin(&path, &pc, KITTI_VALUES_PER_POINT).expect("write bench file");
    c.bench_function("read_point_bin kitti 35k points (file)", |b| {
        b.iter(|| read_point_bin(black_box(&path), KITTI_VALUES_PER_POINT))
    });
    let bytes = encode_point_bin(&pc, KITTI_VALUES_PER_POINT);
    c.bench_function("parse_point_bin kitti 35k points (memory)", |b| {
        b.iter(|| parse_point_bin(black_box(&bytes), KITTI_VALUES_PER_POINT, &path))
    });
    let bytes5 = encode_point_bin(&pc, NUSCENES_VALUES_PER_POINT);
    c.bench_function("parse_point_bin nuscenes 35k points (memory)", |b| {
        b.iter(|| parse_point_bin(black_box(&bytes5), NUSCENES_VALUES_PER_POINT, &path))
    });
    let _ = std::fs::remove_file(&path);
}

criterion_group!(benches, bins);
criterion_main!(benches);
