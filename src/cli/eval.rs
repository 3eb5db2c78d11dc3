//! `trajtrack eval`: one-pass evaluation of a tracker on a KITTI-tracking or
//! nuScenes dataset, and `trajtrack eval merge` of shard results.
//!
//! Trackers: TrajTrack with the paper's refinement (`paper`, the default),
//! Stage 1 alone (`none`), the released code's ground-truth selection
//! (`oracle`, labelled "oracle (uses ground truth)" everywhere), and the
//! baselines `kalman` (classical filter) and `zero` (the first box held).

use super::dataset_args::DatasetArgs;
use super::progress;
use super::runner::{Method, RunSettings, run_tracker, weights_for};
use super::{CliResult, option_parser};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use trajtrack::data::nuscenes::trajtrack_min_points;
use trajtrack::data::{Category, DatasetFormat, Tracklet, total_frames};
use trajtrack::eval::ope::{TrackletRecord, summarize};
use trajtrack::eval::plots::write_eval_plots;
use trajtrack::eval::travel::static_share;
use trajtrack::eval::{CategoryScore, frame_weighted_mean};
use trajtrack::gpu::Gpu;
use trajtrack::tracker::refine::{BlendSettings, GlobalRule};
use trajtrack::tracker::search::SearchCentre;

/// Worst tracklets drawn by `--plot`.
const WORST: usize = 5;

/// A finite, non-negative length in metres.
fn metres(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v >= 0.0 => Ok(v),
        _ => Err(format!("`{s}`: need a finite number of metres, at least 0")),
    }
}

/// Arguments of `trajtrack eval`.
#[derive(clap::Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct Args {
    #[command(subcommand)]
    merge: Option<Merge>,
    /// Dataset folder: nuScenes dataroot, KITTI `training/` or the folder
    /// holding it (required unless merging).
    #[arg(long)]
    data: Option<PathBuf>,
    #[command(flatten)]
    dataset: DatasetArgs,
    /// Category name, or `all` for the dataset's evaluation categories (those
    /// without weights are skipped and listed).
    #[arg(long, default_value = "all")]
    category: String,
    /// Tracker to evaluate.
    #[arg(long, value_enum, default_value_t = Method::Paper)]
    refine: Method,
    /// Weight file(s): one for every category, or several named
    /// `*-<category>.safetensors` (default: the shipped `assets/lite-<category>.safetensors`).
    #[arg(long)]
    weights: Vec<PathBuf>,
    /// λ of the paper's rule.
    #[arg(long, default_value_t = 0.5)]
    lambda: f64,
    /// How b_global is formed from the IMM's samples.
    #[arg(long, value_parser = option_parser::<GlobalRule>(), default_value = "prior-mean")]
    global_rule: GlobalRule,
    /// `--refine blend` settings: σ scale, points at which b_local's variance
    /// doubles, b_global's floor (m), spread scale (default: the shipped tuning).
    #[arg(long)]
    blend: Option<BlendSettings>,
    /// With `paper`, `none` or `blend`: the output's deadband, m (an output
    /// within this of the last box in the ground plane keeps the last box;
    /// 0: off, as in the paper).
    #[arg(long, default_value_t = 0.0, value_parser = metres, allow_negative_numbers = true)]
    deadband: f64,
    /// With `paper`, `none` or `blend`: where Stage 1 crops the current
    /// frame: around the last box (`last`, the paper), or the last box moved
    /// ahead by G times its own last step (`velocity:G`, G in [0, 1];
    /// `velocity` is G = 1, constant velocity).
    #[arg(long, default_value = "last")]
    search: SearchCentre,
    /// Writes success/precision curves and bird's-eye views of the worst tracklets here.
    #[arg(long)]
    plot: Option<PathBuf>,
    /// Tracklets in flight at once (the tracker's batch).
    #[arg(long, default_value_t = 64)]
    batch: usize,
    /// Evaluate only shard i of n (`i/n`, 0-based), a deterministic split of the tracklets.
    #[arg(long)]
    shard: Option<String>,
    /// Results file (JSON).
    #[arg(long, default_value = "results.json")]
    out: PathBuf,
    /// No progress bar on stderr.
    #[arg(long)]
    quiet: bool,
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
    /// Tracklets evaluated.
    #[serde(default)]
    pub tracklets: usize,
    /// Share of them that are static
    /// ([`trajtrack::eval::travel::is_static`]), 0–1.
    #[serde(default)]
    pub static_share: f64,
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
    /// The compute adapter used ("cpu" for the Kalman and zero-motion baselines).
    pub adapter: String,
    /// Hash of each category's weight file, when a network was evaluated.
    pub weights_hash: BTreeMap<String, String>,
    /// Tracker label.
    pub tracker: String,
    /// Categories of `--category all` left out, with the reason (no weights).
    #[serde(default)]
    pub skipped: BTreeMap<String, String>,
    /// Shard "i/n", if this is one.
    pub shard: Option<String>,
    /// Per tracklet, per frame.
    pub tracklets: Vec<TrackletRecord>,
    /// Per-category Success/Precision and the frame-weighted mean.
    pub summary: Vec<SummaryRow>,
}

