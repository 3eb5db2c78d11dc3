//! `trajtrack demo`: until the tracker lands, reports the adapter and runs a
//! GPU self-check of the op kernels against their CPU references.

use super::CliResult;
use rand::{Rng, SeedableRng};
use trajtrack::gpu::{Gpu, ProgramBuilder};
use trajtrack::ops::attention::{AttentionShape, attention, attention_ref};
use trajtrack::ops::conv2d::{Conv2dShape, conv2d, conv2d_ref, pack_weights};

/// Arguments of `trajtrack demo`.
#[derive(clap::Args)]
pub struct Args {
    /// Seed of the self-check's random inputs.
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

/// Relative L2 error allowed in the self-check (f32 kernels vs f64 reference).
const TOLERANCE: f64 = 1e-5;

fn rel_error(out: &[f32], reference: &[f64]) -> f64 {
    let (mut d, mut n) = (0.0, 0.0);
    for (&o, &r) in out.iter().zip(reference) {
        d += (o as f64 - r).powi(2);
        n += r * r;
    }
    if out.iter().any(|v| !v.is_finite()) {
        f64::INFINITY
    } else {
        (d / n.max(f64::MIN_POSITIVE)).sqrt()
    }
}

/// Runs `trajtrack demo`.
pub fn run(args: Args) -> CliResult {
    let gpu = Gpu::from_env()?;
    println!("adapter: {} — {}", gpu.describe(), gpu.reason);
    println!("timestamps inside passes: {}", gpu.timestamps);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(args.seed);
    let mut uniform =
        |n: usize| -> Vec<f32> { (0..n).map(|_| rng.random_range(-1.0f32..1.0)).collect() };

    let conv = Conv2dShape {
        batch: 2,
        cin: 16,
        h: 15,
        w: 17,
        cout: 24,
        ksize: 3,
        stride: 2,
        relu: true,
    };
    let (ho, wo) = conv.out_hw();
    let (x, w, bias) = (uniform(2 * 16 * 15 * 17), uniform(24 * 16 * 9), uniform(24));
    let att = AttentionShape::dense(3, 12, 4, 8, 32);
    let (q, k, v) = (
        uniform(3 * 12 * 256),
        uniform(3 * 4 * 256),
        uniform(3 * 4 * 256),
    );

    let mut b = ProgramBuilder::new(&gpu);
    let (tx, tw, tb) = (
        b.constant("x", &x),
        b.constant("w", &pack_weights(&conv, &w)),
        b.constant("b", &bias),
    );
    let ty = b.tensor("y", 2 * 24 * ho * wo);
    conv2d(&mut b, &conv, tx, tw, tb, ty)?;
    let (tq, tk, tv, to) = (
        b.constant("q", &q),
        b.constant("k", &k),
        b.constant("v", &v),
        b.tensor("o", q.len()),
    );
    attention(&mut b, &att, tq, tk, tv, to)?;
    b.read_back(ty);
    b.read_back(to);
    let mut p = b.build()?;
    let start = std::time::Instant::now();
    p.run()?;
    let elapsed = start.elapsed();
    let checks = [
        (
            "conv2d 3x3 s2",
            rel_error(p.read(ty), &conv2d_ref(&conv, &x, &w, &bias)),
        ),
        (
            "attention",
            rel_error(
                p.read(to),
                &attention_ref(&att, &q, &k, &v, &vec![0.0; q.len()]),
            ),
        ),
    ];
    println!(
        "self-check (one submit, {:.1} ms including first-dispatch compilation):",
        elapsed.as_secs_f64() * 1e3
    );
    let mut ok = true;
    for (name, err) in checks {
        let pass = err <= TOLERANCE;
        ok &= pass;
        println!(
            "  {name:<16} rel error {err:.2e}  {}",
            if pass { "ok" } else { "FAILED" }
        );
    }
    if let Some(profile) = p.profile() {
        for (pass, us) in &profile.passes {
            println!("  GPU time {pass:<10} {us:8.1} µs");
        }
    }
    if ok {
        Ok(())
    } else {
        Err("GPU self-check failed".into())
    }
}
