//! Evaluation plots: the curves PNG, the worst-tracklet ordering, the tracklet bird's-eye
//! views and `write_eval_plots`, on synthetic per-frame records (deterministic, no RNG).

use std::path::{Path, PathBuf};
use tiny_skia::Pixmap;
use trajtrack::eval::SuccessPrecision;
use trajtrack::eval::ope::{FrameRecord, TrackletRecord};
use trajtrack::eval::plots::{
    GT_COLOUR, PRED_COLOUR, SAMPLE_COLOUR, VIEW_PIXELS, curve_series, render_tracklet,
    tracked_mean_iou, tracklet_bev, tracklet_view, worst_tracklets, write_eval_plots,
};
use trajtrack::geometry::PointCloud;
use trajtrack::render::curves::{curves_png, curves_size, render_curves, series_colour};
use trajtrack::render::font::{draw_text, text_width};
use trajtrack::render::render_bev;
use trajtrack::tracker::Chosen;

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("trajtrack-plots-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// A tracklet moving 1 m/frame along +x and 0.5 m/frame along +y; frame i has IoU `ious[i]`,
/// the prediction 0.3 m ahead in x, and four IMM samples around it.
fn record(id: &str, category: &str, ious: &[f64]) -> TrackletRecord {
    let frames = ious
        .iter()
        .enumerate()
        .map(|(i, &iou)| {
            let (x, y) = (i as f64, 0.5 * i as f64);
            let pred = [x + 0.3, y, 0.0, 2.0, 4.5, 1.6, 0.1];
            FrameRecord {
                frame: i,
                gt: [x, y, 0.0, 2.0, 4.5, 1.6, 0.0],
                pred,
                local: Some(pred),
                global: None,
                iou,
                dist: 0.3,
                chosen: if i == 0 { Chosen::Init } else { Chosen::Local },
                samples: [[1.0, 0.0], [-1.0, 0.0], [0.0, 1.5], [0.0, -1.5]]
                    .iter()
                    .map(|d| [x + 0.3 + d[0], y + d[1]])
                    .collect(),
            }
        })
        .collect();
    TrackletRecord {
        id: id.to_string(),
        category: category.to_string(),
        frames,
    }
}

/// A cloud of a 5 × 5 grid of points, 0.2 m apart, around the ground truth of `frame`.
fn cloud_near(record: &TrackletRecord, frame: usize) -> PointCloud {
    let g = record.frames[frame].gt;
    let points = (0..25)
        .map(|k| {
            let (dx, dy) = ((k % 5) as f32 * 0.2 - 0.4, (k / 5) as f32 * 0.2 - 0.4);
            [g[0] as f32 + dx, g[1] as f32 + dy, 0.5, 1.0]
        })
        .collect();
    PointCloud::from_points(points)
}

fn load(path: &Path) -> Pixmap {
    Pixmap::load_png(path).unwrap_or_else(|e| panic!("decoding {}: {e}", path.display()))
}

/// Number of pixels of exactly `rgb` (opaque).
fn count_exact(p: &Pixmap, rgb: [u8; 3]) -> usize {
    p.pixels()
        .iter()
        .filter(|c| [c.red(), c.green(), c.blue(), c.alpha()] == [rgb[0], rgb[1], rgb[2], 255])
        .count()
}

/// Number of pixels differing from pixel (0, 0), the background.
fn non_background(p: &Pixmap) -> usize {
    let bg = p.pixels()[0];
    p.pixels().iter().filter(|c| **c != bg).count()
}

/// Pixels within `tol` per channel of `rgb` in rows `rows` and columns `cols`.
fn count_near(
    p: &Pixmap,
    rgb: [u8; 3],
    tol: i32,
    rows: std::ops::Range<u32>,
    cols: std::ops::Range<u32>,
) -> usize {
    let mut n = 0;
    for y in rows {
        for x in cols.clone() {
            let c = p.pixel(x, y).expect("pixel inside");
            let close = [c.red(), c.green(), c.blue()]
                .iter()
                .zip(rgb)
                .all(|(a, b)| (i32::from(*a) - i32::from(b)).abs() <= tol);
            n += usize::from(close);
        }
    }
    n
}

fn accumulator(pairs: &[(f64, f64)]) -> SuccessPrecision {
    let mut acc = SuccessPrecision::new();
    for &(iou, d) in pairs {
        acc.add(iou, d);
    }
    acc
}

#[test]
fn curve_points_are_thresholds_and_percentages() {
    let acc = accumulator(&[(0.5, 0.3), (0.9, 1.5)]);
    let (success, precision) = acc.curve_points();
    let at = |c: &[[f64; 2]], x: f64| {
        c.iter()
            .find(|p| (p[0] - x).abs() < 1e-6)
            .map(|p| p[1])
            .expect("threshold on the grid")
    };
    // Exact: the percentages are k/2·100 for k passing frames out of 2.
    assert_eq!(at(&success, 0.0), 100.0);
    assert_eq!(at(&success, 0.5), 100.0);
    assert_eq!(at(&success, 0.55), 50.0);
    assert_eq!(at(&success, 0.95), 0.0);
    assert_eq!(at(&precision, 0.0), 0.0);
    assert_eq!(at(&precision, 0.3), 50.0);
    assert_eq!(at(&precision, 1.5), 100.0);
    assert_eq!((success[20][0], precision[20][0]), (1.0, 2.0));
}

#[test]
fn curves_png_is_decodable_sized_and_shows_curves_and_legend() {
    let dir = temp_dir("curves");
    std::fs::create_dir_all(&dir).unwrap();
    let perfect = accumulator(&[(1.0, 0.0); 4]);
    let mixed = accumulator(&[(0.7, 0.2), (0.3, 1.2), (0.0, 3.0)]);
    let path = dir.join("curves.png");
    let series = [
        curve_series("perfect", &perfect),
        curve_series("mixed", &mixed),
    ];
    curves_png(&series, &path).unwrap();
    let p = load(&path);
    assert_eq!((p.width(), p.height()), curves_size(2));
    assert!(non_background(&p) > 1000, "curves image is blank");
    // The legend swatches are filled without anti-aliasing: exact colours.
    for k in 0..2 {
        assert!(
            count_exact(&p, series_colour(k)) >= 100,
            "legend colour of series {k} missing"
        );
    }
    assert_ne!(series_colour(0), series_colour(1));
    // The perfect series is at 100 % over both panels: its colour (anti-aliased, ±40 per
    // channel) appears in the upper half of each panel, above the legend.
    let (w, h0) = curves_size(0);
    for cols in [0..w / 2, w / 2..w] {
        let n = count_near(&p, series_colour(0), 40, 0..h0 / 2, cols.clone());
        assert!(
            n > 50,
            "perfect curve not drawn in columns {cols:?} ({n} px)"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn curves_without_series_draw_only_axes() {
    let p = render_curves(&[]).unwrap();
    assert_eq!((p.width(), p.height()), curves_size(0));
    assert!(non_background(&p) > 500, "axes and labels missing");
    assert_eq!(count_exact(&p, series_colour(0)), 0);
}

#[test]
fn curves_png_into_a_missing_folder_is_an_error() {
    let path = temp_dir("missing").join("no").join("curves.png");
    let acc = accumulator(&[(0.5, 0.5)]);
    let err = curves_png(&[curve_series("a", &acc)], &path).unwrap_err();
    assert!(err.to_string().contains("curves.png"), "{err}");
}

#[test]
fn font_draws_upper_case_for_lower_case_and_clips() {
    let mut a = Pixmap::new(64, 16).unwrap();
    let mut b = Pixmap::new(64, 16).unwrap();
    draw_text(&mut a, 1, 1, "Car 0.5%", [200, 10, 10], 1);
    draw_text(&mut b, 1, 1, "CAR 0.5%", [200, 10, 10], 1);
    assert_eq!(a.data(), b.data());
    assert!(count_exact(&a, [200, 10, 10]) > 30);
    assert_eq!(text_width("CAR", 2), (3 * 6 - 1) * 2);
    // Partly or wholly outside the image: clipped, no panic.
    draw_text(&mut a, -7, -3, "\u{e9}XYZ?", [1, 2, 3], 3);
    draw_text(&mut a, 1000, 1000, "X", [1, 2, 3], 3);
    assert!(count_exact(&a, [1, 2, 3]) > 0);
}

#[test]
fn worst_tracklets_lowest_mean_iou_first_ties_by_id() {
    let records = vec![
        record("good", "Car", &[1.0, 0.9, 0.8]),
        record("tie-b", "Car", &[1.0, 0.2, 0.2]),
        record("tie-a", "Pedestrian", &[1.0, 0.1, 0.3]),
        record("single", "Car", &[0.0]),
        record("nan", "Car", &[1.0, f64::NAN, 0.1]),
        record("empty", "Car", &[]),
    ];
    // Frame 0 is not counted; NaN counts as 0: nan → 0.05, tie-a = tie-b = 0.2.
    assert!((tracked_mean_iou(&records[4]).unwrap() - 0.05).abs() < 1e-12);
    assert_eq!(tracked_mean_iou(&records[3]), None);
    assert_eq!(tracked_mean_iou(&records[5]), None);
    let ids: Vec<&str> = worst_tracklets(&records, 10)
        .iter()
        .map(|r| r.id.as_str())
        .collect();
    assert_eq!(ids, ["nan", "tie-a", "tie-b", "good"]);
    assert_eq!(worst_tracklets(&records, 2).len(), 2);
    assert!(worst_tracklets(&records, 0).is_empty());
    assert!(worst_tracklets(&[], 3).is_empty());
}

#[test]
fn tracklet_bev_holds_boxes_tracks_samples_and_points() {
    let r = record("t", "Car", &[1.0, 0.5, 0.4, 0.6, 0.2]);
    let clouds = vec![(0, cloud_near(&r, 0)), (4, cloud_near(&r, 4))];
    let content = tracklet_bev(&r, &clouds);
    assert_eq!(content.points.len(), 50);
    assert_eq!(content.boxes.len(), 10);
    let thick: Vec<bool> = content.boxes.iter().map(|b| b.highlight).collect();
    let expected: Vec<bool> = (0..5).flat_map(|f| [f == 0 || f == 4; 2]).collect();
    assert_eq!(thick, expected);
    let count = |rgb| content.boxes.iter().filter(|b| b.rgb == rgb).count();
    assert_eq!((count(GT_COLOUR), count(PRED_COLOUR)), (5, 5));
    // 5 frames × 4 samples as one-point tracks, then the GT and the predicted track.
    assert_eq!(content.tracks.len(), 22);
    assert!(content.tracks[..20].iter().all(|t| t.rgb == SAMPLE_COLOUR));
    assert_eq!(content.tracks[20].rgb, GT_COLOUR);
    assert_eq!(content.tracks[21].rgb, PRED_COLOUR);
    assert_eq!(content.tracks[21].centers.len(), 5);

    // The view covers every box centre, and the rendering shows every colour.
    let view = tracklet_view(&r);
    assert_eq!(view.pixels, VIEW_PIXELS);
    for f in &r.frames {
        for b in [f.gt, f.pred] {
            let (x, y) = view.to_image(glam::DVec2::new(b[0], b[1]));
            let inside = 0.0..VIEW_PIXELS as f32;
            assert!(inside.contains(&x) && inside.contains(&y), "{b:?} outside");
        }
    }
    let p = render_bev(&content, &view).unwrap();
    for rgb in [SAMPLE_COLOUR, GT_COLOUR, PRED_COLOUR] {
        assert!(count_exact(&p, rgb) > 10, "colour {rgb:?} not drawn");
    }
}

#[test]
fn non_finite_boxes_and_samples_are_left_out_or_rejected() {
    let mut partly = record("partly", "Car", &[1.0, 0.5, 0.5]);
    partly.frames[1].gt[0] = f64::NAN;
    partly.frames[2].pred[6] = f64::INFINITY;
    partly.frames[2].samples.push([f64::NAN, 0.0]);
    let content = tracklet_bev(&partly, &[]);
    assert_eq!(content.boxes.len(), 4);
    assert_eq!(content.tracks.len(), 12 + 2);
    assert!(
        content
            .tracks
            .iter()
            .all(|t| t.centers.iter().all(|c| c.is_finite()))
    );
    assert!(render_tracklet(&partly, &[], "PARTLY").is_ok());

    let mut none = record("none", "Car", &[1.0, 0.5]);
    for f in &mut none.frames {
        f.gt = [f64::NAN; 7];
        f.pred = [f64::NAN; 7];
    }
    assert!(tracklet_view(&none).half_extent.is_nan());
    assert!(render_tracklet(&none, &[], "NONE").is_err());
    let dir = temp_dir("nonfinite");
    let err = write_eval_plots(&dir, "run", &[none], |_, _| None, 3).unwrap_err();
    assert!(err.to_string().contains("tracklet none"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn write_eval_plots_writes_curves_and_the_worst_views() {
    let dir = temp_dir("write");
    let records = vec![
        record("0019/3", "Car", &[1.0, 0.2, 0.1, 0.3]),
        record("ok", "Car", &[1.0, 0.8, 0.9]),
        record("ped", "Pedestrian", &[1.0, 0.5, 0.4, 0.6, 0.5]),
    ];
    let mut calls = Vec::new();
    let paths = write_eval_plots(
        &dir,
        "trajtrack",
        &records,
        |r, f| {
            calls.push((r.id.clone(), f));
            Some(cloud_near(r, f))
        },
        2,
    )
    .unwrap();
    let names: Vec<String> = paths
        .iter()
        .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    assert_eq!(
        names,
        ["curves.png", "worst-1-0019_3.png", "worst-2-ped.png"]
    );
    // First, middle and last frame of each worst tracklet.
    let expected: Vec<(String, usize)> = [("0019/3", [0, 2, 3]), ("ped", [0, 2, 4])]
        .iter()
        .flat_map(|(id, fs)| fs.iter().map(|&f| (id.to_string(), f)))
        .collect();
    assert_eq!(calls, expected);

    let curves = load(&paths[0]);
    // Pooled series plus Car and Pedestrian.
    assert_eq!((curves.width(), curves.height()), curves_size(3));
    for k in 0..3 {
        assert!(count_exact(&curves, series_colour(k)) >= 100, "series {k}");
    }
    for path in &paths[1..] {
        let p = load(path);
        assert_eq!((p.width(), p.height()), (VIEW_PIXELS, VIEW_PIXELS));
        assert!(non_background(&p) > 2000, "{} is blank", path.display());
        for rgb in [GT_COLOUR, PRED_COLOUR, SAMPLE_COLOUR] {
            assert!(count_exact(&p, rgb) > 10, "{}: {rgb:?}", path.display());
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn write_eval_plots_of_nothing_writes_nothing() {
    let dir = temp_dir("nothing");
    let none = write_eval_plots(&dir, "run", &[], |_, _| None, 5).unwrap();
    assert!(none.is_empty());
    let empty = [record("e", "Car", &[])];
    assert!(
        write_eval_plots(&dir, "run", &empty, |_, _| None, 5)
            .unwrap()
            .is_empty()
    );
    assert!(!dir.exists());
    // One single-frame tracklet: curves, no worst view; missing clouds are fine.
    let single = [record("s", "Car", &[1.0])];
    let paths = write_eval_plots(&dir, "", &single, |_, _| None, 5).unwrap();
    assert_eq!(paths, [dir.join("curves.png")]);
    assert_eq!(
        (load(&paths[0]).width(), load(&paths[0]).height()),
        curves_size(1)
    );
    let _ = std::fs::remove_dir_all(&dir);
}
