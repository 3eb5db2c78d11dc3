//! The IMM on the GPU against the f64 CPU reference (and, through the
//! fixtures, against PyTorch), in both kernel variants: the unfused kernels
//! (`lavapipe`) and the fused one (`tiled`, `ops::rowwise`), on whatever
//! adapter `TRAJTRACK_ADAPTER` selects (lavapipe on a headless box).
//! Relative error as in `imm_reference.rs`: max coordinate error over the
//! trajectories' extent.

use crate::common;
use crate::imm_common;

use common::{half_gpu, poison, rng, variant_gpu};
use imm_common::{Fixture, flatten, load, relative_error, synthetic_targets};
use trajtrack::gpu::Gpu;
use trajtrack::model::imm::{
    HistoryAlignment, ImmConfig, ImmError, ImmGpuTensors, ImmReference, ImmSpec, ImmVariant,
    ImmWeights, Latent,
};
use trajtrack::model::step::Standalone;
use trajtrack::ops::variant::{KernelVariant, WeightFormat};

/// f32 GPU against the f64 reference.
const TOLERANCE: f64 = 1e-4;

/// The fused IMM with the PyTorch fixtures' weight matrices in f16 against
/// the f64 reference: a half has an 11-bit significand (relative rounding
/// ≤ 2⁻¹¹ ≈ 4.9e-4 per weight), and the errors of a few hundred of them
/// add up in each sum. The fixtures are fixed, so this is not a draw.
const HALF_TOLERANCE: f64 = 5e-3;

/// The fixture's injected latent noise, for its K samples.
fn fixture_latent(f: &Fixture) -> Latent<'_> {
    Latent::Injected {
        eps: &f.eps,
        samples: f.model.config().num_samples,
    }
}

/// The f16 weights against the f32 path and the f64 reference: on the
/// PyTorch fixtures within half precision, and with random weights on the
/// half-exact grid (`ImmWeights::random_half_exact`) at f32 tolerance, at
/// the released widths and at odd sizes (an odd input width leaves the last
/// pair half empty); every output finite.
#[test]
fn f16_weights_match_the_f32_path_within_half_precision() {
    let half = half_gpu();
    assert_eq!(half.imm_weights, WeightFormat::F16);
    assert_eq!(
        variant_gpu(KernelVariant::Tiled).imm_weights,
        WeightFormat::F32
    );
    for variant in ["trajformer", "mlp"] {
        let f = load(variant);
        let (latent, k) = (fixture_latent(&f), f.model.config().num_samples);
        let run = |gpu: &'static Gpu| {
            let spec = spec(f.model.weights(), f.targets.len(), k);
            let mut imm = Standalone::<ImmGpuTensors>::new(gpu, spec).unwrap();
            imm.run((&f.targets, &latent)).unwrap()
        };
        let (out16, out32) = (run(half), run(variant_gpu(KernelVariant::Tiled)));
        let cpu = flatten(&f.model.predict(&f.targets, &latent).unwrap());
        let (vs_cpu, vs_f32) = (
            relative_error(&out16, &cpu),
            relative_error(&out16, &flatten(&out32)),
        );
        println!(
            "f16 weights, {variant} fixture: vs CPU {vs_cpu:.2e}, vs the f32 path {vs_f32:.2e}"
        );
        assert!(
            vs_cpu <= HALF_TOLERANCE,
            "{variant}: f16 vs CPU {vs_cpu:.3e}"
        );
        assert!(vs_cpu > 0.0, "{variant}: f16 weights changed nothing");
    }
    // f16 stores these weights exactly, so any error beyond f32 rounding is
    // the packing's (a random draw of real weights is only within a
    // tolerance that depends on how the draw amplifies rounding).
    for (config, targets, what) in [
        (ImmConfig::released(), 2, "released widths"),
        (odd_config(), 3, "odd sizes"),
    ] {
        let name = format!("f16 {what}");
        let weights = ImmWeights::random_half_exact(config, &mut rng(&name)).unwrap();
        let (err, _) = against_reference_on(half, &weights, targets, &name);
        println!("f16 weights on the half-exact grid, {what}: vs CPU {err:.2e}");
        assert!(err <= TOLERANCE, "f16 {what}: vs CPU {err:.3e}");
    }
}

