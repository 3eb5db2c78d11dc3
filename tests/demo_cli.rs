//! `trajtrack demo` end to end on a tiny simulated set with the small test
//! weights: the table of the four trackers with the tracklet counts and
//! static shares, the frame rates and the PNGs.

mod tracker_common;

use std::process::Command;
use tracker_common::joined_weights;

#[test]
fn demo_prints_the_table_and_writes_the_pngs() {
    let dir = std::env::temp_dir().join(format!("trajtrack-demo-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let weights = joined_weights(&dir.join("weights"));
    let out_dir = dir.join("png");
    let out = Command::new(env!("CARGO_BIN_EXE_trajtrack"))
        .args(["demo", "--scenes", "1", "--frames", "3", "--weights"])
        .arg(&weights)
        .arg("--out")
        .arg(&out_dir)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for needle in [
        "adapter:",
        "Success / Precision",
        "Car",
        "Pedestrian",
        "Mean",
        "trajtrack paper",
        "trajtrack none",
        "kalman",
        "zero motion (first box held)",
        " trk, ",
        "% static",
        "frames/s",
    ] {
        assert!(
            stdout.contains(needle),
            "`{needle}` missing from:\n{stdout}"
        );
    }
    for png in ["curves.png", "tracklet.png"] {
        let p = tiny_skia::Pixmap::load_png(out_dir.join(png)).unwrap();
        assert!(p.width() > 100 && p.height() > 100, "{png}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
