//! `trajtrack bench`: headless end-to-end timing of the tracker.
//!
//! Inputs: one simulated nuScenes-preset scene (HDL-32E, `standard`
//! difficulty), generated in memory. Target i follows car i of the scene
//! (the cars seen in every frame, most points first; with more targets than
//! cars, cars repeat). All targets of a frame share that frame's whole
//! sweep in the global frame, as on a robot; each target's crop is cut from
//! it around its own reference box. Frames play forwards then backwards
//! (0 … F−1 … 1 …), so motion stays continuous for any frame count.
//!
//! Random weights give meaningless boxes, which would walk the crops off
//! the cars. So each frame runs exactly the tracker's work (cut, pack,
//! upload, one GPU submit for Stage 1 and the IMM, read-back, box update,
//! refinement, commit), but the box committed as the next reference is the
//! ground truth: the crops stay as full as a working tracker's.
//!
//! Per configuration it also counts what one frame records (dispatches, the
//! indirect ones and wgpu's validation dispatch before each where the device
//! validates them, distinct pipelines, timestamp writes) and times the
//! host's recording and submit. GPU timestamps are off unless `--profile`
//! (or `TRAJTRACK_PROFILE=1`) asks for them: they add a write per dispatch.
//!
//! GFLOP/s counts model work: Stage 1 from
//! [`Stage1Config::macs_reference_scene`] (the reference car scene of docs/stage1.md §9,
//! not the measured active sets), plus the IMM's literal schedule of
//! docs/imm.md §11 scaled to the config ([`ImmConfig::macs`]); the GPU runs
//! exact shortcuts that skip part of that IMM work.

use super::CliResult;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Instant;
use trajtrack::geometry::{Box3, PointCloud};
use trajtrack::gpu::{AdapterRequest, DispatchCounts, Gpu, host_rss_bytes};
use trajtrack::model::imm::ImmConfig;
use trajtrack::model::stage1::Stage1Config;
use trajtrack::sim::{self, AgentKind, Difficulty, SensorPreset, SimConfig};
use trajtrack::tracker::trajtrack::{TrajTrackBatch, TrajTrackConfig, TrajTrackModel};

/// Which model configurations to time.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ConfigArg {
    /// `lite-car` Stage 1 and a small IMM (d 64, ff 128, 4 heads).
    Lite,
    /// `nuscenes-car` Stage 1 and the released IMM.
    Full,
    /// Lite, then full.
    All,
}

/// Where the targets' crops are cut from each shared sweep.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum CutArg {
    /// Where `Tracker::step` cuts on this device: the GPU with the `tiled`
    /// kernels, the host on lavapipe (`TrajTrackBatch::prefers_sweep_cut`).
    Auto,
    /// On the GPU, from the sweep uploaded once (`TrajTrackBatch::propose_sweep`).
    Gpu,
    /// On the host, each target's points uploaded (`TrajTrackBatch::propose`).
    Host,
}

/// Arguments of `trajtrack bench`.
#[derive(clap::Args)]
pub struct Args {
    /// Configurations to time.
    #[arg(long, value_enum, default_value = "all")]
    config: ConfigArg,
    /// Batch sizes (targets per frame), comma-separated (default: 1,8,64 on
    /// a hardware adapter; on a software one lite 1,8 and full 1).
    #[arg(long, value_delimiter = ',')]
    batch: Option<Vec<usize>>,
    /// Timed frames per configuration and batch (default: 200 on a hardware
    /// adapter, 3 on a software one).
    #[arg(long)]
    frames: Option<usize>,
    /// Untimed frames first, excluded: the first dispatch compiles the
    /// shaders (default: 10 on a hardware adapter, 1 on a software one).
    #[arg(long)]
    warmup: Option<usize>,
    /// Print one JSON document instead of the table.
    #[arg(long)]
    json: bool,
    /// Write GPU timestamps around every dispatch and report GPU time per
    /// pass group (off by default: the writes cost time themselves; also
    /// on with TRAJTRACK_PROFILE=1).
    #[arg(long)]
    profile: bool,
    /// A weights file (Stage 1 + IMM) that replaces the lite
    /// configuration's random weights; reports name it after the file.
    #[arg(long)]
    weights: Option<PathBuf>,
    /// Instead of the table: a steady-state run of this many frames (lite
    /// or --weights, the first --batch), sampling host RSS and GPU memory.
    #[arg(long)]
    soak: Option<usize>,
    /// Seed of the random weights and of the simulated scene.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Where the crops are cut from each shared sweep.
    #[arg(long, value_enum, default_value = "auto")]
    cut: CutArg,
}

