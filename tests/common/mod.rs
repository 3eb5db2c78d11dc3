//! Shared harness of the shader-level tests: one device per test binary,
//! replayable random seeds, NaN-poisoned outputs and f64 comparisons.
#![allow(dead_code)]

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::sync::OnceLock;
use trajtrack::gpu::{AdapterRequest, Gpu};
use trajtrack::ops::variant::{KernelChoice, KernelVariant, WeightFormat};

/// Environment variable that replays a test's random inputs.
pub const SEED_ENV: &str = "TRAJTRACK_SEED";

/// The one device of this test binary (lavapipe on a headless box), with
/// timestamps on, so that the tests that check profiles see them, and the
/// fused IMM's weights in f32 whatever the adapter (the f16 ones have
/// their own tolerance: [`half_gpu`]).
pub fn gpu() -> &'static Gpu {
    static GPU: OnceLock<Gpu> = OnceLock::new();
    GPU.get_or_init(|| {
        let request = AdapterRequest::from_env()
            .with_profile(true)
            .with_imm_weights(WeightFormat::F32);
        let gpu =
            Gpu::new(&request).unwrap_or_else(|e| panic!("no GPU adapter for the tests: {e}"));
        eprintln!("adapter: {}", gpu.describe());
        gpu
    })
}

/// A device of this test binary (the adapter [`gpu`] would take,
/// timestamps on, f32 IMM weights) whose kernel variant is forced to `v`;
/// one per variant. The choice goes through the request, never the process
/// environment.
pub fn variant_gpu(v: KernelVariant) -> &'static Gpu {
    static GPUS: [OnceLock<Gpu>; 2] = [OnceLock::new(), OnceLock::new()];
    let at = KernelVariant::ALL.iter().position(|&a| a == v).unwrap();
    GPUS[at].get_or_init(|| open(v, WeightFormat::F32))
}

/// The `tiled` device with the fused IMM's weights stored as f16.
pub fn half_gpu() -> &'static Gpu {
    static GPU: OnceLock<Gpu> = OnceLock::new();
    GPU.get_or_init(|| open(KernelVariant::Tiled, WeightFormat::F16))
}

fn open(v: KernelVariant, weights: WeightFormat) -> Gpu {
    let request = AdapterRequest::from_env()
        .with_profile(true)
        .with_kernels(KernelChoice::Forced(v))
        .with_imm_weights(weights);
    let gpu = Gpu::new(&request).unwrap_or_else(|e| panic!("no GPU adapter for {v}: {e}"));
    eprintln!("adapter: {}", gpu.describe());
    gpu
}

/// A fresh random generator for test `name`, seeded from `TRAJTRACK_SEED`
/// or the clock; the seed is printed so a failure can be replayed.
pub fn rng(name: &str) -> ChaCha8Rng {
    let seed = std::env::var(SEED_ENV)
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| {
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(1, |d| d.as_nanos() as u64)
        });
    eprintln!("{name}: seed {seed} (replay with {SEED_ENV}={seed})");
    ChaCha8Rng::seed_from_u64(seed)
}

/// `n` values uniform in [−1, 1).
pub fn uniform(rng: &mut ChaCha8Rng, n: usize) -> Vec<f32> {
    (0..n).map(|_| rng.random_range(-1.0f32..1.0)).collect()
}

/// `n` NaNs, written into outputs before a run so untouched elements show.
pub fn poison(n: usize) -> Vec<f32> {
    vec![f32::NAN; n]
}

/// Asserts ‖out − ref‖₂ / ‖ref‖₂ ≤ `rel_tol`, with no NaN in `out`;
/// prints the relative and the max-abs error.
pub fn assert_close(what: &str, out: &[f32], reference: &[f64], rel_tol: f64) {
    assert_eq!(out.len(), reference.len(), "{what}: length");
    if let Some(i) = out.iter().position(|v| !v.is_finite()) {
        panic!(
            "{what}: element {i} is {} (reference {})",
            out[i], reference[i]
        );
    }
    let mut diff = 0.0;
    let mut norm = 0.0;
    let mut max_abs: f64 = 0.0;
    for (&o, &r) in out.iter().zip(reference) {
        let d = o as f64 - r;
        diff += d * d;
        norm += r * r;
        max_abs = max_abs.max(d.abs());
    }
    let rel = diff.sqrt() / norm.sqrt().max(f64::MIN_POSITIVE);
    eprintln!(
        "{what}: rel L2 error {rel:.3e}, max abs error {max_abs:.3e} (tolerance {rel_tol:.0e})"
    );
    assert!(
        rel <= rel_tol,
        "{what}: relative error {rel:.3e} exceeds {rel_tol:.0e} (max abs {max_abs:.3e})"
    );
}
