//! One Stage 1 step ([`Standalone::run_clouds`]: crop, voxelize, sparse backbone,
//! conv_out, fuser, head and the box update) for the lite and the full
//! nuScenes car model, at batch 1 and 8, with random weights, on two
//! consecutive frames of a simulated nuScenes scene (the 8 cars with the
//! most points; batch 1 takes the first).
//!
//! For each case it prints the per-pass GPU timestamp breakdown and the
//! achieved GFLOP/s, counting the MACs of the actual active sets (rule
//! pairs from the CPU references) plus the dense tail. Criterion times the
//! whole step (wall clock, 10 samples, short warm-up); a case whose step
//! takes over 5 s (full width on lavapipe) is timed over 2 steps by hand
//! instead, so the bench ends in minutes. The inputs and the medians go to
//! `target/stage1-bench/` so that `train/bench_stage1.py` runs the same
//! inputs through the PyTorch + spconv reference and prints the ratio:
//!
//! `cargo bench --bench stage1 && /work/venv/bin/python train/bench_stage1.py`
//!
//! Select the adapter with TRAJTRACK_ADAPTER and the presets with
//! TRAJTRACK_STAGE1_BENCH_PRESETS (e.g. `lite-car`).

use std::cell::RefCell;
use std::collections::HashMap;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use criterion::{Criterion, criterion_group, criterion_main};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use safetensors::Dtype;
use safetensors::tensor::TensorView;
use trajtrack::geometry::{Box3, PointCloud};
use trajtrack::gpu::Gpu;
use trajtrack::model::stage1::Stage1Config;
use trajtrack::model::stage1::config::FUSER_STRIDES;
use trajtrack::model::stage1::dense::DenseTailWeights;
use trajtrack::model::stage1::load::Stage1Weights;
use trajtrack::model::stage1::program::{Stage1Spec, Stage1Tensors};
use trajtrack::model::step::Standalone;
use trajtrack::ops::sparse::{
    NONE, SparseGrid, TAPS, strided_set_ref, strided_table_ref, subm_table_ref,
};
use trajtrack::ops::voxelize::{CropItem, CropShape, VoxelGrid, crop_ref, voxelize_ref};
use trajtrack::sim::{AgentKind, Difficulty, SensorPreset, SimConfig, generate_scene};

/// Comma-separated presets to run (default `lite-car,nuscenes-car`).
const PRESETS_ENV: &str = "TRAJTRACK_STAGE1_BENCH_PRESETS";

/// Targets of the larger batch.
const TARGETS: usize = 8;

/// Where the inputs and the medians are written for `train/bench_stage1.py`.
fn out_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("target/stage1-bench")
}

/// Two consecutive frames (global frame) and the reference boxes (frame 0)
/// of the `TARGETS` cars with the most points in frame 1.
fn scene_inputs() -> (PointCloud, PointCloud, Vec<Box3>) {
    for index in 0..20 {
        let config = SimConfig {
            preset: SensorPreset::Nuscenes,
            difficulty: Difficulty::Standard,
            frames: 2,
            seed: 1,
        };
        let scene = generate_scene(&config, index);
        let cloud = |f: usize| {
            let mut c = scene.frames[f].points.clone();
            c.transform(&scene.sensor_to_global(f));
            c
        };
        let prev_boxes: HashMap<u32, Box3> = scene.frames[0]
            .objects
            .iter()
            .map(|o| (o.instance, o.global_box))
            .collect();
        let mut cars: Vec<_> = scene.frames[1]
            .objects
            .iter()
            .filter(|o| o.kind == AgentKind::Car && prev_boxes.contains_key(&o.instance))
            .collect();
        cars.sort_by_key(|o| std::cmp::Reverse(o.num_lidar_pts));
        if cars.len() >= TARGETS {
            let boxes = cars[..TARGETS]
                .iter()
                .map(|o| prev_boxes[&o.instance])
                .collect();
            return (cloud(0), cloud(1), boxes);
        }
    }
    panic!("no simulated scene with {TARGETS} cars in two frames");
}

/// The crop items of `refs` over `prev` (first `pcap` rows) then `this`.
fn crop_items(refs: &[Box3], n_prev: usize, n_this: usize, pcap: usize) -> Vec<CropItem> {
    refs.iter()
        .flat_map(|r| {
            let (s, c) = r.yaw.sin_cos();
            let rot = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]];
            let center = r.center.to_array();
            [
                CropItem::new(center, rot, 0, n_prev as u32),
                CropItem::new(center, rot, pcap as u32, n_this as u32),
            ]
        })
        .collect()
}

