//! `trajtrack eval`: one-pass evaluation of a tracker on a KITTI-tracking or
//! nuScenes dataset, and `trajtrack eval merge` of shard results.
//!
//! Available trackers: `kalman` (the classical baseline). The network
//! refinement modes (`paper`, `none`, `oracle`) arrive with the TrajTrack
//! tracker.

use super::CliResult;
use indicatif::{ProgressBar, ProgressStyle};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use trajtrack::data::kitti::KittiTracking;
use trajtrack::data::nuscenes::{NuScenes, trajtrack_min_points};
use trajtrack::data::{Category, Tracklet, total_frames};
use trajtrack::eval::ope::{TrackletRecord, run_ope, summarize};
use trajtrack::eval::{CategoryScore, frame_weighted_mean};
use trajtrack::tracker::BatchTracker;
use trajtrack::tracker::kalman::{KalmanConfig, KalmanTracker};

/// Dataset layouts `eval` reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    /// Detect from the directory layout.
    Auto,
    /// KITTI tracking (`label_02/`, `calib/`, `velodyne/`).
    Kitti,
    /// nuScenes v1.0 (`<version>/*.json`, `samples/LIDAR_TOP/`).
    Nuscenes,
}

/// Trackers `eval` can run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Refine {
    /// Constant-velocity Kalman filter on the centroid of the points in the predicted box.
    Kalman,
}

/// Arguments of `trajtrack eval`.
#[derive(clap::Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct Args {
    #[command(subcommand)]
    merge: Option<Merge>,
    /// Dataset root (required unless merging).
    #[arg(long)]
    data: Option<PathBuf>,
    /// Dataset layout.
    #[arg(long, value_enum, default_value_t = Format::Auto)]
    format: Format,
    /// nuScenes version directory.
    #[arg(long, default_value = "v1.0-trainval")]
    version: String,
    /// Split: nuScenes `val`/`train_track`/..., KITTI `test`/`valid`/`train`.
    #[arg(long, default_value = "val")]
    split: String,
    /// Category name, or `all` for the dataset's evaluation categories.
    #[arg(long, default_value = "all")]
    category: String,
    /// Tracker to evaluate.
    #[arg(long, value_enum, default_value_t = Refine::Kalman)]
    refine: Refine,
    /// Tracklets in flight at once (the tracker's batch).
    #[arg(long, default_value_t = 64)]
    batch: usize,
    /// Evaluate only shard i of n (`i/n`, 0-based), a deterministic split of the tracklets.
    #[arg(long)]
    shard: Option<String>,
    /// Results file (JSON).
    #[arg(long, default_value = "results.json")]
    out: PathBuf,
}

#[derive(clap::Subcommand)]
enum Merge {
    /// Combines shard results into one report with identical numbers.
    Merge {
        /// Shard results files.
        #[arg(required = true)]
        inputs: Vec<PathBuf>,
        /// Merged results file.
        #[arg(long, default_value = "results.json")]
        out: PathBuf,
    },
}

/// One category's line of the summary.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SummaryRow {
    /// Category name, or "Mean".
    pub category: String,
    /// Frames evaluated.
    pub frames: u64,
    /// Success, percent.
    pub success: f64,
    /// Precision, percent.
    pub precision: f64,
}

/// The results file.
#[derive(Debug, Serialize, Deserialize)]
pub struct Results {
    /// The command line that produced it (each shard's, once merged).
    pub command: Vec<String>,
    /// The compute adapter used ("cpu" for the Kalman baseline).
    pub adapter: String,
    /// Hash of the weights file, when a network was evaluated.
    pub weights_hash: Option<String>,
    /// Tracker label.
    pub tracker: String,
    /// Shard "i/n", if this is one.
    pub shard: Option<String>,
    /// Per tracklet, per frame.
    pub tracklets: Vec<TrackletRecord>,
    /// Per-category Success/Precision and the frame-weighted mean.
    pub summary: Vec<SummaryRow>,
}

fn summary(records: &[TrackletRecord]) -> Vec<SummaryRow> {
    let scores: Vec<CategoryScore> = summarize(records)
        .iter()
        .map(|(name, acc)| CategoryScore::of(name, acc))
        .collect();
    let mean = frame_weighted_mean(&scores);
    scores
        .into_iter()
        .chain(mean)
        .map(|s| SummaryRow {
            category: s.name,
            frames: s.frames,
            success: s.success,
            precision: s.precision,
        })
        .collect()
}

fn print_table(tracker: &str, rows: &[SummaryRow]) {
    println!("{tracker}: Success / Precision (frames)");
    for r in rows {
        println!(
            "  {:<12} {:6.2} / {:6.2}  ({})",
            r.category, r.success, r.precision, r.frames
        );
    }
}

