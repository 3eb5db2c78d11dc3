//! The f64 CPU reference of the IMM against golden fixtures written by the
//! PyTorch reference (`train/make_imm_fixtures.py`, injected ε), plus batch,
//! determinism and sampling properties.
//!
//! Relative error = max |rust − golden| over all coordinates divided by the
//! largest |golden − origin| (the trajectory's extent), so the large global
//! coordinates do not hide errors.

use crate::imm_common;

use imm_common::{load, relative_error};
use trajtrack::model::imm::{ImmConfig, ImmError, ImmFrame, ImmVariant, Latent, sample_eps};

/// The PyTorch float32 run differs from f64 by rounding only.
const F32_TOLERANCE: f64 = 1e-4;
/// The PyTorch float64 run of the same f32 weights and inputs.
const F64_TOLERANCE: f64 = 1e-9;

fn check_golden(variant: &str, expected_variant: ImmVariant) {
    let f = load(variant);
    assert_eq!(f.model.config().variant, expected_variant);
    let k = f.model.config().num_samples;
    let latent = Latent::Injected {
        eps: &f.eps,
        samples: k,
    };
    let out = f.model.predict(&f.targets, &latent).unwrap();
    let err32 = relative_error(&out, &f.expected_f32);
    let err64 = relative_error(&out, &f.expected_f64);
    println!("{variant}: relative error vs torch f32 {err32:.2e}, vs torch f64 {err64:.2e}");
    assert!(
        err32 <= F32_TOLERANCE,
        "{variant}: f32 relative error {err32:.3e}"
    );
    assert!(
        err64 <= F64_TOLERANCE,
        "{variant}: f64 relative error {err64:.3e}"
    );

    let mean = f.model.predict(&f.targets, &Latent::PriorMean).unwrap();
    let err_mean = relative_error(&mean, &f.expected_mean_f64);
    println!("{variant}: z = mean relative error vs torch f64 {err_mean:.2e}");
    assert!(
        err_mean <= F64_TOLERANCE,
        "{variant}: mean relative error {err_mean:.3e}"
    );
}

#[test]
fn trajformer_matches_pytorch_golden() {
    check_golden("trajformer", ImmVariant::Trajformer);
}

#[test]
fn mlp_variant_matches_pytorch_golden() {
    check_golden("mlp", ImmVariant::Mlp);
}

#[test]
fn heading_frame_matches_pytorch_golden() {
    // The network's coordinates rotated into each target's heading and its
    // outputs offsets from constant velocity (docs/imm.md §2.1); the
    // fixture's targets head three ways, one of them turning. Both
    // networks: the MLP ablation in this frame is the shipped KITTI IMM's
    // (assets/README.md).
    for (fixture, variant) in [
        ("trajformer_heading", ImmVariant::Trajformer),
        ("mlp_heading", ImmVariant::Mlp),
    ] {
        assert_eq!(
            load(fixture).model.config().frame,
            ImmFrame::HeadingResidual
        );
        check_golden(fixture, variant);
    }
}

#[test]
fn batch_equals_each_target_alone() {
    for variant in ["trajformer", "mlp"] {
        let f = load(variant);
        let k = f.model.config().num_samples;
        let per_target = k * f.model.config().nz;
        let latent = Latent::Injected {
            eps: &f.eps,
            samples: k,
        };
        let batch = f.model.predict(&f.targets, &latent).unwrap();
        let sampled = f.model.predict(&f.targets, &Latent::Sampled).unwrap();
        for (i, target) in f.targets.iter().enumerate() {
            let eps = &f.eps[i * per_target..(i + 1) * per_target];
            let one = std::slice::from_ref(target);
            let alone = f
                .model
                .predict(one, &Latent::Injected { eps, samples: k })
                .unwrap();
            assert_eq!(alone[0], batch[i], "{variant}: target {i} injected");
            let alone = f.model.predict(one, &Latent::Sampled).unwrap();
            assert_eq!(alone[0], sampled[i], "{variant}: target {i} sampled");
        }
    }
}

#[test]
fn prior_mean_is_deterministic_and_equals_zero_eps() {
    let f = load("trajformer");
    let a = f.model.predict(&f.targets, &Latent::PriorMean).unwrap();
    let b = f.model.predict(&f.targets, &Latent::PriorMean).unwrap();
    assert_eq!(a, b);
    assert!(a.iter().all(|t| t.samples == 1));
    let zeros = vec![0.0; f.targets.len() * f.model.config().nz];
    let z0 = f
        .model
        .predict(
            &f.targets,
            &Latent::Injected {
                eps: &zeros,
                samples: 1,
            },
        )
        .unwrap();
    assert_eq!(a, z0);
}