/// Multiply-accumulates of one step: the sparse convs over the actual
/// active sets (rule pairs of the CPU references) and the dense tail.
fn step_macs(w: &Stage1Weights, prev: &PointCloud, this: &PointCloud, refs: &[Box3]) -> f64 {
    let cfg = &w.config;
    let pcap = prev.len().max(this.len());
    let mut cloud = prev.as_flat().to_vec();
    cloud.resize(pcap * 4, 0.0);
    cloud.extend_from_slice(this.as_flat());
    let items = crop_items(refs, prev.len(), this.len(), pcap);
    let shape = CropShape {
        batch: items.len(),
        cloud_points: cloud.len() / 4,
        range: cfg.point_cloud_range,
    };
    let crops: Vec<Vec<[f32; 4]>> = crop_ref(&shape, &cloud, &items)
        .into_iter()
        .map(|(pts, _)| pts)
        .collect();
    let [d, h, wd] = cfg.grid_size;
    let mut grid = SparseGrid {
        batch: items.len(),
        d,
        h,
        w: wd,
    };
    let vg = VoxelGrid::from_range(cfg.point_cloud_range, cfg.voxel_size);
    let mut keys: Vec<u32> = voxelize_ref(&vg, grid, &crops).sites.into_keys().collect();
    let pairs = |t: &[[u32; TAPS]]| t.iter().flatten().filter(|&&v| v != NONE).count() as f64;
    let c = cfg.backbone_channels.map(|c| c as f64);
    let mut macs = pairs(&subm_table_ref(&grid, &keys)) * (4.0 * c[0] + 4.0 * c[1] * c[1]);
    for s in 1..4 {
        let out = strided_set_ref(&grid, &keys);
        macs += pairs(&strided_table_ref(&grid, &keys, &out)) * c[s] * c[s + 1];
        (grid, keys) = (grid.strided(), out);
        macs += pairs(&subm_table_ref(&grid, &keys)) * 4.0 * c[s + 1] * c[s + 1];
    }
    macs + refs.len() as f64 * dense_macs_per_target(cfg, &w.dense)
}

/// Multiply-accumulates of conv_out (both frames), the fuser and the head for one target.
fn dense_macs_per_target(cfg: &Stage1Config, d: &DenseTailWeights) -> f64 {
    let mut side = cfg.stage_shapes()[3][2];
    let conv = |cin: usize, cout: usize, k: usize, side: usize| side * side * cin * cout * k * k;
    let mut macs = 2 * conv(d.conv_out.cin, d.conv_out.cout, 1, side);
    for (layer, &stride) in d.fuser.iter().zip(&FUSER_STRIDES) {
        side = (side - 1) / stride + 1;
        macs += conv(layer.cin, layer.cout, layer.ksize, side);
    }
    let linears = d.head.iter().chain(d.wlh_mlp.iter().flatten());
    macs += linears.map(|l| l.inp * l.out).sum::<usize>();
    macs as f64
}

/// The 1-minute load average.
fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| s.split_whitespace().next().map(str::to_string))
        .unwrap_or_else(|| "?".to_string())
}

/// Writes the clouds and the boxes (cx, cy, cz, w, l, h, yaw) for the PyTorch side.
fn write_inputs(prev: &PointCloud, this: &PointCloud, refs: &[Box3]) {
    let boxes: Vec<f64> = refs
        .iter()
        .flat_map(|b| {
            let [x, y, z] = b.center.to_array();
            let [w, l, h] = b.size.to_array();
            [x, y, z, w, l, h, b.yaw]
        })
        .collect();
    let bytes = |v: &[f32]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
    let (p, t) = (bytes(prev.as_flat()), bytes(this.as_flat()));
    let b: Vec<u8> = boxes.iter().flat_map(|x| x.to_le_bytes()).collect();
    let view = |d, s: Vec<usize>, data| TensorView::new(d, s, data).expect("tensor view");
    let tensors = [
        ("points_prev", view(Dtype::F32, vec![prev.len(), 4], &p[..])),
        ("points_this", view(Dtype::F32, vec![this.len(), 4], &t[..])),
        ("boxes", view(Dtype::F64, vec![refs.len(), 7], &b[..])),
    ];
    std::fs::create_dir_all(out_dir()).expect("bench output dir");
    let path = out_dir().join("inputs.safetensors");
    safetensors::serialize_to_file(tensors, None, &path).expect("write bench inputs");
}

/// Steps slower than this (seconds) are timed by hand, not by criterion,
/// whose 10 samples would take minutes on lavapipe.
const CRITERION_MAX_STEP_S: f64 = 5.0;

