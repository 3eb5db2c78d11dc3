//! Throughput of each op on the adapter in use (criterion, wall clock per
//! program run), plus the GPU-timestamp GFLOP/s where the adapter has them;
//! and the voxelization of degenerate clouds (all points in one voxel, as
//! no-return points at the origin give) against the same number of points
//! spread over the grid, at growing sizes: both cost time linear in the
//! points.
//!
//! Run: `cargo bench --bench ops`. Select the adapter with TRAJTRACK_ADAPTER.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use rand::{Rng, SeedableRng};
use trajtrack::gpu::{Gpu, GpuError, Program, ProgramBuilder, TensorId};
use trajtrack::ops::attention::{AttentionShape, attention};
use trajtrack::ops::conv2d::{Conv2dShape, conv2d};
use trajtrack::ops::elementwise::add;
use trajtrack::ops::layer_norm::layer_norm;
use trajtrack::ops::linear::{LinearShape, linear};
use trajtrack::ops::pool::global_max_pool;
use trajtrack::ops::softmax::softmax;
use trajtrack::ops::sparse::SparseGrid;
use trajtrack::ops::voxelize::{Cropped, VoxelGrid, voxelize};

/// Repetitions of the op inside one program, so one submit is amortised.
const REPS: usize = 4;

/// Builds a program of REPS copies of one op over random inputs.
fn program<'g>(
    gpu: &'g Gpu,
    sizes: &[usize],
    mut op: impl FnMut(&mut ProgramBuilder<'g>, &[TensorId]) -> Result<(), GpuError>,
) -> Program<'g> {
    let mut b = ProgramBuilder::new(gpu);
    let ts: Vec<TensorId> = sizes
        .iter()
        .enumerate()
        .map(|(i, &n)| b.tensor(format!("t{i}"), n))
        .collect();
    for _ in 0..REPS {
        op(&mut b, &ts).expect("bench op");
    }
    let last = *ts.last().expect("output tensor");
    b.read_back(last);
    let p = b.build().expect("build");
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    for (&t, &n) in ts.iter().zip(sizes) {
        let data: Vec<f32> = (0..n).map(|_| rng.random_range(-1.0f32..1.0)).collect();
        p.write(t, &data).expect("upload");
    }
    p
}

fn bench_one(c: &mut Criterion, gpu: &Gpu, name: &str, flops: f64, mut p: Program) {
    p.run().expect("warm-up run"); // lavapipe JIT-compiles at the first dispatch
    p.run().expect("run");
    if let Some(prof) = p.profile() {
        let us = prof.total_us() / REPS as f64;
        println!(
            "{name}: GPU {us:.1} µs/op, {:.2} GFLOP/s on {}",
            flops / us / 1e3,
            gpu.info.name
        );
    }
    let mut g = c.benchmark_group("ops");
    g.throughput(Throughput::Elements((flops * REPS as f64) as u64));
    g.sample_size(10);
    g.bench_function(name, |bench| bench.iter(|| p.run().expect("run")));
    g.finish();
}