#[test]
fn gpu_matches_reference_and_pytorch_on_fixtures() {
    for v in KernelVariant::ALL {
        for variant in ["trajformer", "mlp", "trajformer_heading", "mlp_heading"] {
            let f = load(variant);
            let (latent, k) = (fixture_latent(&f), f.model.config().num_samples);
            let spec = spec(f.model.weights(), f.targets.len(), k);
            let mut imm = Standalone::<ImmGpuTensors>::new(variant_gpu(v), spec).unwrap();
            let out = imm.run((&f.targets, &latent)).unwrap();
            let cpu = f.model.predict(&f.targets, &latent).unwrap();
            let vs_cpu = relative_error(&out, &flatten(&cpu));
            let vs_torch = relative_error(&out, &f.expected_f32);
            println!(
                "{v} {variant}: GPU vs CPU {vs_cpu:.2e}, vs torch f32 {vs_torch:.2e}, {} dispatches",
                imm.dispatch_count()
            );
            assert!(
                vs_cpu <= TOLERANCE,
                "{v} {variant}: GPU vs CPU {vs_cpu:.3e}"
            );
            assert!(
                vs_torch <= TOLERANCE,
                "{v} {variant}: GPU vs torch {vs_torch:.3e}"
            );
        }
    }
}

#[test]
fn gpu_batch_equals_each_target_alone() {
    for v in KernelVariant::ALL {
        for variant in ["trajformer", "mlp"] {
            let f = load(variant);
            let k = f.model.config().num_samples;
            let per_target = k * f.model.config().nz;
            let spec_all = spec(f.model.weights(), f.targets.len(), k);
            let mut batch_imm = Standalone::<ImmGpuTensors>::new(variant_gpu(v), spec_all).unwrap();
            let latent = Latent::Injected {
                eps: &f.eps,
                samples: k,
            };
            let batch = batch_imm.run((&f.targets, &latent)).unwrap();
            let spec_one = spec(f.model.weights(), 1, k);
            let mut one_imm = Standalone::<ImmGpuTensors>::new(variant_gpu(v), spec_one).unwrap();
            for (i, target) in f.targets.iter().enumerate() {
                let eps = &f.eps[i * per_target..(i + 1) * per_target];
                let alone = one_imm
                    .run((
                        std::slice::from_ref(target),
                        &Latent::Injected { eps, samples: k },
                    ))
                    .unwrap();
                let err = relative_error(&alone, &flatten(&batch[i..i + 1]));
                assert!(
                    err <= 1e-6,
                    "{v} {variant}: target {i} alone vs batch {err:.3e}"
                );
            }
            // Fewer targets than the program holds is fine; more is an error.
            let first = batch_imm
                .run((&f.targets[..1], &latent_prefix(&f.eps, per_target, k)))
                .unwrap();
            assert_eq!(first[0], batch[0]);
            let too_many = one_imm.run((&f.targets, &latent));
            assert!(matches!(too_many, Err(ImmError::Gpu(_))));
        }
    }
}

fn spec(weights: &ImmWeights, targets: usize, samples: usize) -> ImmSpec<'_> {
    ImmSpec {
        weights,
        targets,
        samples,
    }
}

fn latent_prefix(eps: &[f64], per_target: usize, samples: usize) -> Latent<'_> {
    Latent::Injected {
        eps: &eps[..per_target],
        samples,
    }
}

#[test]
fn gpu_prior_mean_is_deterministic() {
    for v in KernelVariant::ALL {
        let f = load("trajformer");
        let spec = spec(f.model.weights(), f.targets.len(), 1);
        let mut imm = Standalone::<ImmGpuTensors>::new(variant_gpu(v), spec).unwrap();
        let a = imm.run((&f.targets, &Latent::PriorMean)).unwrap();
        let b = imm.run((&f.targets, &Latent::PriorMean)).unwrap();
        assert_eq!(a, b, "{v}: z = mean must give identical runs");
        let err = relative_error(&a, &f.expected_mean_f64);
        assert!(err <= TOLERANCE, "{v}: mean vs torch {err:.3e}");
        assert!(matches!(
            imm.run((&f.targets, &Latent::Sampled)),
            Err(ImmError::Gpu(_))
        ));
    }
}

