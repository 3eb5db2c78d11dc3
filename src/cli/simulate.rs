//! `trajtrack simulate`: generates a simulated LiDAR dataset on disk.
//!
//! Splits: the first `scenes − val_scenes` scenes are the training split, the rest the
//! validation split. nuScenes output names them after the official `train_track` and `val`
//! scene lists, so the nuScenes reader's `train_track` / `val` splits find them; KITTI output
//! numbers training scenes 0000… (split `train`) and validation scenes 0019, 0020 (split
//! `test`, the one the SOT protocol evaluates; with a single validation scene, `test_tiny`).
//! A `trajtrack-sim.json` manifest records the settings, which scene went where and which
//! reader split finds them.

use super::progress;
use super::{CliResult, option_parser};
use std::path::{Path, PathBuf};
use trajtrack::data::{Category, kitti, nuscenes};
use trajtrack::eval::ope::box_record;
use trajtrack::geometry::count_points_in_box;
use trajtrack::sim::{self, Difficulty, OutputFormat, SensorPreset, SimConfig};

/// Arguments of `trajtrack simulate`.
#[derive(clap::Args)]
pub struct Args {
    /// Sensor preset.
    #[arg(long, value_parser = option_parser::<SensorPreset>(), default_value = "nuscenes")]
    preset: SensorPreset,
    /// Output format (defaults to the preset's own).
    #[arg(long, value_parser = option_parser::<OutputFormat>())]
    format: Option<OutputFormat>,
    /// Number of scenes in all (training + validation).
    #[arg(long, default_value_t = 10)]
    scenes: usize,
    /// How many of them form the validation split (default: a fifth, at least one).
    #[arg(long)]
    val_scenes: Option<usize>,
    /// Frames (key frames) per scene.
    #[arg(long, default_value_t = 40)]
    frames: usize,
    /// Random seed; the same seed gives the same bytes.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Difficulty preset.
    #[arg(long, value_parser = option_parser::<Difficulty>(), default_value = "standard")]
    difficulty: Difficulty,
    /// Keep only points within this many metres of an annotated box (default: keep all).
    #[arg(long)]
    crop: Option<f64>,
    /// Output directory (the nuScenes dataroot, or the KITTI tracking root holding `training/`).
    #[arg(long)]
    out: PathBuf,
    /// After writing, read the validation split back and log, per category, its tracklets'
    /// first-frame point counts as a histogram.
    #[arg(long)]
    report: bool,
    /// Instead of a dataset, write the car and pedestrian box trajectories of all
    /// `--scenes` scenes (no LiDAR sweep, no scene-name limit) to `--out` as JSON lines.
    #[arg(long)]
    trajectories_only: bool,
    /// No progress bar on stderr.
    #[arg(long)]
    quiet: bool,
}

/// Runs `trajtrack simulate`.
pub fn run(args: Args) -> CliResult {
    if args.scenes == 0 || args.frames == 0 {
        return Err("--scenes and --frames must be at least 1".into());
    }
    if args.crop.is_some_and(|c| !(c.is_finite() && c >= 0.0)) {
        return Err("--crop must be a non-negative number of metres".into());
    }
    let n_val = args
        .val_scenes
        .unwrap_or((args.scenes / 5).max(1))
        .min(args.scenes);
    let n_train = args.scenes - n_val;
    let format = args.format.unwrap_or(match args.preset {
        SensorPreset::Nuscenes => OutputFormat::Nuscenes,
        SensorPreset::Kitti => OutputFormat::Kitti,
    });
    let config = SimConfig {
        preset: args.preset,
        difficulty: args.difficulty,
        frames: args.frames,
        seed: args.seed,
    };
    if args.trajectories_only {
        return write_trajectories(&args.out, &config, format, args.scenes, args.quiet);
    }
    let names = scene_names(format, n_train, n_val)?;
    std::fs::create_dir_all(&args.out)
        .map_err(|e| format!("creating {}: {e}", args.out.display()))?;

    let bar = progress::bar("simulate", args.scenes as u64, "scenes", args.quiet)?;
    let mut pending = Vec::new();
    for (i, name) in names.iter().enumerate() {
        bar.set_message(name.clone());
        let scene = sim::generate_scene(&config, i as u64);
        let input = sim::scene_input(&scene, name.clone(), format, args.crop);
        match format {
            OutputFormat::Nuscenes => pending.push(input),
            OutputFormat::Kitti => {
                let options = kitti::KittiWriteOptions {
                    first_sequence: kitti_sequence(i, n_train),
                    ..Default::default()
                };
                kitti::write_dataset(
                    &args.out.join("training"),
                    std::slice::from_ref(&input),
                    &options,
                )?;
            }
        }
        bar.inc(1);
    }
    if format == OutputFormat::Nuscenes {
        bar.set_message("writing tables and clouds");
        nuscenes::write_dataset(&args.out, "v1.0-trainval", &pending)?;
    }
    bar.finish_with_message("done");
    write_manifest(&args, &config, format, &names, n_train)?;
    log::info!(
        "wrote {} scenes ({} train, {} val) of {} frames to {} ({:.1} MB on disk)",
        args.scenes,
        n_train,
        n_val,
        args.frames,
        args.out.display(),
        dir_size(&args.out) as f64 / 1e6
    );
    if args.report {
        report_val(&args.out, format, n_train, n_val)?;
    }
    Ok(())
}

