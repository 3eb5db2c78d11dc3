//! Sparsity of the `standard` difficulty: like nuScenes, most car and pedestrian tracklets
//! start with fewer than 15 points (paper, "Robustness to Sparsity"). The tracklet rule is
//! the val protocol's: an instance's first annotation must have at least one point.

use std::collections::BTreeMap;
use trajtrack::sim::{AgentKind, Difficulty, SensorPreset, SimConfig, generate_scene};

/// First-frame point counts of the tracklets of `kind` over `scenes` scenes.
fn first_counts(
    difficulty: Difficulty,
    scenes: u64,
    frames: usize,
    seed: u64,
    kind: AgentKind,
) -> Vec<u32> {
    let config = SimConfig {
        preset: SensorPreset::Nuscenes,
        difficulty,
        frames,
        seed,
    };
    let mut out = Vec::new();
    for s in 0..scenes {
        let scene = generate_scene(&config, s);
        let mut first: BTreeMap<u32, u32> = BTreeMap::new();
        for frame in &scene.frames {
            for o in frame.objects.iter().filter(|o| o.kind == kind) {
                first.entry(o.instance).or_insert(o.num_lidar_pts);
            }
        }
        out.extend(first.into_values().filter(|&n| n >= 1));
    }
    out
}

fn histogram(counts: &[u32]) -> String {
    let edges = [1, 5, 10, 15, 20, 50, 100, 200, 500, u32::MAX];
    let mut s = String::new();
    let mut lo = 1;
    for hi in edges.iter().skip(1) {
        let n = counts.iter().filter(|&&c| c >= lo && c < *hi).count();
        s += &format!(
            "[{lo},{}) {n}  ",
            if *hi == u32::MAX {
                "∞".to_string()
            } else {
                hi.to_string()
            }
        );
        lo = *hi;
    }
    s
}

fn fraction_below(counts: &[u32], limit: u32) -> f64 {
    counts.iter().filter(|&&c| c < limit).count() as f64 / counts.len().max(1) as f64
}

#[test]
fn standard_tracklets_mostly_start_sparse() {
    let seed = std::env::var("SIM_TEST_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(5u64);
    println!("SIM_TEST_SEED={seed}");
    for kind in [AgentKind::Car, AgentKind::Pedestrian] {
        // nuScenes scenes have 40 key frames; shorter scenes over-weight the objects already
        // close at frame 0.
        let counts = first_counts(Difficulty::Standard, 3, 40, seed, kind);
        println!(
            "{kind:?}: {} tracklets, {}",
            counts.len(),
            histogram(&counts)
        );
        assert!(
            counts.len() >= 5,
            "{kind:?}: only {} tracklets",
            counts.len()
        );
        let below = fraction_below(&counts, 15);
        assert!(
            below > 0.5,
            "{kind:?}: only {below:.2} start with < 15 points"
        );
    }
}
