//! `trajtrack simulate` and `trajtrack render` end to end, on tiny datasets.

use std::path::{Path, PathBuf};
use std::process::Command;

fn trajtrack(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_trajtrack"))
        .args(args)
        .output()
        .expect("run trajtrack")
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("trajtrack-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn ok(out: &std::process::Output) {
    assert!(
        out.status.success(),
        "failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn png_size(path: &Path) -> u64 {
    std::fs::metadata(path).map(|m| m.len()).unwrap_or(0)
}

#[test]
fn simulate_nuscenes_then_render_a_frame_and_a_tracklet() {
    let dir = scratch("cli-nuscenes");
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
        "render", "--format", "nuscenes", "--root", d, "--frame", "1", "--pixels", "300", "--out",
        fp,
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
    let dir = scratch("cli-kitti");
    let d = dir.to_str().unwrap();
    ok(&trajtrack(&[
        "simulate", "--preset", "kitti", "--scenes", "2", "--frames", "2", "--out", d,
    ]));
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
    let png = dir.join("f.png");
    let p = png.to_str().unwrap();
    ok(&trajtrack(&[
        "render",
        "--format",
        "kitti",
        "--root",
        d,
        "--split",
        "test_tiny",
        "--frame",
        "0",
        "--pixels",
        "200",
        "--out",
        p,
    ]));
    assert!(png_size(&png) > 500);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bad_arguments_are_rejected() {
    let dir = scratch("cli-bad");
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