/// One trajectory line of `--trajectories-only`.
#[derive(serde::Serialize)]
struct TrajectoryLine<'a> {
    scene: usize,
    instance: u32,
    category: &'a str,
    frame_dt: f64,
    frames: &'a [usize],
    /// [x, y, z, w, l, h, yaw] per frame.
    boxes: Vec<[f64; 7]>,
}

/// Writes the car and pedestrian trajectories of scenes `0..scenes` to `out` (JSON lines).
fn write_trajectories(
    out: &Path,
    config: &SimConfig,
    format: OutputFormat,
    scenes: usize,
    quiet: bool,
) -> CliResult {
    use std::io::Write;
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| format!("creating {}: {e}", dir.display()))?;
    }
    let file = std::fs::File::create(out).map_err(|e| format!("{}: {e}", out.display()))?;
    let mut w = std::io::BufWriter::new(file);
    let bar = progress::bar("simulate", scenes as u64, "scenes", quiet)?;
    let frame_dt = sim::SensorSpec::preset(config.preset).frame_dt();
    let mut count = 0usize;
    for i in 0..scenes {
        let scene = sim::generate_scene_motion(config, i as u64);
        let categories = [Category::Car, Category::Pedestrian];
        for t in sim::scene_trajectories(&scene, format, &categories) {
            let line = TrajectoryLine {
                scene: i,
                instance: t.instance,
                category: t.category.name(),
                frame_dt,
                frames: &t.frames,
                boxes: t.boxes.iter().map(box_record).collect(),
            };
            serde_json::to_writer(&mut w, &line)?;
            w.write_all(b"\n")
                .map_err(|e| format!("{}: {e}", out.display()))?;
            count += 1;
        }
        bar.inc(1);
    }
    w.flush().map_err(|e| format!("{}: {e}", out.display()))?;
    bar.finish_and_clear();
    log::info!(
        "wrote {count} trajectories of {scenes} scenes to {}",
        out.display()
    );
    Ok(())
}

/// Names of the scenes: training first, then validation.
fn scene_names(
    format: OutputFormat,
    n_train: usize,
    n_val: usize,
) -> Result<Vec<String>, Box<dyn std::error::Error>> {
    match format {
        OutputFormat::Nuscenes => {
            let train = nuscenes::split_scenes("train_track")?;
            let val = nuscenes::split_scenes("val")?;
            if n_train > train.len() || n_val > val.len() {
                return Err(format!(
                    "nuScenes names allow at most {} training and {} validation scenes",
                    train.len(),
                    val.len()
                )
                .into());
            }
            Ok(train[..n_train]
                .iter()
                .chain(&val[..n_val])
                .map(|s| s.to_string())
                .collect())
        }
        OutputFormat::Kitti => {
            if n_train > 17 || n_val > 2 {
                return Err("KITTI sequences allow at most 17 training (0000–0016) and 2 validation (0019–0020) scenes".into());
            }
            Ok((0..n_train + n_val)
                .map(|i| format!("{:04}", kitti_sequence(i, n_train)))
                .collect())
        }
    }
}

/// KITTI sequence number of scene `i`: training scenes from 0, validation scenes from 19.
fn kitti_sequence(i: usize, n_train: usize) -> u32 {
    if i < n_train {
        i as u32
    } else {
        19 + (i - n_train) as u32
    }
}

