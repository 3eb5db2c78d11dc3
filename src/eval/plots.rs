//! Plots of an evaluation run (`trajtrack eval --plot DIR`): the success and precision
//! curves, and a bird's-eye view of each of the worst tracklets with its points, ground
//! truth, predictions and IMM samples.

use super::SuccessPrecision;
use super::ope::{FrameRecord, TrackletRecord, summarize};
use crate::geometry::{Box3, PointCloud};
use crate::render::curves::{CurveSeries, curves_png};
use crate::render::font::draw_text;
use crate::render::{BevBox, BevContent, BevTrack, BevView, RenderError, render_bev, save_png};
use glam::{DVec2, DVec3};
use std::path::{Path, PathBuf};
use tiny_skia::Pixmap;

/// The curves-plot series of one accumulator.
pub fn curve_series(name: &str, acc: &SuccessPrecision) -> CurveSeries {
    let (success, precision) = acc.curve_points();
    CurveSeries {
        name: name.to_string(),
        success: success.to_vec(),
        precision: precision.to_vec(),
        success_score: acc.success(),
        precision_score: acc.precision(),
        frames: acc.frames(),
    }
}

/// Colour of the ground-truth boxes and track (white, off the points' height ramp of
/// blue, green, yellow and red).
pub const GT_COLOUR: [u8; 3] = [250, 250, 250];
/// Colour of the predicted boxes and track (magenta).
pub const PRED_COLOUR: [u8; 3] = [255, 60, 220];
/// Colour of the IMM sample dots (cyan).
pub const SAMPLE_COLOUR: [u8; 3] = [0, 230, 255];
/// Side of a tracklet view, pixels.
pub const VIEW_PIXELS: u32 = 800;
/// Space around the tracklet's boxes in its view, metres.
const VIEW_MARGIN: f64 = 3.0;
/// Smallest half side of a tracklet view, metres.
const MIN_HALF_EXTENT: f64 = 5.0;
/// Text colour on the dark views.
const TEXT_COLOUR: [u8; 3] = [200, 200, 205];
/// Longest tracklet id kept in a file name, characters.
const ID_CHARS: usize = 64;

/// A results-file box [x, y, z, w, l, h, yaw] as a [`Box3`]; `None` when not finite or of
/// negative size.
pub(crate) fn record_box(r: &[f64; 7]) -> Option<Box3> {
    let b = Box3::new(
        DVec3::new(r[0], r[1], r[2]),
        DVec3::new(r[3], r[4], r[5]),
        r[6],
    );
    b.validated().ok()
}

/// Mean IoU over the tracked frames (all but frame 0, which is the given box); a
/// non-finite IoU counts as 0. `None` for a tracklet of fewer than two frames.
pub fn tracked_mean_iou(record: &TrackletRecord) -> Option<f64> {
    let tracked = record.frames.get(1..).filter(|t| !t.is_empty())?;
    let sum: f64 = tracked
        .iter()
        .map(|f| if f.iou.is_finite() { f.iou } else { 0.0 })
        .sum();
    Some(sum / tracked.len() as f64)
}

/// The `n` tracklets of lowest [`tracked_mean_iou`], lowest first, ties by id; tracklets of
/// fewer than two frames are skipped.
pub fn worst_tracklets(records: &[TrackletRecord], n: usize) -> Vec<&TrackletRecord> {
    let mut scored: Vec<(f64, &TrackletRecord)> = records
        .iter()
        .filter_map(|r| Some((tracked_mean_iou(r)?, r)))
        .collect();
    scored.sort_by(|a, b| a.0.total_cmp(&b.0).then_with(|| a.1.id.cmp(&b.1.id)));
    scored.into_iter().take(n).map(|(_, r)| r).collect()
}

/// A square window of [`VIEW_PIXELS`] covering every finite ground-truth and predicted box
/// of `record` with a margin. Without any finite box its half extent is NaN, which
/// [`render_bev`] rejects.
pub fn tracklet_view(record: &TrackletRecord) -> BevView {
    let (mut lo, mut hi) = (DVec2::INFINITY, DVec2::NEG_INFINITY);
    let boxes = record
        .frames
        .iter()
        .flat_map(|f| [record_box(&f.gt), record_box(&f.pred)]);
    for b in boxes.flatten() {
        let radius = 0.5 * b.size.x.hypot(b.size.y);
        lo = lo.min(b.center.truncate() - radius);
        hi = hi.max(b.center.truncate() + radius);
    }
    if !(lo.x <= hi.x && lo.y <= hi.y) {
        return BevView {
            center: DVec2::ZERO,
            half_extent: f64::NAN,
            pixels: VIEW_PIXELS,
        };
    }
    BevView {
        center: 0.5 * lo + 0.5 * hi,
        half_extent: (0.5 * (hi - lo).max_element() + VIEW_MARGIN).max(MIN_HALF_EXTENT),
        pixels: VIEW_PIXELS,
    }
}

