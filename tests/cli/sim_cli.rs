//! `trajtrack simulate` and `trajtrack render` end to end, on tiny datasets:
//! render opens what simulate wrote at either KITTI folder level with no
//! format or split, and simulate's progress bar shows on a terminal only
//! without `--quiet`.

use crate::cli_common;

use cli_common::{
    bar_on_terminal_unless_quiet, fails_with, ok, scratch, shows_progress_bar, text, trajtrack,
};
use std::path::Path;

fn png_size(path: &Path) -> u64 {
    std::fs::metadata(path).map(|m| m.len()).unwrap_or(0)
}

#[test]
fn simulate_nuscenes_then_render_a_frame_and_a_tracklet() {
    let dir = scratch("sim-nuscenes");
    let d = dir.to_str().unwrap();
    ok(&trajtrack(&[
        "simulate", "--scenes", "2", "--frames", "2", "--seed", "9", "--out", d,
    ]));
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("trajtrack-sim.json")).unwrap())
            .unwrap();
    // One training scene named from train_track, one validation scene named from val.
    assert_eq!(manifest["splits"]["train"]["scenes"][0], "scene-0004");
    assert_eq!(manifest["splits"]["val"]["scenes"][0], "scene-0003");
    assert!(dir.join("v1.0-trainval/sample_annotation.json").exists());
    let frame_png = dir.join("frame.png");
    let fp = frame_png.to_str().unwrap();
    ok(&trajtrack(&[
        "render", "--data", d, "--frame", "1", "--pixels", "300", "--out", fp,
    ]));
    assert!(png_size(&frame_png) > 1000);
    let track_png = dir.join("track.png");
    let tp = track_png.to_str().unwrap();
    ok(&trajtrack(&[
        "render",
        "--format",
        "nuscenes",
        "--root",
        d,
        "--split",
        "train_track",
        "--pixels",
        "300",
        "--out",
        tp,
    ]));
    assert!(png_size(&track_png) > 1000);
    // A tracklet index past the end is a clean error, not a panic.
    let out = trajtrack(&[
        "render",
        "--format",
        "nuscenes",
        "--root",
        d,
        "--tracklet",
        "100000",
        "--out",
        tp,
    ]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("not found"));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn simulate_kitti_puts_validation_scenes_in_sequence_19() {
    let dir = scratch("sim-kitti");
    let d = dir.to_str().unwrap();
    let out = trajtrack(&[
        "simulate", "--preset", "kitti", "--scenes", "2", "--frames", "2", "--out", d,
    ]);
    ok(&out);
    assert!(!shows_progress_bar(&text(&out)), "a bar off a terminal");
    for seq in ["0000", "0019"] {
        assert!(
            dir.join(format!("training/label_02/{seq}.txt")).exists(),
            "sequence {seq} missing"
        );
        assert!(
            dir.join(format!("training/velodyne/{seq}/000001.bin"))
                .exists()
        );
    }
    // Both folder levels, the manifest's validation split (test_tiny) by
    // default; the same frame gives the same picture.
    let training = dir.join("training");
    let mut pngs = Vec::new();
    for (i, folder) in [&dir, &training].into_iter().enumerate() {
        let png = dir.join(format!("f{i}.png"));
        ok(&trajtrack(&[
            "render",
            "--data",
            folder.to_str().unwrap(),
            "--frame",
            "0",
            "--pixels",
            "200",
            "--out",
            png.to_str().unwrap(),
        ]));
        assert!(png_size(&png) > 500);
        pngs.push(std::fs::read(&png).unwrap());
    }
    assert_eq!(pngs[0], pngs[1], "both folder levels draw the same frame");
    // A split naming an absent sequence lists the ones present.
    let out = trajtrack(&[
        "render",
        "--data",
        d,
        "--split",
        "train",
        "--out",
        dir.join("x.png").to_str().unwrap(),
    ]);
    fails_with(&out, &["present: 0000, 0019", "train_tiny, test_tiny"]);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn simulate_shows_its_progress_bar_on_a_terminal_unless_quiet() {
    let dir = scratch("sim-progress");
    let d = dir.to_str().unwrap();
    let args = ["simulate", "--scenes", "1", "--frames", "1", "--out", d];
    let (shown, _) = bar_on_terminal_unless_quiet(&args);
    assert!(shown.contains("1/1 scenes"), "{shown}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bad_arguments_are_rejected() {
    let dir = scratch("sim-bad");
    let d = dir.to_str().unwrap();
    let out = trajtrack(&["simulate", "--scenes", "0", "--out", d]);
    assert_eq!(out.status.code(), Some(1));
    let out = trajtrack(&[
        "simulate", "--preset", "kitti", "--scenes", "30", "--frames", "1", "--out", d,
    ]);
    assert_eq!(
        out.status.code(),
        Some(1),
        "KITTI has only 17 + 2 sequences for the splits"
    );
    let out = trajtrack(&["simulate", "--crop=-1", "--out", d]);
    assert_eq!(out.status.code(), Some(1));
    std::fs::remove_dir_all(&dir).ok();
}
