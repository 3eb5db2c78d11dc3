//! The demo's pictures (`trajtrack::eval::estimates`) on synthetic per-frame
//! records: the longest moving tracklet of each category, and its b_local,
//! b_global and chosen box told apart.

use std::path::PathBuf;
use tiny_skia::Pixmap;
use trajtrack::eval::estimates::{
    GLOBAL_COLOUR, LOCAL_COLOUR, estimates_bev, longest_moving, render_estimates,
    write_moving_tracklets,
};
use trajtrack::eval::ope::{FrameRecord, TrackletRecord};
use trajtrack::eval::plots::{GT_COLOUR, PRED_COLOUR, SAMPLE_COLOUR, VIEW_PIXELS};
use trajtrack::geometry::PointCloud;
use trajtrack::tracker::Chosen;

/// A tracklet of `n` frames whose ground truth moves `step` m per frame
/// along +x; b_local is 0.3 m ahead of it and b_global 0.6 m behind, frame
/// f (f ≥ 1) chooses b_global when `global[f]`, and the output is the chosen box.
fn record(id: &str, category: &str, n: usize, step: f64, global: &[bool]) -> TrackletRecord {
    let frames = (0..n)
        .map(|f| {
            let x = step * f as f64;
            let gt = [x, 2.0, 0.0, 2.0, 4.5, 1.6, 0.0];
            let local = [x + 0.3, 2.0, 0.0, 2.0, 4.5, 1.6, 0.0];
            let glob = [x - 0.6, 2.0, 0.0, 2.0, 4.5, 1.6, 0.0];
            let chosen = match f {
                0 => Chosen::Init,
                _ if global.get(f).copied().unwrap_or(false) => Chosen::Global,
                _ => Chosen::Local,
            };
            let pred = match chosen {
                Chosen::Init => gt,
                Chosen::Local => local,
                Chosen::Global => glob,
            };
            let (local, glob) = if f == 0 {
                (None, None)
            } else {
                (Some(local), Some(glob))
            };
            FrameRecord {
                frame: f,
                gt,
                pred,
                local,
                global: glob,
                iou: 0.5,
                dist: 0.3,
                chosen,
                samples: vec![[x - 0.6, 3.0], [x - 0.6, 1.0]],
            }
        })
        .collect();
    TrackletRecord {
        id: id.to_string(),
        category: category.to_string(),
        frames,
    }
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!(
        "trajtrack-demo-pictures-{name}-{}",
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn assert_close(found: &[f64], expected: &[f64]) {
    assert_eq!(found.len(), expected.len(), "{found:?}");
    for (a, b) in found.iter().zip(expected) {
        assert!((a - b).abs() < 1e-12, "{found:?} vs {expected:?}");
    }
}

/// Number of opaque pixels of exactly `rgb`.
fn count_exact(p: &Pixmap, rgb: [u8; 3]) -> usize {
    p.pixels()
        .iter()
        .filter(|c| [c.red(), c.green(), c.blue(), c.alpha()] == [rgb[0], rgb[1], rgb[2], 255])
        .count()
}

#[test]
fn the_longest_moving_tracklet_of_each_category_is_chosen() {
    let records = vec![
        // The longest car is parked: 9 × 0.04 m = 0.36 m in all.
        record("parked", "Car", 10, 0.04, &[]),
        record("short", "Car", 4, 1.0, &[]),
        record("b-long", "Car", 6, 1.0, &[]),
        record("a-long", "Car", 6, 1.0, &[]),
        record("walker", "Pedestrian", 5, 0.5, &[]),
        // Static: 0.49 m in all.
        record("still", "Bus", 8, 0.07, &[]),
    ];
    let picked: Vec<(&str, Option<&str>)> = longest_moving(&records)
        .into_iter()
        .map(|(c, r)| (c, r.map(|r| r.id.as_str())))
        .collect();
    assert_eq!(
        picked,
        [
            ("Bus", None),
            ("Car", Some("a-long")),
            ("Pedestrian", Some("walker"))
        ]
    );
    assert!(longest_moving(&[]).is_empty());
}

#[test]
fn b_local_b_global_and_the_chosen_box_are_told_apart() {
    // Frames 2 and 3 choose b_global, frames 1 and 4 b_local.
    let r = record("t", "Car", 5, 1.0, &[false, false, true, true, false]);
    let content = estimates_bev(&r, &[]);
    // Frame 0: the ground truth only; frames 1–4: GT, b_local, b_global.
    let boxes: Vec<([u8; 3], bool)> = content.boxes.iter().map(|b| (b.rgb, b.highlight)).collect();
    let mut expected = vec![(GT_COLOUR, false)];
    for g in [false, true, true, false] {
        expected.extend([(GT_COLOUR, false), (LOCAL_COLOUR, !g), (GLOBAL_COLOUR, g)]);
    }
    assert_eq!(boxes, expected);
    let local_x: Vec<f64> = content
        .boxes
        .iter()
        .filter(|b| b.rgb == LOCAL_COLOUR)
        .map(|b| b.bbox.center.x)
        .collect();
    assert_close(&local_x, &[1.3, 2.3, 3.3, 4.3]);
    // Samples, the ground-truth track and the output track through the chosen boxes.
    assert_eq!(content.tracks.len(), 10 + 2);
    let output = content.tracks.last().unwrap();
    assert_eq!(output.rgb, PRED_COLOUR);
    let xs: Vec<f64> = output.centers.iter().map(|c| c.x).collect();
    assert_close(&xs, &[0.0, 1.3, 1.4, 2.4, 4.3]);

    let p = render_estimates(&r, &[], "T").unwrap();
    assert_eq!((p.width(), p.height()), (VIEW_PIXELS, VIEW_PIXELS));
    for rgb in [
        GT_COLOUR,
        LOCAL_COLOUR,
        GLOBAL_COLOUR,
        SAMPLE_COLOUR,
        PRED_COLOUR,
    ] {
        assert!(count_exact(&p, rgb) > 10, "colour {rgb:?} not drawn");
    }
    // The chosen box is thick: more b_global pixels once it is chosen more often.
    let all_local = render_estimates(&record("t", "Car", 5, 1.0, &[]), &[], "T").unwrap();
    let all_global = render_estimates(&record("t", "Car", 5, 1.0, &[true; 5]), &[], "T").unwrap();
    assert!(count_exact(&all_global, GLOBAL_COLOUR) > count_exact(&all_local, GLOBAL_COLOUR));
    assert!(count_exact(&all_local, LOCAL_COLOUR) > count_exact(&all_global, LOCAL_COLOUR));
}

#[test]
fn one_png_per_category_with_a_moving_tracklet() {
    let dir = temp_dir("write");
    let records = vec![
        record("parked", "Car", 9, 0.0, &[]),
        record("drive/1", "Car", 4, 2.0, &[false, true]),
        record("walker", "Pedestrian", 3, 0.5, &[]),
        record("still", "Bus", 3, 0.0, &[]),
    ];
    let mut calls = Vec::new();
    let written = write_moving_tracklets(&dir, &records, |r, f| {
        calls.push((r.id.clone(), f));
        let g = r.frames[f].gt;
        Some(PointCloud::from_points(vec![
            [
                g[0] as f32,
                g[1] as f32,
                0.5,
                1.0
            ];
            4
        ]))
    })
    .unwrap();
    let names: Vec<(String, Option<String>)> = written
        .iter()
        .map(|(c, p)| {
            let name = p
                .as_ref()
                .map(|p| p.file_name().unwrap().to_string_lossy().into_owned());
            (c.clone(), name)
        })
        .collect();
    assert_eq!(
        names,
        [
            ("Bus".to_string(), None),
            ("Car".to_string(), Some("tracklet-car.png".to_string())),
            (
                "Pedestrian".to_string(),
                Some("tracklet-pedestrian.png".to_string())
            ),
        ]
    );
    // First, middle and last frame of each drawn tracklet.
    let expected: Vec<(String, usize)> = [("drive/1", [0, 2, 3]), ("walker", [0, 1, 2])]
        .iter()
        .flat_map(|(id, fs)| fs.iter().map(|&f| (id.to_string(), f)))
        .collect();
    assert_eq!(calls, expected);
    for (_, path) in &written {
        let Some(path) = path else { continue };
        let p = Pixmap::load_png(path).unwrap();
        assert_eq!((p.width(), p.height()), (VIEW_PIXELS, VIEW_PIXELS));
        for rgb in [GT_COLOUR, LOCAL_COLOUR, GLOBAL_COLOUR] {
            assert!(count_exact(&p, rgb) > 10, "{}: {rgb:?}", path.display());
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}