fn parse_shard(s: &str) -> Result<(usize, usize), String> {
    let (i, n) = s
        .split_once('/')
        .ok_or_else(|| format!("--shard `{s}`: expected i/n"))?;
    let (i, n): (usize, usize) = (
        i.parse().map_err(|_| format!("--shard `{s}`: bad i"))?,
        n.parse().map_err(|_| format!("--shard `{s}`: bad n"))?,
    );
    if n == 0 || i >= n {
        return Err(format!("--shard `{s}`: need 0 ≤ i < n"));
    }
    Ok((i, n))
}

fn detect(root: &Path, version: &str) -> Result<Format, String> {
    if root.join(version).join("sample.json").is_file() {
        Ok(Format::Nuscenes)
    } else if root.join("label_02").is_dir() {
        Ok(Format::Kitti)
    } else {
        Err(format!(
            "{}: neither nuScenes ({version}/sample.json) nor KITTI tracking (label_02/); pass --format",
            root.display()
        ))
    }
}

fn load(args: &Args, root: &Path) -> Result<Vec<Tracklet>, Box<dyn std::error::Error>> {
    let format = match args.format {
        Format::Auto => detect(root, &args.version)?,
        f => f,
    };
    let all = args.category.eq_ignore_ascii_case("all");
    // No GT-centred pre-crop at test time: it would leak ground truth.
    Ok(match format {
        Format::Nuscenes => {
            let ds = NuScenes::open(root, &args.version)?;
            let categories = if all {
                Category::NUSCENES_EVAL.to_vec()
            } else {
                vec![Category::parse(&args.category)?]
            };
            let mut out = Vec::new();
            for c in categories {
                out.extend(ds.tracklets(
                    &args.split,
                    c,
                    trajtrack_min_points(&args.split),
                    None,
                )?);
            }
            out
        }
        _ => {
            let categories = if all {
                Category::KITTI_ALL.to_vec()
            } else {
                vec![Category::parse(&args.category)?]
            };
            KittiTracking::new(root).tracklets(&args.split, &categories, None)?
        }
    })
}

fn write(path: &Path, results: &Results) -> CliResult {
    let text = serde_json::to_string(results)?;
    std::fs::write(path, text).map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(())
}

fn merge(inputs: &[PathBuf], out: &Path) -> CliResult {
    let mut merged: Option<Results> = None;
    for path in inputs {
        let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
        let part: Results =
            serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?;
        match &mut merged {
            None => merged = Some(part),
            Some(m) => {
                if m.tracker != part.tracker {
                    return Err(format!(
                        "{}: tracker `{}` differs from `{}`",
                        path.display(),
                        part.tracker,
                        m.tracker
                    )
                    .into());
                }
                m.command.extend(part.command);
                m.tracklets.extend(part.tracklets);
            }
        }
    }
    let mut m = merged.ok_or("no inputs")?;
    m.tracklets
        .sort_by(|a, b| (&a.category, &a.id).cmp(&(&b.category, &b.id)));
    m.shard = None;
    m.summary = summary(&m.tracklets);
    print_table(&m.tracker, &m.summary);
    write(out, &m)
}

/// Runs `trajtrack eval`.
pub fn run(args: Args) -> CliResult {
    if let Some(Merge::Merge { inputs, out }) = &args.merge {
        return merge(inputs, out);
    }
    let root = args.data.clone().ok_or("--data is required")?;
    let mut tracklets = load(&args, &root)?;
    if let Some(s) = &args.shard {
        let (i, n) = parse_shard(s)?;
        tracklets = tracklets
            .into_iter()
            .enumerate()
            .filter(|(k, _)| k % n == i)
            .map(|(_, t)| t)
            .collect();
    }
    let mut tracker = match args.refine {
        Refine::Kalman => KalmanTracker::new(KalmanConfig::default()),
    };
    let bar = ProgressBar::new(total_frames(&tracklets) as u64);
    bar.set_style(ProgressStyle::with_template(
        "{bar:40} {pos}/{len} frames {per_sec} eta {eta}",
    )?);
    let start = std::time::Instant::now();
    let mut records = Vec::with_capacity(tracklets.len());
    run_ope(
        &mut tracker,
        &mut tracklets,
        args.batch,
        |r| records.push(r),
        |n| bar.set_position(n),
    )?;
    bar.finish_and_clear();
    let elapsed = start.elapsed().as_secs_f64();
    let frames: usize = records.iter().map(|r| r.frames.len()).sum();
    records.sort_by(|a, b| (&a.category, &a.id).cmp(&(&b.category, &b.id)));
    let results = Results {
        command: vec![std::env::args().collect::<Vec<_>>().join(" ")],
        adapter: "cpu".to_string(),
        weights_hash: None,
        tracker: tracker.label(),
        shard: args.shard.clone(),
        summary: summary(&records),
        tracklets: records,
    };
    print_table(&results.tracker, &results.summary);
    println!(
        "{} tracklets, {frames} frames in {elapsed:.2} s ({:.0} frames/s)",
        results.tracklets.len(),
        frames as f64 / elapsed.max(1e-9)
    );
    write(&args.out, &results)
}
