//! `trajtrack demo` end to end on a tiny simulated set with the small test
//! weights: the table of the four trackers with the tracklet counts and
//! static shares, the frame rates and the PNGs (the curves and one moving
//! tracklet per category); one progress bar per tracker on a terminal, none
//! with `--quiet` or when stderr is not a terminal.

use crate::cli_common;
use crate::tracker_common;

use cli_common::shows_progress_bar;
use std::process::Command;
use tracker_common::joined_weights;
use trajtrack::eval::estimates::{GLOBAL_COLOUR, LOCAL_COLOUR};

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
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !shows_progress_bar(&stderr),
        "a bar off a terminal:\n{stderr}"
    );
    // The curves, and the longest moving tracklet of each category with its
    // b_local and b_global boxes.
    for png in ["curves.png", "tracklet-car.png", "tracklet-pedestrian.png"] {
        let p = tiny_skia::Pixmap::load_png(out_dir.join(png))
            .unwrap_or_else(|e| panic!("{png}: {e}\n{stdout}"));
        assert!(p.width() > 100 && p.height() > 100, "{png}");
        if png != "curves.png" {
            for rgb in [LOCAL_COLOUR, GLOBAL_COLOUR] {
                let drawn = p
                    .pixels()
                    .iter()
                    .filter(|c| [c.red(), c.green(), c.blue()] == rgb)
                    .count();
                assert!(drawn > 10, "{png}: {rgb:?} not drawn");
            }
        }
    }
    assert!(!out_dir.join("tracklet.png").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn demo_shows_one_progress_bar_per_tracker_on_a_terminal_unless_quiet() {
    let dir = cli_common::scratch("demo-progress");
    let weights = joined_weights(&dir.join("weights"));
    let png = dir.join("png");
    let args = [
        "demo",
        "--scenes",
        "1",
        "--frames",
        "2",
        "--weights",
        weights.to_str().unwrap(),
        "--out",
        png.to_str().unwrap(),
    ];
    let (shown, quiet) = cli_common::bar_on_terminal_unless_quiet(&args);
    for tracker in ["paper", "none", "kalman", "zero"] {
        assert!(
            shown.contains(&format!("{tracker} [00:")),
            "no bar of `{tracker}`:\n{shown}"
        );
    }
    assert!(quiet.contains("Success / Precision"), "{quiet}");
    let _ = std::fs::remove_dir_all(&dir);
}