fn write_manifest(
    args: &Args,
    config: &SimConfig,
    format: OutputFormat,
    names: &[String],
    n_train: usize,
) -> CliResult {
    let n_val = names.len() - n_train;
    // The KITTI reader's splits name fixed sequence sets (train 0–16, test 19–20, and their
    // TINY variants 0 and 19); other counts are read sequence by sequence.
    let (train_split, val_split) = match format {
        OutputFormat::Nuscenes => (Some("train_track"), Some("val")),
        OutputFormat::Kitti => (
            match n_train {
                17 => Some("train"),
                1 => Some("train_tiny"),
                _ => None,
            },
            match n_val {
                2 => Some("test"),
                1 => Some("test_tiny"),
                _ => None,
            },
        ),
    };
    let manifest = serde_json::json!({
        "generator": "trajtrack simulate",
        "preset": format!("{:?}", config.preset),
        "format": format!("{format:?}"),
        "difficulty": format!("{:?}", config.difficulty),
        "frames_per_scene": config.frames,
        "seed": config.seed,
        "crop_m": args.crop,
        "splits": {
            "train": { "reader_split": train_split, "scenes": names[..n_train] },
            "val": { "reader_split": val_split, "scenes": names[n_train..] },
        },
    });
    let path = args.out.join("trajtrack-sim.json");
    let text = serde_json::to_string_pretty(&manifest)?;
    std::fs::write(&path, text).map_err(|e| format!("writing {}: {e}", path.display()))?;
    Ok(())
}

/// Histogram bin edges of first-frame point counts.
const EDGES: [u32; 9] = [1, 5, 10, 15, 20, 50, 100, 200, 500];

/// Reads the validation split back and logs first-frame point-count histograms.
fn report_val(out: &Path, format: OutputFormat, n_train: usize, n_val: usize) -> CliResult {
    let classes = [
        Category::Car,
        Category::Pedestrian,
        Category::Truck,
        Category::Bus,
        Category::Trailer,
    ];
    for category in classes {
        let counts: Vec<u32> = match format {
            OutputFormat::Nuscenes => {
                let ds = nuscenes::NuScenes::open(out, "v1.0-trainval")?;
                let min_points = nuscenes::trajtrack_min_points("val");
                ds.tracklets("val", category, min_points, None)?
                    .iter()
                    .map(|t| t.frames[0].meta.num_lidar_pts.unwrap_or(0).max(0) as u32)
                    .collect()
            }
            OutputFormat::Kitti => {
                if category.kitti_type().is_none() {
                    continue;
                }
                let ds = kitti::KittiTracking::new(out.join("training"));
                let mut counts = Vec::new();
                for i in n_train..n_train + n_val {
                    for t in ds.sequence_tracklets(kitti_sequence(i, n_train), &[category], None)? {
                        let first = &t.frames[0];
                        counts.push(count_points_in_box(&first.gt, first.cloud()?, 1.0) as u32);
                    }
                }
                counts
            }
        };
        if counts.is_empty() {
            continue;
        }
        let below = counts.iter().filter(|&&c| c < 15).count();
        let mut bins = String::new();
        for (k, lo) in EDGES.iter().enumerate() {
            let hi = EDGES.get(k + 1).copied().unwrap_or(u32::MAX);
            let n = counts.iter().filter(|&&c| c >= *lo && c < hi).count();
            let hi = if hi == u32::MAX {
                "inf".to_string()
            } else {
                hi.to_string()
            };
            bins += &format!(" [{lo},{hi}):{n}");
        }
        let zero = counts.iter().filter(|&&c| c == 0).count();
        log::info!(
            "val {category}: {} tracklets, {:.0}% start with < 15 points;{bins}{}",
            counts.len(),
            100.0 * below as f64 / counts.len() as f64,
            if zero > 0 {
                format!(" (0 points: {zero})")
            } else {
                String::new()
            }
        );
    }
    Ok(())
}

/// Total size of the files under `dir`, bytes (0 for what cannot be read).
fn dir_size(dir: &Path) -> u64 {
    std::fs::read_dir(dir).map_or(0, |entries| {
        entries
            .flatten()
            .map(|e| match e.metadata() {
                Ok(m) if m.is_dir() => dir_size(&e.path()),
                Ok(m) => m.len(),
                Err(_) => 0,
            })
            .sum()
    })
}
