//! Runs one tracker over tracklets, category by category, for `eval` and
//! `demo`: picks each category's weights, builds the tracker for the batch,
//! and collects the per-frame records.

use indicatif::ProgressBar;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use trajtrack::data::{DatasetFormat, Tracklet};
use trajtrack::eval::ope::{EvalTracker, TrackletRecord, run_ope};
use trajtrack::eval::oracle::OracleTracker;
use trajtrack::gpu::Gpu;
use trajtrack::model::trajtrack::TrajTrackModel;
use trajtrack::tracker::kalman::{KalmanConfig, KalmanTracker};
use trajtrack::tracker::refine::{BlendSettings, GlobalRule, Refinement};
use trajtrack::tracker::search::SearchCentre;
use trajtrack::tracker::trajtrack::{TrajTrackBatch, TrajTrackConfig};
use trajtrack::tracker::zero::ZeroTracker;

/// The trackers `eval` and `demo` run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Method {
    /// TrajTrack with the paper's rule: IoU(b_local, b_global) ≥ λ keeps b_local.
    Paper,
    /// Stage 1 alone (the baseline of the paper's tables).
    None,
    /// The released code's selection with the current ground truth: "oracle (uses ground truth)".
    Oracle,
    /// Constant-velocity Kalman filter on the ICP shift of the points in the box, with a still/moving switch.
    Kalman,
    /// TrajTrack with the inverse-variance blend of b_local and b_global (no ground truth).
    Blend,
    /// Zero motion: the first-frame box held for every frame.
    Zero,
}

impl Method {
    /// Whether the method runs the network (the baselines `kalman` and
    /// `zero` need neither weights nor a GPU).
    pub fn needs_weights(&self) -> bool {
        !matches!(self, Method::Kalman | Method::Zero)
    }

    /// The name on the command line (`paper`, `none`, …).
    pub fn name(&self) -> String {
        format!("{self:?}").to_lowercase()
    }
}

/// Settings shared by every category's tracker.
#[derive(Clone, Copy, Debug)]
pub struct RunSettings {
    /// The tracker.
    pub method: Method,
    /// λ of the paper's rule.
    pub lambda: f64,
    /// How b_global is formed.
    pub global_rule: GlobalRule,
    /// The blend's settings (`Method::Blend`).
    pub blend: BlendSettings,
    /// The output's deadband, m ([`TrajTrackConfig::deadband`]).
    pub deadband: f64,
    /// Where Stage 1 crops the current frame ([`TrajTrackConfig::search`]).
    pub search: SearchCentre,
    /// Tracklets in flight at once.
    pub batch: usize,
    /// The dataset's layout (picks the shipped weights).
    pub format: DatasetFormat,
}

/// What a run produced.
pub struct RunOutput {
    /// Per tracklet, per frame.
    pub records: Vec<TrackletRecord>,
    /// The tracker's label.
    pub label: String,
    /// Hashes of the weights used, by category.
    pub weights: BTreeMap<String, String>,
    /// Wall time of the tracking, seconds (loading excluded).
    pub seconds: f64,
    /// The tracklets, clouds released (they reload on demand, e.g. for plots).
    pub tracklets: Vec<Tracklet>,
}

impl RunOutput {
    /// The cloud of frame `frame` of the tracklet of `record`, reloaded.
    pub fn cloud(
        &self,
        record: &TrackletRecord,
        frame: usize,
    ) -> Option<trajtrack::geometry::PointCloud> {
        let t = self
            .tracklets
            .iter()
            .find(|t| t.id == record.id && t.category.name() == record.category)?;
        let cloud = t.frames.get(frame)?.cloud().ok()?.clone();
        Some(cloud)
    }
}

/// The weight file for `category` among `files` (matched on the Stage 1
/// preset name, e.g. `lite-car` for Car); a single file serves every
/// category; with none, the shipped weights for `format`
/// ([`shipped_weights`]).
pub fn weights_for(
    category: &str,
    files: &[PathBuf],
    format: DatasetFormat,
) -> Result<PathBuf, String> {
    let c = category.to_ascii_lowercase();
    if let [only] = files {
        return Ok(only.clone());
    }
    for f in files {
        let stem = f
            .file_stem()
            .map(|s| s.to_string_lossy().to_ascii_lowercase());
        if stem.is_some_and(|s| s.ends_with(&format!("-{c}")) || s == c) {
            return Ok(f.clone());
        }
    }
    if !files.is_empty() {
        return Err(format!(
            "no weights for category {category}: no --weights file is named *-{c}.safetensors (or pass one file for all categories)"
        ));
    }
    shipped_weights(&c, format).ok_or_else(|| {
        format!(
            "no weights for category {category}: nothing shipped as assets/lite-{c}.safetensors; pass --weights FILE"
        )
    })
}

