//! The demo's pictures: for each category, the longest tracklet that moves
//! (not [`is_static`]) drawn with its two estimates per frame, b_local and
//! b_global, and which of them the tracker chose.

use super::ope::{FrameRecord, TrackletRecord};
use super::plots::{
    GT_COLOUR, PRED_COLOUR, SAMPLE_COLOUR, bev_content, cloud_frames, record_box, render_view,
    sanitise, tracked_mean_iou,
};
use super::travel::{is_static, travel};
use crate::geometry::PointCloud;
use crate::render::{BevBox, BevContent, RenderError, save_png};
use crate::tracker::Chosen;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use tiny_skia::Pixmap;

/// Colour of the b_local boxes (orange).
pub const LOCAL_COLOUR: [u8; 3] = [255, 165, 0];
/// Colour of the b_global boxes (violet).
pub const GLOBAL_COLOUR: [u8; 3] = [170, 110, 255];

/// Per category (sorted by name), the longest of `records` that is not
/// [`is_static`], ties to the smallest id; `None` for a category whose
/// tracklets are all static.
pub fn longest_moving(records: &[TrackletRecord]) -> Vec<(&str, Option<&TrackletRecord>)> {
    let mut best: BTreeMap<&str, Option<&TrackletRecord>> = BTreeMap::new();
    for r in records {
        let slot = best.entry(r.category.as_str()).or_default();
        if is_static(r) {
            continue;
        }
        let better = slot.is_none_or(|b| {
            (r.frames.len(), std::cmp::Reverse(&r.id)) > (b.frames.len(), std::cmp::Reverse(&b.id))
        });
        if better {
            *slot = Some(r);
        }
    }
    best.into_iter().collect()
}

/// The estimate boxes of frame `f`: b_local in [`LOCAL_COLOUR`] and b_global
/// in [`GLOBAL_COLOUR`], where the frame has them, the chosen one thick.
fn estimate_boxes(f: &FrameRecord) -> Vec<BevBox> {
    [
        (&f.local, LOCAL_COLOUR, Chosen::Local),
        (&f.global, GLOBAL_COLOUR, Chosen::Global),
    ]
    .into_iter()
    .filter_map(|(b, rgb, which)| {
        Some(BevBox {
            bbox: record_box(b.as_ref()?)?,
            rgb,
            highlight: f.chosen == which,
        })
    })
    .collect()
}

/// What to draw for `record`: the points of `clouds` (frame index, cloud),
/// every frame's ground-truth box in [`GT_COLOUR`] (thick on the frames whose
/// points are drawn) followed by its b_local and b_global
/// ([`LOCAL_COLOUR`], [`GLOBAL_COLOUR`]; the chosen one thick), the
/// ground-truth track, the output track in [`PRED_COLOUR`] and the IMM
/// samples in [`SAMPLE_COLOUR`]. Non-finite boxes and samples are left out.
pub fn estimates_bev(record: &TrackletRecord, clouds: &[(usize, PointCloud)]) -> BevContent {
    bev_content(record, clouds, |f, _| estimate_boxes(f))
}

/// [`estimates_bev`] rendered in the tracklet's view
/// ([`super::plots::tracklet_view`], which covers the ground truth and the
/// output; an unchosen estimate far from both may fall outside it), with
/// `title`, a colour key and how many frames chose each estimate.
pub fn render_estimates(
    record: &TrackletRecord,
    clouds: &[(usize, PointCloud)],
    title: &str,
) -> Result<Pixmap, RenderError> {
    let key = [
        ("GROUND TRUTH", GT_COLOUR),
        ("B_LOCAL", LOCAL_COLOUR),
        ("B_GLOBAL", GLOBAL_COLOUR),
        ("IMM SAMPLES", SAMPLE_COLOUR),
        ("OUTPUT", PRED_COLOUR),
    ];
    let chose = |which| record.frames.iter().filter(|f| f.chosen == which).count();
    let note = format!(
        "THICK = CHOSEN: LOCAL {}, GLOBAL {}",
        chose(Chosen::Local),
        chose(Chosen::Global)
    );
    let content = estimates_bev(record, clouds);
    render_view(record, &content, clouds, title, &key, &note)
}

/// Writes, for each category of `records`, `tracklet-<category>.png` into
/// `dir` (created if missing): the [`longest_moving`] tracklet drawn by
/// [`render_estimates`] with the points that `load_cloud(record, frame)`
/// returns for its first, middle and last frame (`None` leaves a frame's
/// points out). Returns each category with its file, or `None` where every
/// tracklet of the category is static.
pub fn write_moving_tracklets(
    dir: &Path,
    records: &[TrackletRecord],
    mut load_cloud: impl FnMut(&TrackletRecord, usize) -> Option<PointCloud>,
) -> Result<Vec<(String, Option<PathBuf>)>, RenderError> {
    std::fs::create_dir_all(dir).map_err(|e| RenderError::Png {
        path: dir.display().to_string(),
        message: format!("creating the folder: {e}"),
    })?;
    let mut written = Vec::new();
    for (category, record) in longest_moving(records) {
        let Some(record) = record else {
            written.push((category.to_string(), None));
            continue;
        };
        let name = format!("tracklet-{}.png", sanitise(&category.to_lowercase()));
        let path = dir.join(name);
        let clouds: Vec<(usize, PointCloud)> = cloud_frames(record)
            .into_iter()
            .filter_map(|f| Some((f, load_cloud(record, f)?)))
            .collect();
        let title = format!(
            "{category} {}: MOVES {:.1} M, {} FRAMES, MEAN IOU {:.3}",
            record.id,
            travel(record),
            record.frames.len(),
            tracked_mean_iou(record).unwrap_or(f64::NAN)
        );
        let pixmap = render_estimates(record, &clouds, &title).map_err(|e| RenderError::Png {
            path: path.display().to_string(),
            message: format!("tracklet {}: {e}", record.id),
        })?;
        save_png(&pixmap, &path)?;
        written.push((category.to_string(), Some(path)));
    }
    Ok(written)
}