fn ops(c: &mut Criterion) {
    let gpu = Gpu::from_env().expect("GPU adapter");
    println!("adapter: {}", gpu.describe());
    println!("criterion's elem/s below are FLOP/s (wall clock, {REPS} ops per submit)");

    for (cin, cout, hw, stride) in [(256, 256, 16, 1), (128, 256, 32, 2), (64, 64, 32, 1)] {
        let s = Conv2dShape {
            batch: 1,
            cin,
            h: hw,
            w: hw,
            cout,
            ksize: 3,
            stride,
            relu: true,
        };
        let (ho, wo) = s.out_hw();
        let sizes = [cin * hw * hw, cout * cin * 9, cout, cout * ho * wo];
        let p = program(&gpu, &sizes, |b, t| conv2d(b, &s, t[0], t[1], t[2], t[3]));
        bench_one(
            c,
            &gpu,
            &format!("conv3x3 {hw}x{hw}x{cin}->{cout} s{stride}"),
            s.flops(),
            p,
        );
    }
    let s = Conv2dShape {
        batch: 1,
        cin: 256,
        h: 16,
        w: 16,
        cout: 256,
        ksize: 1,
        stride: 1,
        relu: false,
    };
    let p = program(&gpu, &[256 * 256, 256 * 256, 256, 256 * 256], |b, t| {
        conv2d(b, &s, t[0], t[1], t[2], t[3])
    });
    bench_one(c, &gpu, "conv1x1 16x16x256->256", s.flops(), p);

    let s = LinearShape {
        rows: 60,
        inp: 256,
        out: 512,
        relu: true,
    };
    let p = program(&gpu, &[60 * 256, 512 * 256, 512, 60 * 512], |b, t| {
        linear(b, &s, t[0], t[1], t[2], t[3])
    });
    bench_one(c, &gpu, "linear 60x256->512", s.flops(), p);

    let s = AttentionShape::dense(5, 12, 16, 8, 32);
    let flops = 4.0 * (5 * 12 * 16 * 256) as f64;
    let p = program(
        &gpu,
        &[5 * 12 * 256, 5 * 16 * 256, 5 * 16 * 256, 5 * 12 * 256],
        |b, t| attention(b, &s, t[0], t[1], t[2], t[3]),
    );
    bench_one(c, &gpu, "attention b5 12x16 h8 d32", flops, p);

    let (rows, d) = (60, 256);
    let p = program(&gpu, &[rows * d, d, d, rows * d], |b, t| {
        layer_norm(b, rows, d, 1e-5, t[0], t[1], t[2], t[3])
    });
    bench_one(c, &gpu, "layer_norm 60x256", 8.0 * (rows * d) as f64, p);
    let p = program(&gpu, &[rows * d, rows * d], |b, t| {
        softmax(b, rows, d, t[0], t[1])
    });
    bench_one(c, &gpu, "softmax 60x256", 4.0 * (rows * d) as f64, p);
    let n = 256 * 16 * 16;
    let p = program(&gpu, &[n, 256], |b, t| {
        global_max_pool(b, 256, 256, t[0], t[1])
    });
    bench_one(c, &gpu, "max_pool 256x16x16", n as f64, p);
    let p = program(&gpu, &[n, n, n], |b, t| add(b, n, true, t[0], t[1], t[2]));
    bench_one(c, &gpu, "add_relu 65536", n as f64, p);
}

/// A voxelization of `points` (one batch item, all kept) on the car grid.
fn voxel_program<'g>(gpu: &'g Gpu, points: &[[f32; 4]]) -> Program<'g> {
    let n = points.len();
    let vg = VoxelGrid::from_range([-4.8, -4.8, -1.5, 4.8, 4.8, 1.5], [0.075, 0.075, 0.15]);
    let grid = SparseGrid {
        batch: 1,
        d: 21,
        h: 128,
        w: 128,
    };
    let mut b = ProgramBuilder::new(gpu);
    let crop = Cropped {
        batch: 1,
        slots: n,
        pts: b.tensor("pts", n * 4),
        item: b.tensor("item", n),
        counts: b.tensor("counts", 2),
    };
    let v = voxelize(&mut b, "vox", &vg, grid, n.min(grid.keys()), &crop).expect("voxelize");
    b.read_back(v.feat);
    let p = b.build().expect("build");
    p.write(crop.pts, points).expect("upload");
    p.write(crop.item, &vec![0u32; n]).expect("upload");
    p
}

fn voxel_mean(c: &mut Criterion) {
    let gpu = Gpu::from_env().expect("GPU adapter");
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let mut g = c.benchmark_group("voxelize");
    g.sample_size(10);
    for n in [8_192usize, 65_536, 262_144] {
        let origin = vec![[0.01f32, -0.02, 0.03, 1.0]; n];
        let spread: Vec<[f32; 4]> = (0..n)
            .map(|_| {
                [
                    rng.random_range(-4.7f32..4.7),
                    rng.random_range(-4.7f32..4.7),
                    rng.random_range(-1.4f32..1.4),
                    1.0,
                ]
            })
            .collect();
        for (case, points) in [("one_voxel", origin), ("spread", spread)] {
            let mut p = voxel_program(&gpu, &points);
            p.run().expect("warm-up run");
            p.run().expect("run");
            if let Some(prof) = p.profile() {
                let us = prof.total_us();
                println!(
                    "voxelize {case} {n}: GPU {us:.1} µs, {:.2} ns/point on {}",
                    us * 1e3 / n as f64,
                    gpu.info.name
                );
            }
            g.throughput(Throughput::Elements(n as u64));
            g.bench_function(format!("{case}_{n}"), |bench| {
                bench.iter(|| p.run().expect("run"))
            });
        }
    }
    g.finish();
}

criterion_group!(benches, ops, voxel_mean);
criterion_main!(benches);
