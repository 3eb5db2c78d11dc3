//! Stage 1 configuration, official tensor table, batch-norm folding and the
//! dense BEV tail (conv_out → fuser → head) against its CPU reference.
//! Tolerance for the 14-layer f32 chain: relative L2 error ≤ 1e-4.

use crate::common;

use common::{assert_close, gpu, poison, rng, uniform};
use trajtrack::gpu::ProgramBuilder;
use trajtrack::model::stage1::Stage1Config;
use trajtrack::model::stage1::dense::{DenseTailWeights, dense_tail, dense_tail_ref};
use trajtrack::model::stage1::fold::{BatchNorm, fold_batch_norm};
use trajtrack::model::stage1::names::{learnable_parameters, stage1_bn_counters, stage1_tensors};

const CHAIN_TOL: f64 = 1e-4;

#[test]
fn every_preset_builds_and_lite_is_a_tenth_of_full() {
    for name in Stage1Config::PRESETS {
        let cfg = Stage1Config::preset(name).unwrap_or_else(|| panic!("preset {name}"));
        assert_eq!(
            cfg.stage_shapes(),
            [[21, 128, 128], [11, 64, 64], [6, 32, 32], [3, 16, 16]]
        );
    }
    assert!(Stage1Config::preset("nuscenes-unicorn").is_none());
    let full = Stage1Config::preset("nuscenes-car")
        .unwrap()
        .macs_reference_scene();
    let lite = Stage1Config::preset("lite-car")
        .unwrap()
        .macs_reference_scene();
    // The docs/stage1.md §9 total for the full car model is ≈ 2.38 G MAC.
    assert!(
        (full / 1e9 - 2.38).abs() < 0.02,
        "full car model: {full:e} MAC"
    );
    assert!(lite <= full / 10.0, "lite {lite:e} vs full {full:e}");
}

#[test]
fn the_official_tensor_table_matches_the_spec_counts() {
    // Entries of a checkpoint = float tensors + BN step counters.
    let entries = |name: &str| {
        let cfg = Stage1Config::preset(name).unwrap();
        let mut names: Vec<String> = stage1_tensors(&cfg).into_iter().map(|t| t.name).collect();
        names.extend(stage1_bn_counters(&cfg));
        names
    };
    let car = entries("nuscenes-car");
    assert_eq!(car.len(), 225);
    assert_eq!(
        car.iter()
            .filter(|n| n.starts_with("backbone.backbone."))
            .count(),
        142
    );
    let car_params = learnable_parameters(&stage1_tensors(
        &Stage1Config::preset("nuscenes-car").unwrap(),
    ));
    let ped_params = learnable_parameters(&stage1_tensors(
        &Stage1Config::preset("nuscenes-pedestrian").unwrap(),
    ));
    assert_eq!(car_params, 34_789_862);
    // An earlier note said pedestrian lacks "12" head.wlh_mlp entries, but its own listing
    // (two Linear layers with bias and one BN) is 9 entries, and 9 is what
    // makes the car total 225.
    assert_eq!(car.len() - entries("nuscenes-pedestrian").len(), 9);
    assert_eq!(car_params - ped_params, 132_864);
    let w = stage1_tensors(&Stage1Config::preset("nuscenes-car").unwrap())
        .into_iter()
        .find(|t| t.name == "backbone.backbone.conv2.0.0.weight")
        .unwrap();
    assert_eq!(w.shape, vec![32, 3, 3, 3, 16]);
}

#[test]
fn batch_norm_folds_as_the_spec_writes_it() {
    // Two output channels, two weights each; by hand:
    // s = γ/√(σ²+ε): s0 = 2/√(4+0.001), s1 = 0.5/√(0.25+0.001).
    let bn = BatchNorm {
        weight: vec![2.0, 0.5],
        bias: vec![1.0, -1.0],
        running_mean: vec![0.5, 2.0],
        running_var: vec![4.0, 0.25],
    };
    let (w, b) = fold_batch_norm(&[1.0, -2.0, 3.0, 4.0], Some(&[0.0, 1.0]), &bn, 1e-3);
    let s0 = 2.0 / (4.001f64).sqrt();
    let s1 = 0.5 / (0.251f64).sqrt();
    let expect_w = [s0, -2.0 * s0, 3.0 * s1, 4.0 * s1];
    let expect_b = [s0 * (0.0 - 0.5) + 1.0, s1 * (1.0 - 2.0) - 1.0];
    for (g, e) in w.iter().zip(expect_w).chain(b.iter().zip(expect_b)) {
        assert!((*g as f64 - e).abs() < 1e-6, "{g} vs {e}");
    }
}

fn run_tail(
    cfg: &Stage1Config,
    w: &DenseTailWeights,
    targets: usize,
    bev: &[f32],
    wlh: &[f32],
) -> Vec<f32> {
    let mut b = ProgramBuilder::new(gpu());
    let tb = b.constant("bev", bev);
    let tw = b.constant("wlh", wlh);
    let out = dense_tail(&mut b, cfg, w, targets, tb, tw).unwrap();
    b.read_back(out);
    let mut p = b.build().unwrap();
    p.write(out, &poison(targets * 6)).unwrap();
    p.run().unwrap();
    if let Some(profile) = p.profile() {
        let names: Vec<&str> = profile.passes.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(names, ["conv_out", "fuser", "head"]);
    }
    p.read::<f32>(out).to_vec()
}

fn bev_input(r: &mut rand_chacha::ChaCha8Rng, cfg: &Stage1Config, targets: usize) -> Vec<f32> {
    // Sparse non-negative features, as the backbone's ReLU output scattered to BEV.
    uniform(r, 2 * targets * cfg.bev_in_channels() * 16 * 16)
        .into_iter()
        .map(|v| (v - 0.6).max(0.0) * 3.0)
        .collect()
}

#[test]
fn dense_tail_matches_reference_lite_batched_and_alone() {
    let mut r = rng("stage1_dense_lite");
    for name in ["lite-car", "lite-pedestrian"] {
        let cfg = Stage1Config::preset(name).unwrap();
        let w = DenseTailWeights::random(&cfg, &mut r);
        let targets = 3;
        let bev = bev_input(&mut r, &cfg, targets);
        let wlh: Vec<f32> = uniform(&mut r, 3 * targets)
            .iter()
            .map(|v| v + 3.0)
            .collect();
        let out = run_tail(&cfg, &w, targets, &bev, &wlh);
        assert_close(
            &format!("{name} dense tail, 3 targets"),
            &out,
            &dense_tail_ref(&cfg, &w, targets, &bev, &wlh),
            CHAIN_TOL,
        );
        // Target isolation: target 1 alone gives its batched result.
        let per = bev.len() / targets;
        let alone = run_tail(&cfg, &w, 1, &bev[per..2 * per], &wlh[3..6]);
        let batched: Vec<f64> = out[6..12].iter().map(|&v| v as f64).collect();
        assert_close(
            &format!("{name} target 1 alone vs batched"),
            &alone,
            &batched,
            1e-6,
        );
    }
}

#[test]
fn dense_tail_matches_reference_full_width() {
    let mut r = rng("stage1_dense_full");
    let cfg = Stage1Config::preset("nuscenes-car").unwrap();
    let w = DenseTailWeights::random(&cfg, &mut r);
    let bev = bev_input(&mut r, &cfg, 1);
    let wlh = [1.9f32, 4.6, 1.7];
    let out = run_tail(&cfg, &w, 1, &bev, &wlh);
    assert_close(
        "full car dense tail",
        &out,
        &dense_tail_ref(&cfg, &w, 1, &bev, &wlh),
        CHAIN_TOL,
    );
}
