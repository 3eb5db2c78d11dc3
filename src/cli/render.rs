//! `trajtrack render`: a bird's-eye-view PNG of one frame or a whole tracklet of any
//! dataset the readers open (KITTI tracking or nuScenes).
//!
//! A frame view shows that frame's full cloud, the tracked box (thick), the boxes of every
//! other tracklet in the same frame, and the tracklet's trajectory. A tracklet view shows
//! every frame's box and the trajectory over the points near each box (within `--near` m).

use super::CliResult;
use super::dataset_args::DatasetArgs;
use glam::DVec2;
use std::path::PathBuf;
use trajtrack::data::{Category, CloudSource};
use trajtrack::render::{
    BevBox, BevContent, BevTrack, BevView, category_colour, render_bev, save_png,
};

/// Arguments of `trajtrack render`.
#[derive(clap::Args)]
pub struct Args {
    /// Dataset folder: nuScenes dataroot, KITTI `training/` or the folder holding it.
    #[arg(long, visible_alias = "root")]
    data: PathBuf,
    #[command(flatten)]
    dataset: DatasetArgs,
    /// Category of the tracklet (car, pedestrian, truck, …).
    #[arg(long, default_value = "car")]
    category: String,
    /// Index of the tracklet within the split's tracklets of that category.
    #[arg(long, default_value_t = 0)]
    tracklet: usize,
    /// Frame of the tracklet to draw; without it the whole tracklet is drawn.
    #[arg(long)]
    frame: Option<usize>,
    /// Half side of the square window, metres.
    #[arg(long, default_value_t = 40.0)]
    half_extent: f64,
    /// Image side, pixels.
    #[arg(long, default_value_t = 1000)]
    pixels: u32,
    /// Tracklet view: points within this many metres of a box are drawn.
    #[arg(long, default_value_t = 5.0)]
    near: f64,
    /// Output PNG.
    #[arg(long)]
    out: PathBuf,
}

/// The categories whose boxes are drawn around the tracked object.
const CONTEXT: [Category; 7] = [
    Category::Car,
    Category::Pedestrian,
    Category::Truck,
    Category::Trailer,
    Category::Bus,
    Category::Bicycle,
    Category::Cyclist,
];

/// The file a frame's cloud comes from (identifies the sweep across tracklets).
fn source_path(source: &CloudSource) -> Option<&std::path::Path> {
    match source {
        CloudSource::KittiBin(p) => Some(p),
        CloudSource::NuscenesBin { path, .. } => Some(path),
        CloudSource::Memory(_) => None,
    }
}

/// Runs `trajtrack render`.
pub fn run(args: Args) -> CliResult {
    let category = Category::parse(&args.category)?;
    let (dataset, split) = args.dataset.open(&args.data)?;
    let tracklets = dataset.tracklets(&split, &[category], 0)?;
    let track = tracklets.get(args.tracklet).ok_or_else(|| {
        format!(
            "tracklet {} not found: split {split} has {} {category} tracklets",
            args.tracklet,
            tracklets.len()
        )
    })?;
    let rgb = category_colour(category.name());
    let trajectory = BevTrack {
        centers: track
            .frames
            .iter()
            .map(|f| f.gt.center.truncate())
            .collect(),
        rgb,
    };
    let mut content = BevContent {
        tracks: vec![trajectory],
        ..BevContent::default()
    };
    let center = match args.frame {
        Some(k) => {
            let frame = track.frames.get(k).ok_or_else(|| {
                format!(
                    "frame {k} not found: the tracklet has {} frames",
                    track.frames.len()
                )
            })?;
            let cloud = frame.cloud()?;
            content.points = (0..cloud.len()).map(|i| cloud.xyz(i)).collect();
            let here = source_path(frame.source());
            for other in dataset.tracklets(&split, &CONTEXT, 0)? {
                for f in other
                    .frames
                    .iter()
                    .filter(|f| here.is_some() && source_path(f.source()) == here)
                {
                    content.boxes.push(BevBox {
                        bbox: f.gt,
                        rgb: category_colour(other.category.name()),
                        highlight: false,
                    });
                }
            }
            content.boxes.push(BevBox {
                bbox: frame.gt,
                rgb,
                highlight: true,
            });
            frame.gt.center.truncate()
        }
        None => {
            for frame in &track.frames {
                let cloud = frame.cloud()?;
                let near =
                    trajtrack::geometry::crop_pc_axis_aligned(cloud, &frame.gt, args.near, 1.0);
                content.points.extend((0..near.len()).map(|i| near.xyz(i)));
                content.boxes.push(BevBox {
                    bbox: frame.gt,
                    rgb,
                    highlight: false,
                });
            }
            let c = &content.tracks[0].centers;
            let (lo, hi) = c
                .iter()
                .fold((DVec2::INFINITY, DVec2::NEG_INFINITY), |(lo, hi), p| {
                    (lo.min(*p), hi.max(*p))
                });
            0.5 * (lo + hi)
        }
    };
    let view = BevView {
        center,
        half_extent: args.half_extent,
        pixels: args.pixels,
    };
    let pixmap = render_bev(&content, &view)?;
    save_png(&pixmap, &args.out)?;
    log::info!(
        "wrote {} ({} points, {} boxes)",
        args.out.display(),
        content.points.len(),
        content.boxes.len()
    );
    Ok(())
}