/// Runs `config` with random weights on `targets` targets in variant `v`,
/// the output poisoned with NaN first, and returns the error against the
/// f64 reference and the dispatch count.
fn against_reference(
    v: KernelVariant,
    config: &ImmConfig,
    targets: usize,
    name: &str,
) -> (f64, usize) {
    let weights = ImmWeights::random(config.clone(), &mut rng(name)).unwrap();
    against_reference_on(variant_gpu(v), &weights, targets, name)
}

/// [`against_reference`] with `weights`, on device `gpu`.
fn against_reference_on(
    gpu: &'static Gpu,
    weights: &ImmWeights,
    targets: usize,
    name: &str,
) -> (f64, usize) {
    let v = gpu.kernel_variant;
    let config = weights.config();
    let batch = synthetic_targets(targets, config.history_len);
    let spec = spec(weights, batch.len(), config.num_samples);
    let mut imm = Standalone::<ImmGpuTensors>::new(gpu, spec).unwrap();
    let step = imm.step();
    let (output, words) = (
        step.output,
        step.targets * step.samples * config.horizon * 2,
    );
    imm.program().write(output, &poison(words)).unwrap();
    let out = imm.run((&batch, &Latent::Sampled)).unwrap();
    // `relative_error` takes maxima, which pass a NaN by: check it here.
    for t in &out {
        for k in 0..t.samples {
            for s in 0..t.horizon {
                let p = t.position(k, s).unwrap();
                assert!(
                    p.iter().all(|x| x.is_finite()),
                    "{v} {name}: {p:?} at {k}, {s}"
                );
            }
        }
    }
    let cpu = ImmReference::new(weights.clone())
        .predict(&batch, &Latent::Sampled)
        .unwrap();
    (relative_error(&out, &flatten(&cpu)), imm.dispatch_count())
}

#[test]
fn gpu_matches_reference_at_full_widths() {
    for v in KernelVariant::ALL {
        for variant in [ImmVariant::Trajformer, ImmVariant::Mlp] {
            let config = ImmConfig {
                variant,
                ..ImmConfig::released()
            };
            let (err, dispatches) =
                against_reference(v, &config, 2, &format!("full widths {variant:?}"));
            println!("{v} {variant:?} full widths: GPU vs CPU {err:.2e}, {dispatches} dispatches");
            assert!(
                err <= TOLERANCE,
                "{v} {variant:?}: full widths GPU vs CPU {err:.3e}"
            );
        }
    }
}

#[test]
fn gpu_matches_reference_at_odd_sizes() {
    // Three targets (batch > 1) of `odd_config`.
    let config = odd_config();
    config.validate().unwrap();
    for v in KernelVariant::ALL {
        for variant in [ImmVariant::Trajformer, ImmVariant::Mlp] {
            let config = ImmConfig {
                variant,
                ..config.clone()
            };
            let (err, dispatches) =
                against_reference(v, &config, 3, &format!("odd sizes {variant:?}"));
            println!("{v} {variant:?} odd sizes: GPU vs CPU {err:.2e}, {dispatches} dispatches");
            assert!(
                err <= TOLERANCE,
                "{v} {variant:?}: odd sizes GPU vs CPU {err:.3e}"
            );
        }
    }
}

/// Odd widths everywhere the configuration allows them (d must be even
/// and a multiple of the heads): head width 13, a feed-forward and head
/// of odd widths, an odd latent, history and horizon, one encoder and
/// three decoder layers, three samples.
fn odd_config() -> ImmConfig {
    ImmConfig {
        model_dim: 26,
        num_heads: 2,
        ff_dim: 37,
        nz: 7,
        history_len: 5,
        horizon: 9,
        encoder_layers: 1,
        decoder_layers: 3,
        out_mlp_dims: vec![19, 11],
        num_samples: 3,
        alignment: HistoryAlignment {
            current_future_index: 0,
        },
        ..ImmConfig::lite()
    }
}