/// Per-category rows and the frame-weighted mean (over every tracklet),
/// from per-frame records.
pub fn summary(records: &[TrackletRecord]) -> Vec<SummaryRow> {
    let scores: Vec<CategoryScore> = summarize(records)
        .iter()
        .map(|(name, acc)| CategoryScore::of(name, acc))
        .collect();
    let counts: Vec<(usize, f64)> = scores
        .iter()
        .map(|s| static_share(records.iter().filter(|r| r.category == s.name)))
        .chain(std::iter::once(static_share(records)))
        .collect();
    let mean = frame_weighted_mean(&scores);
    scores
        .into_iter()
        .chain(mean)
        .zip(counts)
        .map(|(s, (tracklets, static_share))| SummaryRow {
            category: s.name,
            frames: s.frames,
            tracklets,
            static_share,
            success: s.success,
            precision: s.precision,
        })
        .collect()
}

/// Prints runs like the paper's table: one row per tracker, one column per
/// category (and the frame-weighted mean) with Success / Precision; the
/// header gives the first run's frame and tracklet counts and its share of
/// static tracklets.
pub fn print_table(runs: &[(&str, &[SummaryRow])]) {
    let Some((_, first)) = runs.first() else {
        return;
    };
    let cell = |text: String| format!("{text:>22}");
    let head: String = first.iter().map(|r| cell(r.category.clone())).collect();
    let frames: String = first
        .iter()
        .map(|r| cell(format!("{} frames", r.frames)))
        .collect();
    let tracklets: String = first
        .iter()
        .map(|r| {
            let share = 100.0 * r.static_share;
            cell(format!("{} trk, {share:.0}% static", r.tracklets))
        })
        .collect();
    println!("{:<42}{head}", "Success / Precision");
    println!("{:<42}{frames}", "");
    println!("{:<42}{tracklets}", "");
    for (tracker, rows) in runs {
        let scores: String = rows
            .iter()
            .map(|r| cell(format!("{:.1} / {:.1}", r.success, r.precision)))
            .collect();
        println!("{tracker:<42}{scores}");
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

/// Categories left out, by name, with the reason.
type Skipped = BTreeMap<String, String>;

/// What `eval` evaluates: the tracklets, the dataset's layout, and the
/// categories of `--category all` left out.
struct Loaded {
    tracklets: Vec<Tracklet>,
    format: DatasetFormat,
    skipped: Skipped,
}

fn load(args: &Args, root: &Path) -> Result<Loaded, Box<dyn std::error::Error>> {
    let (dataset, split) = args.dataset.open(root)?;
    let format = dataset.format();
    let (categories, skipped) = categories(args, format)?;
    // No GT-centred pre-crop at test time: it would leak ground truth.
    let tracklets = dataset.tracklets(&split, &categories, trajtrack_min_points(&split))?;
    println!(
        "{} ({}), split {split}: {} tracklets",
        dataset.folder().display(),
        format.name(),
        tracklets.len()
    );
    Ok(Loaded {
        tracklets,
        format,
        skipped,
    })
}

/// `--category`'s categories. For `all`: those of the format's tables
/// that have weights (every one, for the baselines), and the others with
/// the reason; an error when none has weights.
fn categories(
    args: &Args,
    format: DatasetFormat,
) -> Result<(Vec<Category>, Skipped), Box<dyn std::error::Error>> {
    if !args.category.eq_ignore_ascii_case("all") {
        return Ok((vec![Category::parse(&args.category)?], Skipped::new()));
    }
    let mut kept = Vec::new();
    let mut skipped = Skipped::new();
    for &c in format.eval_categories() {
        match weights_for(c.name(), &args.weights, format) {
            Err(reason) if args.refine.needs_weights() => {
                skipped.insert(c.name().to_string(), reason);
            }
            _ => kept.push(c),
        }
    }
    if kept.is_empty() {
        let reasons: Vec<&str> = skipped.values().map(String::as_str).collect();
        return Err(format!("no category has weights: {}", reasons.join("; ")).into());
    }
    Ok((kept, skipped))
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
    print_table(&[(&m.tracker, &m.summary)]);
    write(out, &m)
}

/// Runs `trajtrack eval`.
pub fn run(args: Args) -> CliResult {
    if let Some(Merge::Merge { inputs, out }) = &args.merge {
        return merge(inputs, out);
    }
    let root = args.data.clone().ok_or("--data is required")?;
    let Loaded {
        mut tracklets,
        format,
        skipped,
    } = load(&args, &root)?;
    for reason in skipped.values() {
        println!("skipped: {reason}");
    }
    if let Some(s) = &args.shard {
        let (i, n) = parse_shard(s)?;
        tracklets = tracklets
            .into_iter()
            .enumerate()
            .filter(|(k, _)| k % n == i)
            .map(|(_, t)| t)
            .collect();
    }
    let gpu = if args.refine.needs_weights() {
        Some(Gpu::from_env()?)
    } else {
        None
    };
    let bar = progress::bar(
        &args.refine.name(),
        total_frames(&tracklets) as u64,
        "frames",
        args.quiet,
    )?;
    let settings = RunSettings {
        method: args.refine,
        lambda: args.lambda,
        global_rule: args.global_rule,
        blend: args.blend.unwrap_or_default(),
        deadband: args.deadband,
        search: args.search,
        batch: args.batch,
        format,
    };
    let run = run_tracker(gpu.as_ref(), tracklets, &settings, &args.weights, &bar)?;
    bar.finish_and_clear();
    let frames: usize = run.records.iter().map(|r| r.frames.len()).sum();
    if let Some(dir) = &args.plot {
        let written =
            write_eval_plots(dir, &run.label, &run.records, |r, f| run.cloud(r, f), WORST)?;
        println!("wrote {} PNGs to {}", written.len(), dir.display());
    }
    let results = Results {
        command: vec![std::env::args().collect::<Vec<_>>().join(" ")],
        adapter: gpu.as_ref().map_or("cpu".to_string(), Gpu::describe),
        weights_hash: run.weights,
        tracker: run.label,
        skipped,
        shard: args.shard.clone(),
        summary: summary(&run.records),
        tracklets: run.records,
    };
    print_table(&[(&results.tracker, &results.summary)]);
    println!(
        "{} tracklets, {frames} frames in {:.2} s ({:.1} frames/s, batch {}) on {}",
        results.tracklets.len(),
        run.seconds,
        frames as f64 / run.seconds.max(1e-9),
        args.batch,
        results.adapter,
    );
    write(&args.out, &results)
}
