//! One Stage-1 backbone pass worth of sparse ops (crop, voxelization, the
//! 17 sparse convs of `VoxelResBackBone8x`, the BEV scatter) for the two
//! frames of one target, on a synthetic car crop, at lite width (the
//! `lite-car` preset: 8, 16, 32, 32 per stage) and full width (16, 32, 64, 128).
//! Prints the GPU-timestamp breakdown per pass and the achieved GFLOP/s of
//! the convs, then lets criterion time whole runs (wall clock).
//!
//! Run: `cargo bench --bench sparse`. Select the adapter with TRAJTRACK_ADAPTER.

use criterion::{Criterion, criterion_group, criterion_main};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use trajtrack::gpu::{Gpu, Program, ProgramBuilder, TensorId};
use trajtrack::ops::sparse::{
    ActiveSet, CONV_TILE, NONE, SparseGrid, TAPS, strided_set, subm_table,
};
use trajtrack::ops::sparse_conv::{SparseConvShape, pack_weights, sparse_conv, to_dense_bev};
use trajtrack::ops::voxelize::{CropItem, CropShape, VoxelGrid, crop, voxelize};

/// nuScenes car crop range and voxel size (docs/stage1.md §2.3).
const RANGE: [f32; 6] = [-4.8, -4.8, -1.5, 4.8, 4.8, 1.5];
const VOXEL: [f32; 3] = [0.075, 0.075, 0.15];
/// Site capacities of the four stages for the 2 frames (strided convs grow the set).
const CAPS: [usize; 4] = [8192, 16384, 8192, 1536];

/// Ray-casts a 32-beam ring LiDAR (−30.67°…+10.67°, 1/3° azimuth, 1.8 m
/// above the ground) at a 4.6×1.9×1.7 m car `dist` metres away with heading
/// `yaw`: the car's and the ground's hits, N×4 with intensity.
fn lidar_frame(rng: &mut ChaCha8Rng, center: [f64; 3], yaw: f64) -> Vec<f32> {
    let half = [2.3, 0.95, 0.85];
    let (c, s) = (yaw.cos(), yaw.sin());
    let mut pts = Vec::new();
    for beam in 0..32 {
        let el = (-30.67 + beam as f64 * (41.34 / 31.0)).to_radians();
        for az in 0..1080 {
            let a = (az as f64 / 3.0).to_radians();
            let d = [el.cos() * a.cos(), el.cos() * a.sin(), el.sin()];
            let mut t_hit = if d[2] < -1e-6 {
                -1.8 / d[2]
            } else {
                f64::INFINITY
            };
            // Slab test in the car frame.
            let o = [-center[0], -center[1], -center[2]];
            let ol = [c * o[0] + s * o[1], -s * o[0] + c * o[1], o[2]];
            let dl = [c * d[0] + s * d[1], -s * d[0] + c * d[1], d[2]];
            let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
            for k in 0..3 {
                let (ta, tb) = ((-half[k] - ol[k]) / dl[k], (half[k] - ol[k]) / dl[k]);
                t0 = t0.max(ta.min(tb));
                t1 = t1.min(ta.max(tb));
            }
            if t0 <= t1 && t0 > 0.0 {
                t_hit = t_hit.min(t0);
            }
            // A window around the car, like the released loader's pre-crop (docs/deviations.md §2).
            let near = (0..2).all(|k| (d[k] * t_hit - center[k]).abs() < 7.0);
            if t_hit < 70.0 && near {
                let p = d.map(|v| (v * t_hit) as f32 + rng.random_range(-0.01f32..0.01));
                pts.extend([p[0], p[1], p[2], rng.random_range(0.0..100.0)]);
            }
        }
    }
    pts
}

/// Random weights (scaled to keep activations bounded) uploaded after build.
struct Weights {
    tensors: Vec<(TensorId, Vec<f32>)>,
}

struct Net<'g> {
    program: Program<'g>,
    sets: Vec<ActiveSet>,
    crop_counts: TensorId,
    tables: Vec<(TensorId, ActiveSet, usize, usize)>,
}