/// Steps timed by hand for a slow case (median reported).
const SLOW_STEPS: usize = 2;

/// Criterion timing of `run` (10 samples, short warm-up); returns the
/// median of the per-step times criterion measured.
fn criterion_median_ms(c: &mut Criterion, name: &str, mut run: impl FnMut()) -> f64 {
    let samples = RefCell::new(Vec::new());
    let mut g = c.benchmark_group("stage1");
    g.sample_size(10)
        .warm_up_time(Duration::from_millis(200))
        .measurement_time(Duration::from_secs(2));
    g.bench_function(name, |bench| {
        bench.iter_custom(|iters| {
            let t = Instant::now();
            for _ in 0..iters {
                run();
            }
            let e = t.elapsed();
            samples.borrow_mut().push(e.as_secs_f64() / iters as f64);
            e
        })
    });
    g.finish();
    median(samples.into_inner()) * 1e3
}

/// The median of `s` (mean of the middle two for an even count).
fn median(mut s: Vec<f64>) -> f64 {
    s.sort_by(f64::total_cmp);
    let n = s.len();
    (s[(n - 1) / 2] + s[n / 2]) / 2.0
}

fn stage1(c: &mut Criterion) {
    let gpu = Gpu::from_env().expect("GPU adapter");
    println!("adapter: {}", gpu.describe());
    let (prev, this, refs) = scene_inputs();
    println!(
        "scene: {} + {} points, {TARGETS} cars",
        prev.len(),
        this.len()
    );
    write_inputs(&prev, &this, &refs);
    // Room for every target's whole cut of both clouds.
    let max_points = 2 * TARGETS * prev.len().max(this.len());
    let mut rows = Vec::new();
    let presets = std::env::var(PRESETS_ENV).unwrap_or_else(|_| "lite-car,nuscenes-car".into());
    for preset in presets.split(',') {
        let config = Stage1Config::preset(preset).expect("preset");
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let w = Stage1Weights::random(&config, &mut rng);
        for batch in [1, TARGETS] {
            let refs = &refs[..batch];
            let mut step =
                Standalone::<Stage1Tensors>::new(&gpu, Stage1Spec::new(&w, batch, max_points))
                    .expect("build");
            step.run_clouds(&prev, &this, refs).expect("warm-up"); // lavapipe JIT-compiles at first use
            let t = Instant::now();
            let out = step.run_clouds(&prev, &this, refs).expect("run");
            let warm = t.elapsed();
            let points: Vec<[u32; 2]> = out.iter().map(|o| o.crop_points).collect();
            let macs = step_macs(&w, &prev, &this, refs);
            let load_before = load_average();
            println!(
                "\n{preset} batch {batch}: crop points {points:?}, {:.1} M MAC",
                macs / 1e6
            );
            let mut gpu_ms = f64::NAN;
            if let Some(prof) = step.profile() {
                for (pass, us) in &prof.passes {
                    println!("  {pass:<16} {:>10.2} ms", us / 1e3);
                }
                gpu_ms = prof.total_us() / 1e3;
                println!(
                    "  {:<16} {gpu_ms:>10.2} ms = {:.2} GFLOP/s",
                    "total GPU",
                    2.0 * macs / gpu_ms / 1e6
                );
            }
            let median_ms = if warm.as_secs_f64() < CRITERION_MAX_STEP_S {
                criterion_median_ms(c, &format!("{preset}_batch{batch}"), || {
                    step.run_clouds(&prev, &this, refs).expect("run");
                })
            } else {
                let s: Vec<f64> = (0..SLOW_STEPS)
                    .map(|_| {
                        let t = Instant::now();
                        step.run_clouds(&prev, &this, refs).expect("run");
                        t.elapsed().as_secs_f64()
                    })
                    .collect();
                println!(
                    "  a step took {:.1} s: timed {SLOW_STEPS} steps instead of 10 criterion samples",
                    warm.as_secs_f64()
                );
                median(s) * 1e3
            };
            let load = format!("{load_before} → {}", load_average());
            println!(
                "  wall median {median_ms:.2} ms per step = {:.2} GFLOP/s, load average {load}",
                2.0 * macs / median_ms / 1e6
            );
            rows.push(serde_json::json!({
                "preset": preset, "batch": batch, "ms": median_ms, "gpu_ms": gpu_ms,
                "mmac": macs / 1e6, "load": load,
            }));
        }
    }
    let json = serde_json::json!({ "adapter": gpu.describe(), "rows": rows });
    std::fs::write(out_dir().join("rust.json"), json.to_string()).expect("write medians");
}

criterion_group!(benches, stage1);
criterion_main!(benches);