/// What to draw for `record`: the points of `clouds` (frame index, cloud), every frame's
/// ground-truth box in [`GT_COLOUR`] (thick on the frames whose points are drawn) followed by
/// the boxes `frame_boxes(frame, points_drawn)` gives for it, the ground-truth and output
/// centre tracks, and each frame's IMM samples as dots in [`SAMPLE_COLOUR`]. Non-finite
/// boxes and samples are left out.
pub(crate) fn bev_content(
    record: &TrackletRecord,
    clouds: &[(usize, PointCloud)],
    mut frame_boxes: impl FnMut(&FrameRecord, bool) -> Vec<BevBox>,
) -> BevContent {
    let points = clouds
        .iter()
        .flat_map(|(_, c)| (0..c.len()).map(|i| c.xyz(i)))
        .collect();
    let mut boxes = Vec::new();
    let (mut gt_track, mut pred_track) = (Vec::new(), Vec::new());
    for f in &record.frames {
        let shown = clouds.iter().any(|(k, _)| *k == f.frame);
        if let Some(bbox) = record_box(&f.gt) {
            boxes.push(BevBox {
                bbox,
                rgb: GT_COLOUR,
                highlight: shown,
            });
            gt_track.push(bbox.center.truncate());
        }
        if let Some(bbox) = record_box(&f.pred) {
            pred_track.push(bbox.center.truncate());
        }
        boxes.extend(frame_boxes(f, shown));
    }
    // Samples first, so the tracks are drawn over them; a one-point track is a dot.
    let mut tracks: Vec<BevTrack> = record
        .frames
        .iter()
        .flat_map(|f| &f.samples)
        .map(|&[x, y]| DVec2::new(x, y))
        .filter(|p| p.is_finite())
        .map(|p| BevTrack {
            centers: vec![p],
            rgb: SAMPLE_COLOUR,
        })
        .collect();
    tracks.push(BevTrack {
        centers: gt_track,
        rgb: GT_COLOUR,
    });
    tracks.push(BevTrack {
        centers: pred_track,
        rgb: PRED_COLOUR,
    });
    BevContent {
        points,
        boxes,
        tracks,
    }
}

/// What to draw for `record`: the points of `clouds` (frame index, cloud; the boxes of
/// those frames are drawn thick), every frame's ground-truth box in [`GT_COLOUR`] and
/// predicted box in [`PRED_COLOUR`], the ground-truth and predicted centre tracks, and each
/// frame's IMM samples as dots in [`SAMPLE_COLOUR`]. Non-finite boxes and samples are left
/// out.
pub fn tracklet_bev(record: &TrackletRecord, clouds: &[(usize, PointCloud)]) -> BevContent {
    bev_content(record, clouds, |f, shown| {
        record_box(&f.pred)
            .map(|bbox| BevBox {
                bbox,
                rgb: PRED_COLOUR,
                highlight: shown,
            })
            .into_iter()
            .collect()
    })
}

/// `content` rendered in [`tracklet_view`] of `record`, with `title`, the colour `key` and
/// a line naming the frames of `clouds` (followed by `note`) written at the top.
pub(crate) fn render_view(
    record: &TrackletRecord,
    content: &BevContent,
    clouds: &[(usize, PointCloud)],
    title: &str,
    key: &[(&str, [u8; 3])],
    note: &str,
) -> Result<Pixmap, RenderError> {
    let mut pixmap = render_bev(content, &tracklet_view(record))?;
    draw_text(&mut pixmap, 10, 10, title, TEXT_COLOUR, 2);
    let mut x = 10;
    for (text, rgb) in key {
        draw_text(&mut pixmap, x, 32, text, *rgb, 2);
        x += 12 * (text.len() as i64 + 2);
    }
    let frames: Vec<String> = clouds.iter().map(|(k, _)| k.to_string()).collect();
    let mut line = if frames.is_empty() {
        String::new()
    } else {
        format!("POINTS OF FRAMES {}", frames.join(", "))
    };
    if !note.is_empty() {
        if !line.is_empty() {
            line.push_str("  ");
        }
        line.push_str(note);
    }
    if !line.is_empty() {
        draw_text(&mut pixmap, 10, 54, &line, TEXT_COLOUR, 2);
    }
    Ok(pixmap)
}

