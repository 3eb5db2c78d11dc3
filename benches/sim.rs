//! Simulator speed: one nuScenes-preset scene of 40 key frames (target: under 2 s), and one
//! KITTI-preset scene of 40 frames, both at the standard difficulty.

use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use trajtrack::sim::{Difficulty, SensorPreset, SimConfig, generate_scene};

fn scenes(c: &mut Criterion) {
    let mut group = c.benchmark_group("sim");
    group.sample_size(10);
    for (name, preset) in [
        ("nuscenes_40_frames", SensorPreset::Nuscenes),
        ("kitti_40_frames", SensorPreset::Kitti),
    ] {
        let config = SimConfig {
            preset,
            difficulty: Difficulty::Standard,
            frames: 40,
            seed: 1,
        };
        group.bench_function(name, |b| b.iter(|| black_box(generate_scene(&config, 0))));
    }
    group.finish();
}

criterion_group!(benches, scenes);
criterion_main!(benches);
