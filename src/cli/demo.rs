//! `trajtrack demo`, the README's main command: simulates a nuScenes-preset
//! scene set in memory with a fixed seed, tracks every car and pedestrian
//! with the shipped lite weights under `paper` refinement, `none` (Stage 1
//! alone) and the baselines `kalman` and `zero` (zero motion, the first box
//! held), prints the Success/Precision table with the tracklet counts and
//! static shares, the frame rates and the adapter, and writes PNGs.

use super::CliResult;
use super::eval::{SummaryRow, print_table, summary};
use super::progress;
use super::runner::{Method, RunOutput, RunSettings, run_tracker};
use std::path::{Path, PathBuf};
use trajtrack::data::{Category, DatasetFormat, Tracklet, total_frames};
use trajtrack::eval::SuccessPrecision;
use trajtrack::eval::estimates::write_moving_tracklets;
use trajtrack::eval::ope::summarize;
use trajtrack::eval::plots::curve_series;
use trajtrack::gpu::Gpu;
use trajtrack::render::curves::{CurveSeries, curves_png};
use trajtrack::sim::{Difficulty, SensorPreset, SimConfig, generate_scene, scene_tracklets};
use trajtrack::tracker::refine::{BlendSettings, GlobalRule};
use trajtrack::tracker::search::SearchCentre;

/// Arguments of `trajtrack demo`.
#[derive(clap::Args)]
pub struct Args {
    /// Simulated scenes (the default fits about two minutes on a 2-core
    /// machine's lavapipe; raise it on a real GPU).
    #[arg(long, default_value_t = 1)]
    scenes: usize,
    /// Key frames per scene (2 Hz).
    #[arg(long, default_value_t = 8)]
    frames: usize,
    /// Simulator seed (the shipped weights were trained on other seeds).
    #[arg(long, default_value_t = 2026)]
    seed: u64,
    /// Tracklets in flight at once.
    #[arg(long, default_value_t = 64)]
    batch: usize,
    /// Weight files (default: the shipped `assets/lite-<category>.safetensors`).
    #[arg(long)]
    weights: Vec<PathBuf>,
    /// Directory for the PNGs.
    #[arg(long, default_value = "demo-output")]
    out: PathBuf,
    /// No progress bars on stderr.
    #[arg(long)]
    quiet: bool,
}

/// The simulated tracklets of the demo: every car and pedestrian whose
/// first frame holds a point (the nuScenes `val` rule).
pub fn demo_tracklets(scenes: usize, frames: usize, seed: u64) -> Vec<Tracklet> {
    let config = SimConfig {
        preset: SensorPreset::Nuscenes,
        difficulty: Difficulty::Standard,
        frames,
        seed,
    };
    (0..scenes)
        .flat_map(|i| {
            let scene = generate_scene(&config, i as u64);
            scene_tracklets(
                &scene,
                &format!("demo-{seed}-{i}"),
                &[Category::Car, Category::Pedestrian],
                1,
            )
        })
        .collect()
}

/// Runs `trajtrack demo`.
pub fn run(args: Args) -> CliResult {
    let gpu = Gpu::from_env()?;
    println!("adapter: {} ({})", gpu.describe(), gpu.reason);
    let t = std::time::Instant::now();
    let tracklets = demo_tracklets(args.scenes, args.frames, args.seed);
    let frames = total_frames(&tracklets);
    println!(
        "simulated {} nuScenes-preset scenes × {} frames (seed {}) in {:.1} s: {} car and pedestrian tracklets, {frames} frames",
        args.scenes,
        args.frames,
        args.seed,
        t.elapsed().as_secs_f64(),
        tracklets.len(),
    );
    let mut runs: Vec<(String, Vec<SummaryRow>)> = Vec::new();
    let mut pooled: Vec<(String, SuccessPrecision)> = Vec::new();
    let mut rates = Vec::new();
    let mut views = Vec::new();
    for method in [Method::Paper, Method::None, Method::Kalman, Method::Zero] {
        let bar = progress::bar(&method.name(), frames as u64, "frames", args.quiet)?;
        let settings = RunSettings {
            method,
            lambda: 0.5,
            global_rule: GlobalRule::default(),
            blend: BlendSettings::default(),
            deadband: 0.0,
            search: SearchCentre::Last,
            batch: args.batch,
            format: DatasetFormat::Nuscenes,
        };
        let out = run_tracker(
            Some(&gpu),
            tracklets.clone(),
            &settings,
            &args.weights,
            &bar,
        )?;
        bar.finish_and_clear();
        rates.push(format!(
            "{:<42}{:.1} frames/s ({frames} frames in {:.1} s, batch {})",
            out.label,
            frames as f64 / out.seconds.max(1e-9),
            out.seconds,
            args.batch
        ));
        let mut all = SuccessPrecision::default();
        for acc in summarize(&out.records).values() {
            all.merge(acc);
        }
        pooled.push((out.label.clone(), all));
        if method == Method::Paper {
            views = tracklet_pngs(&out, &args.out)?;
        }
        runs.push((out.label, summary(&out.records)));
    }
    let table: Vec<(&str, &[SummaryRow])> = runs
        .iter()
        .map(|(l, r)| (l.as_str(), r.as_slice()))
        .collect();
    print_table(&table);
    for r in rates {
        println!("{r}");
    }
    let curves = args.out.join("curves.png");
    let series: Vec<CurveSeries> = pooled.iter().map(|(l, a)| curve_series(l, a)).collect();
    curves_png(&series, &curves)?;
    for path in std::iter::once(&curves).chain(&views) {
        println!("wrote {}", path.display());
    }
    println!("adapter: {}", gpu.describe());
    Ok(())
}

/// Draws, per category of the `paper` run, the longest moving tracklet with
/// b_local, b_global and the chosen box ([`write_moving_tracklets`]); returns
/// the PNGs written and prints a line for each category that has none.
fn tracklet_pngs(run: &RunOutput, dir: &Path) -> Result<Vec<PathBuf>, Box<dyn std::error::Error>> {
    let written = write_moving_tracklets(dir, &run.records, |r, f| run.cloud(r, f))?;
    let mut paths = Vec::new();
    for (category, path) in written {
        match path {
            Some(p) => paths.push(p),
            None => println!("no moving {category} tracklet to draw (all static)"),
        }
    }
    Ok(paths)
}