/// What one configuration runs where the command line does not say.
#[derive(Clone, Debug, PartialEq)]
struct Plan {
    batches: Vec<usize>,
    frames: usize,
    warmup: usize,
}

impl Plan {
    /// Defaults for configuration `name`: on a hardware adapter batches 1,
    /// 8 and 64 with 10 + 200 frames; on a software one (lavapipe, where a
    /// frame takes seconds) what keeps the whole default run near 10
    /// minutes on 2 cores: lite at 1 and 8 targets, full at 1, each 1 + 3
    /// frames. Command-line values win.
    fn new(args: &Args, name: &str, software: bool) -> Self {
        let (batches, frames, warmup) = match (software, name) {
            (false, _) => (vec![1, 8, 64], 200, 10),
            (true, "full") => (vec![1], 3, 1),
            (true, _) => (vec![1, 8], 3, 1),
        };
        Self {
            batches: args.batch.clone().unwrap_or(batches),
            frames: args.frames.unwrap_or(frames),
            warmup: args.warmup.unwrap_or(warmup),
        }
    }
}

/// Key frames in the simulated scene (5 s at 2 Hz).
const SCENE_FRAMES: usize = 10;

/// The frames and tracked cars every configuration runs on.
struct Inputs {
    /// Each frame's whole sweep in the global frame.
    clouds: Vec<PointCloud>,
    /// `cars[j][f]`: car j's ground-truth box in frame f.
    cars: Vec<Vec<Box3>>,
    /// Mean points per sweep.
    mean_points: usize,
}

impl Inputs {
    fn simulate(seed: u64) -> Result<Self, Box<dyn std::error::Error>> {
        let config = SimConfig {
            preset: SensorPreset::Nuscenes,
            difficulty: Difficulty::Standard,
            frames: SCENE_FRAMES,
            seed,
        };
        let scene = sim::generate_scene(&config, 0);
        let clouds: Vec<PointCloud> = (0..scene.frames.len())
            .map(|f| {
                let mut c = scene.frames[f].points.clone();
                c.transform(&scene.sensor_to_global(f));
                c
            })
            .collect();
        let mut first: Vec<(u32, u32)> = scene.frames[0]
            .objects
            .iter()
            .filter(|o| o.kind == AgentKind::Car && o.num_lidar_pts > 0)
            .map(|o| (o.instance, o.num_lidar_pts))
            .collect();
        first.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
        let cars: Vec<Vec<Box3>> = first
            .iter()
            .filter_map(|&(id, _)| {
                scene
                    .frames
                    .iter()
                    .map(|fr| {
                        fr.objects
                            .iter()
                            .find(|o| o.instance == id)
                            .map(|o| o.global_box)
                    })
                    .collect::<Option<Vec<Box3>>>()
            })
            .collect();
        if cars.is_empty() {
            return Err(
                format!("simulated scene (seed {seed}) has no car seen in every frame").into(),
            );
        }
        let mean_points = clouds.iter().map(PointCloud::len).sum::<usize>() / clouds.len();
        Ok(Self {
            clouds,
            cars,
            mean_points,
        })
    }

    /// Scene frame of step `k` (forwards, then backwards, and so on).
    fn frame(&self, k: usize) -> usize {
        let n = self.clouds.len();
        if n < 2 {
            return 0;
        }
        let period = 2 * (n - 1);
        let p = k % period;
        if p < n { p } else { period - p }
    }
}

/// One configuration's model and name.
struct Setup {
    name: String,
    model: TrajTrackModel,
}