/// [`tracklet_bev`] rendered in [`tracklet_view`], with `title` and a colour key written at
/// the top.
pub fn render_tracklet(
    record: &TrackletRecord,
    clouds: &[(usize, PointCloud)],
    title: &str,
) -> Result<Pixmap, RenderError> {
    let key = [
        ("GROUND TRUTH", GT_COLOUR),
        ("PREDICTION", PRED_COLOUR),
        ("IMM SAMPLES", SAMPLE_COLOUR),
    ];
    let content = tracklet_bev(record, clouds);
    render_view(record, &content, clouds, title, &key, "")
}

/// `id` with every character other than ASCII letters, digits, '-', '_' and '.' replaced by
/// '_', cut to [`ID_CHARS`] characters.
pub(crate) fn sanitise(id: &str) -> String {
    id.chars()
        .take(ID_CHARS)
        .map(|c| {
            if c.is_ascii_alphanumeric() || "-_.".contains(c) {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// The frames whose points a tracklet view shows: the first, middle and last.
pub(crate) fn cloud_frames(record: &TrackletRecord) -> Vec<usize> {
    let n = record.frames.len();
    let mut picks: Vec<usize> = [0, n / 2, n.saturating_sub(1)]
        .iter()
        .filter_map(|&i| record.frames.get(i).map(|f| f.frame))
        .collect();
    picks.dedup();
    picks
}

/// Writes the plots of an evaluation into `dir` (created if missing) and returns their
/// paths: `curves.png` (the pooled series named `label`, e.g. the run or tracker name,
/// then one series per category when there are several), and for each of the `worst`
/// tracklets of [`worst_tracklets`] `worst-<k>-<sanitised id>.png` (k from 1) showing the
/// points that `load_cloud(record, frame)` returns for its first, middle and last frame
/// (`None` leaves a frame's points out). Records without any frame give no plots.
pub fn write_eval_plots(
    dir: &Path,
    label: &str,
    records: &[TrackletRecord],
    mut load_cloud: impl FnMut(&TrackletRecord, usize) -> Option<PointCloud>,
    worst: usize,
) -> Result<Vec<PathBuf>, RenderError> {
    if records.iter().all(|r| r.frames.is_empty()) {
        return Ok(Vec::new());
    }
    std::fs::create_dir_all(dir).map_err(|e| RenderError::Png {
        path: dir.display().to_string(),
        message: format!("creating the folder: {e}"),
    })?;
    let by_category = summarize(records);
    let mut pooled = SuccessPrecision::new();
    for acc in by_category.values() {
        pooled.merge(acc);
    }
    let label = if label.is_empty() { "all" } else { label };
    let mut series = vec![curve_series(label, &pooled)];
    if by_category.len() > 1 {
        series.extend(
            by_category
                .iter()
                .map(|(name, acc)| curve_series(name, acc)),
        );
    }
    let curves = dir.join("curves.png");
    curves_png(&series, &curves)?;
    let mut paths = vec![curves];
    for (k, record) in worst_tracklets(records, worst).into_iter().enumerate() {
        let path = dir.join(format!("worst-{}-{}.png", k + 1, sanitise(&record.id)));
        let clouds: Vec<(usize, PointCloud)> = cloud_frames(record)
            .into_iter()
            .filter_map(|f| Some((f, load_cloud(record, f)?)))
            .collect();
        let mean = tracked_mean_iou(record).unwrap_or(f64::NAN);
        let title = format!(
            "WORST {}: {} {} MEAN IOU {mean:.3}",
            k + 1,
            record.id,
            record.category
        );
        let pixmap = render_tracklet(record, &clouds, &title).map_err(|e| RenderError::Png {
            path: path.display().to_string(),
            message: format!("tracklet {}: {e}", record.id),
        })?;
        save_png(&pixmap, &path)?;
        paths.push(path);
    }
    Ok(paths)
}