/// Appends one conv with fresh random weights; returns its output tensor.
#[allow(clippy::too_many_arguments)]
fn conv(
    b: &mut ProgramBuilder,
    wts: &mut Weights,
    rng: &mut ChaCha8Rng,
    s: SparseConvShape,
    in_cap: usize,
    set: &ActiveSet,
    nbr: TensorId,
    x: TensorId,
    residual: Option<TensorId>,
) -> TensorId {
    let scale = 1.0 / ((TAPS * s.cin) as f32).sqrt();
    let krsc: Vec<f32> = (0..s.cout * TAPS * s.cin)
        .map(|_| rng.random_range(-scale..scale) * 2.0)
        .collect();
    let bias: Vec<f32> = (0..s.cout).map(|_| rng.random_range(-0.1..0.1)).collect();
    let (tw, tb) = (
        b.tensor("w", TAPS * s.cin * s.padded_cout()),
        b.tensor("b", s.cout),
    );
    let y = b.tensor("y", set.cap * s.cout);
    sparse_conv(b, &s, in_cap, set, nbr, x, tw, tb, residual, y).expect("conv");
    wts.tensors
        .push((tw, pack_weights(&s, &krsc).expect("weights")));
    wts.tensors.push((tb, bias));
    y
}

/// The whole pass for channels `ch` per stage (stage 0 first).
fn build<'g>(gpu: &'g Gpu, ch: [usize; 4], cloud: &[f32], items: &[CropItem]) -> Net<'g> {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut wts = Weights {
        tensors: Vec::new(),
    };
    let mut b = ProgramBuilder::new(gpu);
    let grid = SparseGrid {
        batch: 2,
        d: 21,
        h: 128,
        w: 128,
    };
    let cs = CropShape {
        batch: 2,
        cloud_points: cloud.len() / 4,
        range: RANGE,
    };
    let (tc, ti) = (
        b.tensor("cloud", cloud.len()),
        b.tensor("items", 2 * CropItem::WORDS),
    );
    b.scope(Some("crop+voxelize"));
    let cr = crop(&mut b, &cs, tc, ti).expect("crop");
    let vg = VoxelGrid::from_range(RANGE, VOXEL);
    let vox = voxelize(&mut b, "s0", &vg, grid, CAPS[0], &cr).expect("voxelize");
    let names = ["stage0", "stage1", "stage2", "stage3"];
    let mut sets = vec![vox.set];
    let mut tables = Vec::new();
    let mut x = vox.feat;
    let mut cin = 4;
    for (stage, &c) in ch.iter().enumerate() {
        b.scope(Some(
            ["rulebook0", "rulebook1", "rulebook2", "rulebook3"][stage],
        ));
        let prev = *sets.last().expect("a set");
        let set = if stage == 0 {
            prev
        } else {
            let (set, nbr) = strided_set(&mut b, names[stage], &prev, CAPS[stage]).expect("set");
            b.scope(Some(["", "down1", "down2", "down3"][stage]));
            let s = SparseConvShape {
                cin,
                cout: c,
                relu: true,
            };
            x = conv(&mut b, &mut wts, &mut rng, s, prev.cap, &set, nbr, x, None);
            tables.push((nbr, set, cin, c));
            sets.push(set);
            set
        };
        b.scope(Some(
            ["rulebook0", "rulebook1", "rulebook2", "rulebook3"][stage],
        ));
        let nbr = subm_table(&mut b, names[stage], &set).expect("table");
        b.scope(Some(["subm0", "subm1", "subm2", "subm3"][stage]));
        if stage == 0 {
            let s = SparseConvShape {
                cin,
                cout: c,
                relu: true,
            };
            x = conv(&mut b, &mut wts, &mut rng, s, set.cap, &set, nbr, x, None);
            tables.push((nbr, set, cin, c));
        }
        let s = SparseConvShape {
            cin: c,
            cout: c,
            relu: true,
        };
        for _ in 0..2 {
            let t = conv(&mut b, &mut wts, &mut rng, s, set.cap, &set, nbr, x, None);
            x = conv(
                &mut b,
                &mut wts,
                &mut rng,
                s,
                set.cap,
                &set,
                nbr,
                t,
                Some(x),
            );
            tables.push((nbr, set, c, c));
            tables.push((nbr, set, c, c));
        }
        cin = c;
    }
    b.scope(Some("to_bev"));
    let last = *sets.last().expect("stage 3");
    let bev = b.tensor("bev", last.grid.keys() * cin);
    to_dense_bev(&mut b, &last, cin, x, bev).expect("bev");
    b.read_back(cr.counts);
    for s in &sets {
        b.read_back(s.count);
    }
    for &(t, ..) in &tables {
        b.read_back(t);
    }
    b.read_back(bev);
    let program = b.build().expect("build");
    program.write(tc, cloud).expect("cloud");
    program.write(ti, items).expect("items");
    for (t, v) in &wts.tensors {
        program.write(*t, v).expect("weights");
    }
    Net {
        program,
        sets,
        crop_counts: cr.counts,
        tables,
    }
}