/// Measured numbers of one configuration and batch (the JSON schema).
#[derive(Serialize)]
struct ConfigReport {
    name: String,
    stage1: String,
    imm: String,
    weights: String,
    batch: usize,
    frames: usize,
    warmup: usize,
    imm_samples: usize,
    /// Where the crops were cut (`--cut`, `auto` resolved).
    cut: CutArg,
    /// Timed frames whose crops the GPU cut (with `--cut gpu`, the others
    /// fell back to the host: more rows than the program holds).
    frames_cut_on_gpu: usize,
    latency_ms: Latency,
    fps: f64,
    target_fps: f64,
    /// What one frame records.
    dispatches: Dispatches,
    /// Mean host time per frame to record the frame's pass and to submit it.
    host_ms: HostTimes,
    /// Mean GPU time per frame (all timestamped steps); null without timestamps.
    gpu_ms: Option<f64>,
    /// Mean GPU time per frame and pass group; empty without timestamps.
    passes_ms: BTreeMap<String, f64>,
    gflop_per_frame: f64,
    gflops: f64,
    gpu_bytes: u64,
    rss_bytes: u64,
    mean_crop_points: f64,
}

/// [`DispatchCounts`] of the frame program, as reported.
#[derive(Serialize)]
struct Dispatches {
    /// trajtrack's dispatches per frame.
    per_frame: usize,
    /// Of them, indirect ones.
    indirect: usize,
    /// wgpu's validation dispatches per frame (one per indirect dispatch
    /// where the device validates them, else 0).
    wgpu_validation: usize,
    /// Distinct compute pipelines.
    pipelines: usize,
    /// Timestamp writes per frame (0 without `--profile`).
    timestamp_writes: usize,
}

impl From<DispatchCounts> for Dispatches {
    fn from(c: DispatchCounts) -> Self {
        Self {
            per_frame: c.dispatches,
            indirect: c.indirect,
            wgpu_validation: c.wgpu_validation,
            pipelines: c.pipelines,
            timestamp_writes: c.timestamp_writes,
        }
    }
}

#[derive(Serialize)]
struct HostTimes {
    record: f64,
    submit: f64,
}

#[derive(Serialize)]
struct Latency {
    median: f64,
    p99: f64,
    mean: f64,
}

#[derive(Serialize)]
struct Report {
    adapter: String,
    /// Whether timestamps were asked for (`--profile`).
    profile: bool,
    /// Whether the device writes timestamps (asked for and supported).
    timestamps: bool,
    /// Whether wgpu validates indirect dispatches on this device.
    indirect_validation: bool,
    scene: String,
    configs: Vec<ConfigReport>,
}

/// The group a pass of [`trajtrack::tracker::trajtrack::StageTimings`] belongs to.
fn pass_group(pass: &str) -> &'static str {
    match pass {
        "crop" | "voxelize" => "voxelize",
        p if p.starts_with("sparse stage") => "sparse",
        "to_bev" | "conv_out" => "to_bev+conv_out",
        "fuser" => "fuser",
        "head" => "head",
        p if p.starts_with("imm") => "imm",
        _ => "other",
    }
}

