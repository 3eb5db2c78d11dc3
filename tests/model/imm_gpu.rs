//! The IMM's WGSL passes against the f64 CPU reference (and, through the
//! fixtures, against PyTorch), on whatever adapter `TRAJTRACK_ADAPTER`
//! selects (lavapipe on a headless box). Relative error as in
//! `imm_reference.rs`: max coordinate error over the trajectories' extent.

use crate::common;
use crate::imm_common;

use common::{gpu, rng};
use imm_common::{flatten, load, relative_error, synthetic_targets};
use trajtrack::model::imm::{
    ImmConfig, ImmError, ImmGpuTensors, ImmReference, ImmSpec, ImmVariant, ImmWeights, Latent,
};
use trajtrack::model::step::Standalone;

/// f32 GPU against the f64 reference.
const TOLERANCE: f64 = 1e-4;

#[test]
fn gpu_matches_reference_and_pytorch_on_fixtures() {
    for variant in ["trajformer", "mlp"] {
        let f = load(variant);
        let k = f.model.config().num_samples;
        let latent = Latent::Injected {
            eps: &f.eps,
            samples: k,
        };
        let mut imm =
            Standalone::<ImmGpuTensors>::new(gpu(), spec(f.model.weights(), f.targets.len(), k))
                .unwrap();
        let out = imm.run((&f.targets, &latent)).unwrap();
        let cpu = f.model.predict(&f.targets, &latent).unwrap();
        let vs_cpu = relative_error(&out, &flatten(&cpu));
        let vs_torch = relative_error(&out, &f.expected_f32);
        println!(
            "{variant}: GPU vs CPU {vs_cpu:.2e}, vs torch f32 {vs_torch:.2e}, {} dispatches",
            imm.dispatch_count()
        );
        assert!(vs_cpu <= TOLERANCE, "{variant}: GPU vs CPU {vs_cpu:.3e}");
        assert!(
            vs_torch <= TOLERANCE,
            "{variant}: GPU vs torch {vs_torch:.3e}"
        );
    }
}

#[test]
fn gpu_batch_equals_each_target_alone() {
    for variant in ["trajformer", "mlp"] {
        let f = load(variant);
        let k = f.model.config().num_samples;
        let per_target = k * f.model.config().nz;
        let mut batch_imm =
            Standalone::<ImmGpuTensors>::new(gpu(), spec(f.model.weights(), f.targets.len(), k))
                .unwrap();
        let latent = Latent::Injected {
            eps: &f.eps,
            samples: k,
        };
        let batch = batch_imm.run((&f.targets, &latent)).unwrap();
        let mut one_imm =
            Standalone::<ImmGpuTensors>::new(gpu(), spec(f.model.weights(), 1, k)).unwrap();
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
                "{variant}: target {i} alone vs batch {err:.3e}"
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
    let f = load("trajformer");
    let mut imm =
        Standalone::<ImmGpuTensors>::new(gpu(), spec(f.model.weights(), f.targets.len(), 1))
            .unwrap();
    let a = imm.run((&f.targets, &Latent::PriorMean)).unwrap();
    let b = imm.run((&f.targets, &Latent::PriorMean)).unwrap();
    assert_eq!(a, b, "z = mean must give identical runs");
    let err = relative_error(&a, &f.expected_mean_f64);
    assert!(err <= TOLERANCE, "mean vs torch {err:.3e}");
    assert!(matches!(
        imm.run((&f.targets, &Latent::Sampled)),
        Err(ImmError::Gpu(_))
    ));
}

#[test]
fn gpu_matches_reference_at_full_widths() {
    for variant in [ImmVariant::Trajformer, ImmVariant::Mlp] {
        let config = ImmConfig {
            variant,
            ..ImmConfig::released()
        };
        let weights = ImmWeights::random(
            config.clone(),
            &mut rng(&format!("full widths {variant:?}")),
        )
        .unwrap();
        let targets = synthetic_targets(2, config.history_len);
        let mut imm = Standalone::<ImmGpuTensors>::new(
            gpu(),
            spec(&weights, targets.len(), config.num_samples),
        )
        .unwrap();
        let out = imm.run((&targets, &Latent::Sampled)).unwrap();
        let cpu = ImmReference::new(weights)
            .predict(&targets, &Latent::Sampled)
            .unwrap();
        let err = relative_error(&out, &flatten(&cpu));
        println!(
            "{variant:?} full widths: GPU vs CPU {err:.2e}, {} dispatches",
            imm.dispatch_count()
        );
        assert!(
            err <= TOLERANCE,
            "{variant:?}: full widths GPU vs CPU {err:.3e}"
        );
    }
}