/// Multiply-accumulates of the convs in the last run (from the GPU tables):
/// the useful ones (active neighbour pairs) and the ones the 8-site tiles
/// compute (every site of a tile, for each offset any site of it has).
fn macs(net: &Net) -> (f64, f64) {
    let mut useful = 0.0;
    let mut computed = 0.0;
    for &(t, set, cin, cout) in &net.tables {
        let nbr = net.program.read::<u32>(t);
        let n = net.program.read::<u32>(set.count)[0] as usize;
        let per = (cin * cout) as f64;
        for o0 in (0..n).step_by(CONV_TILE) {
            let sites = CONV_TILE.min(n - o0);
            for k in 0..TAPS {
                let row = &nbr[k * set.cap + o0..][..sites];
                let pairs = row.iter().filter(|&&v| v != NONE).count();
                useful += pairs as f64 * per;
                if pairs > 0 {
                    computed += sites as f64 * per;
                }
            }
        }
    }
    (useful, computed)
}

fn sparse(c: &mut Criterion) {
    let gpu = Gpu::from_env().expect("GPU adapter");
    println!("adapter: {}", gpu.describe());
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let (center, yaw) = ([9.0, 4.0, -0.95], 0.4f64);
    let prev = lidar_frame(&mut rng, center, yaw);
    let this = lidar_frame(
        &mut rng,
        [
            center[0] + 0.5 * yaw.cos(),
            center[1] + 0.5 * yaw.sin(),
            center[2],
        ],
        yaw,
    );
    let rot = [
        [yaw.cos(), -yaw.sin(), 0.0],
        [yaw.sin(), yaw.cos(), 0.0],
        [0.0, 0.0, 1.0],
    ];
    let n_prev = (prev.len() / 4) as u32;
    let items = [
        CropItem::new(center, rot, 0, n_prev),
        CropItem::new(center, rot, n_prev, (this.len() / 4) as u32),
    ];
    let cloud: Vec<f32> = prev.iter().chain(&this).copied().collect();
    for (name, ch) in [("lite", [8, 16, 32, 32]), ("full", [16, 32, 64, 128])] {
        let mut net = build(&gpu, ch, &cloud, &items);
        net.program.run().expect("warm-up"); // lavapipe JIT-compiles at the first dispatch
        net.program.run().expect("run");
        let counts: Vec<[u32; 3]> = net
            .sets
            .iter()
            .map(|s| {
                let c = net.program.read::<u32>(s.count);
                [c[0], c[1], c[2]]
            })
            .collect();
        let kept = net.program.read::<u32>(net.crop_counts).to_vec();
        let crop_flag = kept[2];
        assert_eq!(crop_flag, 0, "the crop items do not tile the cloud");
        let (work, computed) = macs(&net);
        println!(
            "{name} {ch:?}: {} cloud points, {:?} in the crops, sites per stage (kept, total, overflow) {counts:?}, {:.1} M MAC in convs ({:.0} % of the tiles' MACs)",
            cloud.len() / 4,
            &kept[..2],
            work / 1e6,
            100.0 * work / computed
        );
        if let Some(prof) = net.program.profile() {
            let conv_us: f64 = prof
                .passes
                .iter()
                .filter(|(n, _)| n.starts_with("subm") || n.starts_with("down"))
                .map(|(_, t)| t)
                .sum();
            for (pass, us) in &prof.passes {
                println!("  {pass:<14} {:>9.1} µs", us);
            }
            println!(
                "  total GPU {:.1} µs; convs {:.1} µs = {:.2} GFLOP/s on {}",
                prof.total_us(),
                conv_us,
                2.0 * work / conv_us / 1e3,
                gpu.info.name
            );
        }
        let mut g = c.benchmark_group("sparse");
        g.sample_size(10);
        g.bench_function(format!("backbone_{name}_batch2"), |bench| {
            bench.iter(|| net.program.run().expect("run"))
        });
        g.finish();
    }
}

criterion_group!(benches, sparse);
criterion_main!(benches);