/// The point estimate and its samples in one call: sample 0 is the prior
/// mean's trajectory and samples 1..=K are `Sampled`'s, exactly (each
/// sample decodes on its own, so the split changes no rounding).
#[test]
fn prior_mean_and_sampled_is_the_prior_mean_then_the_samples() {
    for variant in ["trajformer", "mlp"] {
        let f = load(variant);
        let k = f.model.config().num_samples;
        let both = f
            .model
            .predict(&f.targets, &Latent::PriorMeanAndSampled)
            .unwrap();
        let mean = f.model.predict(&f.targets, &Latent::PriorMean).unwrap();
        let sampled = f.model.predict(&f.targets, &Latent::Sampled).unwrap();
        for (i, t) in both.iter().enumerate() {
            assert_eq!(t.samples, k + 1, "{variant}: target {i}");
            assert_eq!(t.origin, mean[i].origin);
            let (first, rest) = t.offsets.split_at(t.horizon);
            assert_eq!(
                first,
                &mean[i].offsets[..],
                "{variant}: target {i} prior mean"
            );
            assert_eq!(
                rest,
                &sampled[i].offsets[..],
                "{variant}: target {i} samples"
            );
        }
    }
}

#[test]
fn seeded_sampling_is_reproducible_and_per_stream() {
    let f = load("trajformer");
    let config = f.model.config();
    let a = f.model.predict(&f.targets, &Latent::Sampled).unwrap();
    let b = f.model.predict(&f.targets, &Latent::Sampled).unwrap();
    assert_eq!(a, b, "same seed and streams must give the same samples");
    assert!(a.iter().all(|t| t.samples == config.num_samples));

    // Sampling is exactly injection of `sample_eps`.
    let eps: Vec<f64> = f
        .targets
        .iter()
        .flat_map(|t| sample_eps(config, t.stream))
        .collect();
    let injected = f
        .model
        .predict(
            &f.targets,
            &Latent::Injected {
                eps: &eps,
                samples: config.num_samples,
            },
        )
        .unwrap();
    assert_eq!(a, injected);

    // Streams and seeds change the draw; samples within a target differ.
    assert_ne!(sample_eps(config, 0), sample_eps(config, 1));
    let reseeded = ImmConfig {
        seed: config.seed + 1,
        ..config.clone()
    };
    assert_ne!(sample_eps(config, 0), sample_eps(&reseeded, 0));
    let t0 = &a[0];
    assert_ne!(t0.position(0, 11), t0.position(1, 11));
}

#[test]
fn bad_inputs_are_typed_errors() {
    let f = load("trajformer");
    let mut short = f.targets[0].clone();
    short.history.pop();
    assert!(matches!(
        f.model.predict(&[short], &Latent::PriorMean),
        Err(ImmError::HistoryLength {
            target: 0,
            expected: 4,
            found: 3
        })
    ));
    let mut nan = f.targets[1].clone();
    nan.history[2][1] = f64::NAN;
    assert!(matches!(
        f.model
            .predict(&[f.targets[0].clone(), nan], &Latent::PriorMean),
        Err(ImmError::NonFinite { target: 1 })
    ));
    let mut inf = f.targets[0].clone();
    inf.heading = f64::INFINITY;
    assert!(matches!(
        f.model.predict(&[inf], &Latent::PriorMean),
        Err(ImmError::NonFinite { .. })
    ));
    let eps = vec![0.0; 5];
    assert!(matches!(
        f.model.predict(
            &f.targets,
            &Latent::Injected {
                eps: &eps,
                samples: 2
            }
        ),
        Err(ImmError::Epsilon { .. })
    ));
    let nan_eps = vec![f64::NAN; f.targets.len() * f.model.config().nz];
    assert!(matches!(
        f.model.predict(
            &f.targets,
            &Latent::Injected {
                eps: &nan_eps,
                samples: 1
            }
        ),
        Err(ImmError::Epsilon { .. })
    ));
    assert!(f.model.predict(&[], &Latent::Sampled).unwrap().is_empty());
}