/// The q-quantile of sorted `v` (nearest rank).
fn quantile(v: &[f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let i = ((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1;
    v[i]
}

/// A running tracker batch over the bench inputs.
struct Run<'g, 'i> {
    batch: TrajTrackBatch<'g>,
    inputs: &'i Inputs,
    targets: usize,
    step: usize,
    crop_points: u64,
    /// Crops cut on the GPU from the shared sweep (`--cut`, resolved).
    gpu_cut: bool,
    cut_on_gpu: usize,
}

impl<'g, 'i> Run<'g, 'i> {
    fn new(
        gpu: &'g Gpu,
        model: &TrajTrackModel,
        inputs: &'i Inputs,
        targets: usize,
        cut: CutArg,
    ) -> Result<Self, Box<dyn std::error::Error>> {
        let config = TrajTrackConfig {
            capacity: targets,
            ..TrajTrackConfig::default()
        };
        let mut batch = TrajTrackBatch::new(gpu, model, config)?;
        let gpu_cut = match cut {
            CutArg::Auto => batch.prefers_sweep_cut(),
            CutArg::Gpu => true,
            CutArg::Host => false,
        };
        for slot in 0..targets {
            let car = &inputs.cars[slot % inputs.cars.len()];
            batch.start_slot(slot, slot as u64, &car[0], &inputs.clouds[0])?;
        }
        Ok(Self {
            batch,
            inputs,
            targets,
            step: 0,
            crop_points: 0,
            gpu_cut,
            cut_on_gpu: 0,
        })
    }

    /// One tracker frame; returns its end-to-end time in milliseconds.
    fn frame(&mut self) -> Result<f64, Box<dyn std::error::Error>> {
        self.step += 1;
        let f = self.inputs.frame(self.step);
        let cloud = &self.inputs.clouds[f];
        let slots: Vec<usize> = (0..self.targets).collect();
        let start = Instant::now();
        let proposals = if self.gpu_cut {
            self.batch.propose_sweep(&slots, cloud)?
        } else {
            let inputs: Vec<(usize, &PointCloud)> = slots.iter().map(|&s| (s, cloud)).collect();
            self.batch.propose(&inputs)?
        };
        self.cut_on_gpu += usize::from(self.batch.cut_on_gpu());
        let config = *self.batch.config();
        let mut boxes = Vec::with_capacity(self.targets);
        for (slot, p) in proposals.iter().enumerate() {
            let d = p.decide(&config);
            boxes.push(d.pred);
            let truth = self.inputs.cars[slot % self.inputs.cars.len()][f];
            if self.gpu_cut {
                self.batch.commit_sweep(slot, truth, p.crop_points[1])?;
            } else {
                self.batch.commit(slot, truth, cloud, p.crop_points[1])?;
            }
            self.crop_points += u64::from(p.crop_points[1]);
        }
        let ms = start.elapsed().as_secs_f64() * 1e3;
        if boxes.iter().any(|b| !b.center.is_finite()) {
            return Err("the tracker returned a non-finite box".into());
        }
        Ok(ms)
    }
}

/// Random weights of the Stage 1 preset `stage1` and the IMM `imm`.
fn random_model(
    stage1: &str,
    imm: ImmConfig,
    seed: u64,
) -> Result<TrajTrackModel, Box<dyn std::error::Error>> {
    let cfg =
        Stage1Config::preset(stage1).ok_or_else(|| format!("unknown Stage 1 preset `{stage1}`"))?;
    Ok(TrajTrackModel::random(&cfg, imm, seed)?)
}

fn lite_setup(args: &Args) -> Result<Setup, Box<dyn std::error::Error>> {
    // A weights file names the configuration after itself, so no report
    // passes its numbers off as the lite preset's.
    let (name, model) = match &args.weights {
        Some(path) => (
            path.file_stem()
                .map_or_else(|| "weights".into(), |s| s.to_string_lossy().into_owned()),
            TrajTrackModel::load(path)?,
        ),
        None => (
            "lite".into(),
            random_model("lite-car", ImmConfig::lite(), args.seed)?,
        ),
    };
    Ok(Setup { name, model })
}

fn setups(args: &Args) -> Result<Vec<Setup>, Box<dyn std::error::Error>> {
    let mut out = Vec::new();
    if matches!(args.config, ConfigArg::Lite | ConfigArg::All) {
        out.push(lite_setup(args)?);
    }
    if matches!(args.config, ConfigArg::Full | ConfigArg::All) {
        out.push(Setup {
            name: "full".into(),
            model: random_model("nuscenes-car", ImmConfig::released(), args.seed)?,
        });
    }
    Ok(out)
}

fn imm_label(c: &ImmConfig) -> String {
    format!(
        "{:?} d{} ff{} h{} L{}+{}",
        c.variant, c.model_dim, c.ff_dim, c.num_heads, c.encoder_layers, c.decoder_layers
    )
    .to_lowercase()
}

fn measure(
    gpu: &Gpu,
    setup: &Setup,
    inputs: &Inputs,
    targets: usize,
    (frames, warmup): (usize, usize),
    cut: CutArg,
) -> Result<ConfigReport, Box<dyn std::error::Error>> {
    let mut run = Run::new(gpu, &setup.model, inputs, targets, cut)?;
    for _ in 0..warmup {
        run.frame()?;
    }
    run.crop_points = 0;
    run.cut_on_gpu = 0;
    let mut latencies = Vec::with_capacity(frames);
    let mut passes: BTreeMap<String, f64> = BTreeMap::new();
    let mut host = HostTimes {
        record: 0.0,
        submit: 0.0,
    };
    for _ in 0..frames {
        latencies.push(run.frame()?);
        let t = run.batch.timings();
        host.record += t.record_ms / frames as f64;
        host.submit += t.submit_ms / frames as f64;
        for (name, us) in &t.passes {
            *passes.entry(pass_group(name).to_string()).or_default() += us / 1e3 / frames as f64;
        }
    }
    let gpu_ms = (!passes.is_empty()).then(|| passes.values().sum());
    let total_ms: f64 = latencies.iter().sum();
    let mean = total_ms / frames as f64;
    latencies.sort_by(f64::total_cmp);
    let imm_config = setup.model.imm.config();
    let samples = TrajTrackConfig::default()
        .global_rule
        .latent()
        .sample_count(imm_config);
    let per_target =
        setup.model.stage1.config.macs_reference_scene() + imm_config.macs(samples).unwrap_or(0.0);
    let gflop_per_frame = 2.0 * per_target * targets as f64 / 1e9;
    let fps = 1e3 * frames as f64 / total_ms;
    Ok(ConfigReport {
        name: setup.name.clone(),
        stage1: setup.model.stage1.config.name.clone(),
        imm: imm_label(imm_config),
        weights: setup.model.weights_hash.clone(),
        batch: targets,
        frames,
        warmup,
        imm_samples: samples,
        cut: if run.gpu_cut {
            CutArg::Gpu
        } else {
            CutArg::Host
        },
        frames_cut_on_gpu: run.cut_on_gpu,
        latency_ms: Latency {
            median: quantile(&latencies, 0.5),
            p99: quantile(&latencies, 0.99),
            mean,
        },
        fps,
        target_fps: fps * targets as f64,
        dispatches: run.batch.dispatch_counts().into(),
        host_ms: host,
        gpu_ms,
        passes_ms: passes,
        gflop_per_frame,
        gflops: gflop_per_frame * fps,
        gpu_bytes: run.batch.allocated_bytes(),
        rss_bytes: host_rss_bytes().unwrap_or(0),
        mean_crop_points: run.crop_points as f64 / (frames * targets) as f64,
    })
}

fn print_table(report: &Report) {
    println!(
        "adapter: {} (timestamps: {})",
        report.adapter, report.timestamps
    );
    println!("inputs: {}", report.scene);
    for c in &report.configs {
        println!(
            "  {} batch {}: crops cut on the {:?} (the GPU cut {} of {} timed frames)",
            c.name, c.batch, c.cut, c.frames_cut_on_gpu, c.frames
        );
    }
    println!(
        "{:<5} {:>5} {:>6} {:>10} {:>10} {:>9} {:>12} {:>8} {:>8} {:>8}",
        "model",
        "batch",
        "frames",
        "median ms",
        "p99 ms",
        "frames/s",
        "target-fr/s",
        "GFLOP/s",
        "GPU MB",
        "RSS MB"
    );
    for c in &report.configs {
        println!(
            "{:<5} {:>5} {:>6} {:>10.2} {:>10.2} {:>9.2} {:>12.2} {:>8.2} {:>8.1} {:>8.1}",
            c.name,
            c.batch,
            c.frames,
            c.latency_ms.median,
            c.latency_ms.p99,
            c.fps,
            c.target_fps,
            c.gflops,
            c.gpu_bytes as f64 / 1e6,
            c.rss_bytes as f64 / 1e6
        );
    }
    println!(
        "per frame (wgpu validates indirect dispatches: {}):",
        report.indirect_validation
    );
    for c in &report.configs {
        let d = &c.dispatches;
        println!(
            "  {} batch {}: {} dispatches ({} indirect) + {} wgpu validation, {} pipelines, {} timestamp writes; host record {:.2} ms, submit {:.2} ms",
            c.name,
            c.batch,
            d.per_frame,
            d.indirect,
            d.wgpu_validation,
            d.pipelines,
            d.timestamp_writes,
            c.host_ms.record,
            c.host_ms.submit
        );
    }
    println!("GPU time per frame (timestamps), ms:");
    for c in &report.configs {
        let parts: Vec<String> = c
            .passes_ms
            .iter()
            .map(|(k, v)| format!("{k} {v:.2}"))
            .collect();
        let parts = match c.gpu_ms {
            Some(total) => format!("{total:.2} ({})", parts.join(", ")),
            None if report.profile => "no timestamps on this adapter".to_string(),
            None => "off (--profile turns timestamps on)".to_string(),
        };
        println!("  {} batch {}: {parts}", c.name, c.batch);
    }
    if let Some(c) = report.configs.first() {
        println!(
            "GFLOP/s: Stage 1 MACs of the reference car scene + IMM literal-schedule MACs ({} sample(s)), per target; {} ({}) mean crop points {:.0}",
            c.imm_samples, c.name, c.stage1, c.mean_crop_points
        );
    }
}

/// One sample of the soak's memory.
#[derive(Serialize)]
struct SoakSample {
    frame: usize,
    rss_bytes: u64,
    gpu_bytes: u64,
}

#[derive(Serialize)]
struct Span {
    first: u64,
    last: u64,
    max: u64,
}

impl Span {
    fn of(v: impl Iterator<Item = u64> + Clone) -> Self {
        Self {
            first: v.clone().next().unwrap_or(0),
            last: v.clone().last().unwrap_or(0),
            max: v.max().unwrap_or(0),
        }
    }
}

#[derive(Serialize)]
struct SoakReport {
    adapter: String,
    config: String,
    batch: usize,
    frames: usize,
    fps: f64,
    rss_bytes: Span,
    gpu_bytes: Span,
    samples: Vec<SoakSample>,
}

fn soak(args: &Args, gpu: &Gpu, inputs: &Inputs, frames: usize) -> CliResult {
    let setup = lite_setup(args)?;
    let targets = args
        .batch
        .as_ref()
        .and_then(|b| b.first().copied())
        .unwrap_or(1);
    let mut run = Run::new(gpu, &setup.model, inputs, targets, args.cut)?;
    for _ in 0..args.warmup.unwrap_or(1) {
        run.frame()?;
    }
    let every = (frames / 100).max(1);
    let mut samples = Vec::new();
    let start = Instant::now();
    for k in 0..frames {
        if k % every == 0 || k + 1 == frames {
            let s = SoakSample {
                frame: k,
                rss_bytes: host_rss_bytes().unwrap_or(0),
                gpu_bytes: run.batch.allocated_bytes(),
            };
            eprintln!(
                "soak frame {k}/{frames}: RSS {} B, GPU {} B, {:.1} s",
                s.rss_bytes,
                s.gpu_bytes,
                start.elapsed().as_secs_f64()
            );
            samples.push(s);
        }
        run.frame()?;
    }
    let report = SoakReport {
        adapter: gpu.describe(),
        config: setup.name,
        batch: targets,
        frames,
        fps: frames as f64 / start.elapsed().as_secs_f64(),
        rss_bytes: Span::of(samples.iter().map(|s| s.rss_bytes)),
        gpu_bytes: Span::of(samples.iter().map(|s| s.gpu_bytes)),
        samples,
    };
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!("adapter: {}", report.adapter);
        println!(
            "soak: {} batch {}, {} frames at {:.2} frames/s",
            report.config, report.batch, report.frames, report.fps
        );
        for (what, s) in [
            ("host RSS", &report.rss_bytes),
            ("GPU allocated", &report.gpu_bytes),
        ] {
            println!(
                "  {what:<13} first {} B, last {} B, max {} B",
                s.first, s.last, s.max
            );
        }
    }
    Ok(())
}

/// Runs `trajtrack bench`.
pub fn run(args: Args) -> CliResult {
    if args
        .batch
        .as_ref()
        .is_some_and(|b| b.is_empty() || b.contains(&0))
    {
        return Err("--batch needs positive target counts".into());
    }
    if args.frames == Some(0) || args.soak == Some(0) {
        return Err("--frames and --soak must be at least 1".into());
    }
    let request = AdapterRequest::from_env();
    let profile = args.profile || request.profile;
    let gpu = Gpu::new(&request.with_profile(profile))?;
    let inputs = Inputs::simulate(args.seed)?;
    if let Some(frames) = args.soak {
        return soak(&args, &gpu, &inputs, frames);
    }
    let software = gpu.is_software();
    let mut configs = Vec::new();
    for setup in setups(&args)? {
        let plan = Plan::new(&args, &setup.name, software);
        for &targets in &plan.batches {
            log::info!(
                "timing {} batch {targets}: {} + {} frames",
                setup.name,
                plan.warmup,
                plan.frames
            );
            configs.push(measure(
                &gpu,
                &setup,
                &inputs,
                targets,
                (plan.frames, plan.warmup),
                args.cut,
            )?);
        }
    }
    let report = Report {
        adapter: gpu.describe(),
        profile,
        timestamps: gpu.timestamps,
        indirect_validation: gpu.validates_indirect(),
        scene: format!(
            "simulated nuScenes-preset scene (standard, seed {}), {} key frames played back and forth, {} cars seen in every frame, {} points per sweep; all targets share each sweep",
            args.seed,
            inputs.clouds.len(),
            inputs.cars.len(),
            inputs.mean_points
        ),
        configs,
    };
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print_table(&report);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn random_models_build() {
        let m = random_model("lite-car", ImmConfig::lite(), 1).unwrap();
        assert_eq!(m.stage1.config.name, "lite-car");
        assert_eq!(m.weights_hash, "random:lite-car:seed1");
        assert!(random_model("no-such-preset", ImmConfig::lite(), 1).is_err());
    }

    #[test]
    fn quantiles_and_playback() {
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(quantile(&v, 0.5), 50.0);
        assert_eq!(quantile(&v, 0.99), 99.0);
        assert_eq!(quantile(&[3.0], 0.99), 3.0);
        assert!(quantile(&[], 0.5).is_nan());
        let inputs = Inputs {
            clouds: vec![PointCloud::zero_point(); 4],
            cars: Vec::new(),
            mean_points: 1,
        };
        let seq: Vec<usize> = (0..9).map(|k| inputs.frame(k)).collect();
        assert_eq!(seq, [0, 1, 2, 3, 2, 1, 0, 1, 2]);
    }

    #[test]
    fn plans_default_by_adapter_and_yield_to_the_command_line() {
        use clap::Parser;
        #[derive(Parser)]
        struct Cli {
            #[command(flatten)]
            args: Args,
        }
        let parse = |a: &[&str]| Cli::parse_from([&["bench"], a].concat()).args;
        let none = parse(&[]);
        assert_eq!(Plan::new(&none, "full", false).batches, [1, 8, 64]);
        assert_eq!(Plan::new(&none, "full", true).batches, [1]);
        assert_eq!(Plan::new(&none, "lite", true).batches, [1, 8]);
        let given = parse(&["--batch", "2,64", "--frames", "5", "--warmup", "0"]);
        let p = Plan::new(&given, "full", true);
        assert_eq!((p.batches, p.frames, p.warmup), (vec![2, 64], 5, 0));
    }

    #[test]
    fn pass_groups_cover_the_stage_names() {
        assert_eq!(pass_group("crop"), "voxelize");
        assert_eq!(pass_group("sparse stage 3"), "sparse");
        assert_eq!(pass_group("conv_out"), "to_bev+conv_out");
        assert_eq!(pass_group("imm.decoder"), "imm");
        assert_eq!(pass_group("fuser"), "fuser");
    }
}
