//! One IMM call (K = 5 samples, one target, full widths, random weights):
//! the WGSL passes on the adapter in use (TRAJTRACK_ADAPTER; lavapipe on a
//! headless box) with their dispatch count and per-pass GPU time, and the
//! f64 CPU reference on the same machine.
//!
//! First both kernel variants of the IMM (unfused `lavapipe`, fused
//! `tiled`) at lite and full widths, 1 and 8 targets, interleaved.
//!
//! Run: `cargo bench --bench imm`. PyTorch on the same CPU:
//! `python train/bench_imm.py`.

use criterion::{Criterion, criterion_group, criterion_main};
use rand::SeedableRng;
use trajtrack::gpu::{AdapterRequest, Gpu};
use trajtrack::model::imm::{
    ImmConfig, ImmGpuTensors, ImmReference, ImmSpec, ImmTarget, ImmVariant, ImmWeights, Latent,
};
use trajtrack::model::step::Standalone;
use trajtrack::ops::variant::{KernelChoice, KernelVariant};

fn target() -> Vec<ImmTarget> {
    vec![ImmTarget {
        history: vec![
            [412.3, -187.9],
            [414.4, -186.6],
            [416.6, -185.4],
            [418.7, -184.1],
        ],
        heading: 0.54,
        stream: 1,
    }]
}

/// A device whose kernel variant is forced to `v` (the adapter
/// `TRAJTRACK_ADAPTER` picks).
fn variant_gpu(v: KernelVariant) -> Gpu {
    let request = AdapterRequest::from_env().with_kernels(KernelChoice::Forced(v));
    Gpu::new(&request).expect("GPU adapter")
}

/// The IMM kernels of both variants, the unfused (`lavapipe`) and the
/// fused (`tiled`) one, lite and full widths, 1 and 8 targets, timed
/// interleaved in one run.
fn bench_variants(c: &mut Criterion) {
    let mut g = c.benchmark_group("imm_variants");
    g.sample_size(10);
    let gpus: Vec<Gpu> = KernelVariant::ALL.into_iter().map(variant_gpu).collect();
    for (name, config) in [("lite", ImmConfig::lite()), ("full", ImmConfig::released())] {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let model = ImmWeights::random(config.clone(), &mut rng).expect("random model");
        for targets in [1, 8] {
            let batch: Vec<ImmTarget> = (0..targets).flat_map(|_| target()).collect();
            for gpu in &gpus {
                let spec = ImmSpec {
                    weights: &model,
                    targets,
                    samples: config.num_samples,
                };
                let mut imm = Standalone::<ImmGpuTensors>::new(gpu, spec).expect("program");
                imm.run((&batch, &Latent::Sampled)).expect("warm-up"); // lavapipe JIT
                let v = gpu.kernel_variant;
                println!(
                    "{name} × {targets}, {v} kernels: {} dispatches on {}",
                    imm.dispatch_count(),
                    gpu.info.name
                );
                g.bench_function(format!("{name}_t{targets}_{v}"), |b| {
                    b.iter(|| imm.run((&batch, &Latent::Sampled)).expect("run"))
                });
            }
        }
    }
    g.finish();
}

fn bench_imm(c: &mut Criterion) {
    let gpu = Gpu::from_env().expect("GPU adapter");
    let mut g = c.benchmark_group("imm");
    g.sample_size(10);
    for variant in [ImmVariant::Trajformer, ImmVariant::Mlp] {
        let config = ImmConfig {
            variant,
            ..ImmConfig::released()
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let model = ImmWeights::random(config.clone(), &mut rng).expect("random model");
        let targets = target();
        let spec = ImmSpec {
            weights: &model,
            targets: 1,
            samples: config.num_samples,
        };
        let mut imm = Standalone::<ImmGpuTensors>::new(&gpu, spec).expect("program");
        imm.run((&targets, &Latent::Sampled)).expect("warm-up"); // lavapipe JIT
        imm.run((&targets, &Latent::Sampled)).expect("run");
        let passes = imm
            .profile()
            .map(|p| {
                p.passes
                    .iter()
                    .map(|(n, us)| format!("{n} {us:.0} µs"))
                    .collect::<Vec<_>>()
                    .join(", ")
            })
            .unwrap_or_else(|| "no timestamps".into());
        println!(
            "{variant:?}: {} dispatches on {}; GPU time {passes}",
            imm.dispatch_count(),
            gpu.info.name
        );
        let reference = ImmReference::new(model);
        let name = format!("{variant:?}").to_lowercase();
        g.bench_function(format!("{name}_gpu_k5"), |b| {
            b.iter(|| imm.run((&targets, &Latent::Sampled)).expect("run"))
        });
        g.bench_function(format!("{name}_cpu_f64_k5"), |b| {
            b.iter(|| reference.predict(&targets, &Latent::Sampled).expect("run"))
        });
    }
    g.finish();
}

criterion_group!(benches, bench_variants, bench_imm);
criterion_main!(benches);