/// `assets/lite-kitti-<category>.safetensors` for KITTI when shipped, else
/// `assets/lite-<category>.safetensors` when shipped.
fn shipped_weights(category: &str, format: DatasetFormat) -> Option<PathBuf> {
    let assets = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets");
    let kitti = (format == DatasetFormat::Kitti).then(|| format!("lite-kitti-{category}"));
    kitti
        .into_iter()
        .chain([format!("lite-{category}")])
        .map(|stem| assets.join(format!("{stem}.safetensors")))
        .find(|p| p.is_file())
}

/// Runs `tracker` over `tracklets`, appending their records and advancing
/// the bar, which shows the message while they run; returns the tracker's
/// label.
fn drive<T: EvalTracker>(
    tracker: &mut T,
    tracklets: &mut [Tracklet],
    batch: usize,
    (bar, message): (&ProgressBar, &str),
    records: &mut Vec<TrackletRecord>,
) -> Result<String, Box<dyn std::error::Error>> {
    bar.set_message(message.to_string());
    let start = bar.position();
    run_ope(
        tracker,
        tracklets,
        batch,
        |r| records.push(r),
        |n| bar.set_position(start + n),
    )?;
    Ok(tracker.label())
}

/// Runs `settings.method` over `tracklets`, one tracker per category.
pub fn run_tracker(
    gpu: Option<&Gpu>,
    tracklets: Vec<Tracklet>,
    settings: &RunSettings,
    weight_files: &[PathBuf],
    bar: &ProgressBar,
) -> Result<RunOutput, Box<dyn std::error::Error>> {
    let mut by_category: BTreeMap<String, Vec<Tracklet>> = BTreeMap::new();
    for t in tracklets {
        by_category
            .entry(t.category.name().to_string())
            .or_default()
            .push(t);
    }
    let mut out = RunOutput {
        records: Vec::new(),
        label: String::new(),
        weights: BTreeMap::new(),
        seconds: 0.0,
        tracklets: Vec::new(),
    };
    for (category, mut group) in by_category {
        let batch = settings.batch.max(1).min(group.len().max(1));
        if !settings.method.needs_weights() {
            let t = std::time::Instant::now();
            let records = &mut out.records;
            out.label = if settings.method == Method::Zero {
                let mut tracker = ZeroTracker::default();
                drive(&mut tracker, &mut group, batch, (bar, &category), records)?
            } else {
                let mut tracker = KalmanTracker::new(KalmanConfig::default());
                drive(&mut tracker, &mut group, batch, (bar, &category), records)?
            };
            out.seconds += t.elapsed().as_secs_f64();
            out.tracklets.extend(group);
            continue;
        }
        let gpu = gpu.ok_or("this method needs a GPU adapter")?;
        let path = weights_for(&category, weight_files, settings.format)?;
        bar.set_message(format!("{category}: loading weights, building the tracker"));
        let model = TrajTrackModel::load(&path)?;
        out.weights
            .insert(category.clone(), model.weights_hash.clone());
        let config = TrajTrackConfig {
            refinement: match settings.method {
                Method::None => Refinement::None,
                Method::Blend => Refinement::Blend(settings.blend),
                _ => Refinement::Paper {
                    lambda: settings.lambda,
                },
            },
            global_rule: settings.global_rule,
            capacity: batch,
            deadband: settings.deadband,
            search: settings.search,
            ..TrajTrackConfig::default()
        };
        let t = std::time::Instant::now();
        let records = &mut out.records;
        let progress = (bar, category.as_str());
        out.label = if settings.method == Method::Oracle {
            let mut tracker = OracleTracker::new(gpu, &model, config)?;
            drive(&mut tracker, &mut group, batch, progress, records)?
        } else {
            let mut tracker = TrajTrackBatch::new(gpu, &model, config)?;
            drive(&mut tracker, &mut group, batch, progress, records)?
        };
        out.seconds += t.elapsed().as_secs_f64();
        out.tracklets.extend(group);
    }
    out.records
        .sort_by(|a, b| (&a.category, &a.id).cmp(&(&b.category, &b.id)));
    Ok(out)
}
