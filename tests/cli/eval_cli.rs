//! End-to-end `trajtrack eval` on a small written nuScenes dataset: the
//! results schema, the table (scores, tracklet counts and static shares)
//! equal to a recomputation from the per-frame records, shard/merge
//! equality, the Kalman baseline following a moving car, and the zero-motion
//! baseline holding the first box, with plots, its results loading without
//! the count fields of older files. On what `trajtrack simulate` writes:
//! `eval --data DIR` with no other flag on both formats, both KITTI folder
//! levels, the manifest's split as the default, splits naming absent data,
//! `--category all` skipping categories without weights, and the progress
//! bar (drawn on a terminal only, never with `--quiet`).

use crate::cli_common;
use crate::tracker_common;

use cli_common::{
    bar_on_terminal_unless_quiet, fails_with, ok, scratch as empty_scratch, shows_progress_bar,
    text, trajtrack, trajtrack_in,
};
use glam::DVec3;
use serde_json::Value;
use std::path::Path;
use tracker_common::{joined_weights, surface};
use trajtrack::data::nuscenes::write_dataset;
use trajtrack::data::{AnnotatedBox, Category, FrameInput, SceneInput};
use trajtrack::eval::SuccessPrecision;
use trajtrack::geometry::{Box3, PointCloud, Pose};

fn dataset(root: &Path) {
    let scenes: Vec<SceneInput> = ["scene-0003", "scene-0012", "scene-0013"]
        .iter()
        .enumerate()
        .map(|(s, name)| {
            let frames = (0..8)
                .map(|t| {
                    let car = Box3::new(
                        DVec3::new(10.0 + 1.5 * t as f64, 3.0 + s as f64, 0.8),
                        DVec3::new(1.9, 4.5, 1.6),
                        0.0,
                    );
                    // The pedestrian of the second scene stands still.
                    let walk = if s == 1 { 0.0 } else { 0.6 };
                    let ped = Box3::new(
                        DVec3::new(6.0, -4.0 + walk * t as f64, 0.9),
                        DVec3::new(0.7, 0.7, 1.8),
                        1.57,
                    );
                    let mut points = surface(&car);
                    points.extend(surface(&ped));
                    FrameInput {
                        timestamp_us: 1_000_000 + 500_000 * t as u64,
                        points: PointCloud::from_points(points),
                        sensor_to_ego: Pose::from_yaw(DVec3::ZERO, 0.0),
                        ego_to_global: Pose::from_yaw(DVec3::ZERO, 0.0),
                        boxes: vec![
                            AnnotatedBox {
                                instance_id: 1,
                                category: Category::Car,
                                bbox: car,
                                num_lidar_pts: 96,
                            },
                            AnnotatedBox {
                                instance_id: 2,
                                category: Category::Pedestrian,
                                bbox: ped,
                                num_lidar_pts: 96,
                            },
                        ],
                    }
                })
                .collect();
            SceneInput {
                name: name.to_string(),
                frames,
            }
        })
        .collect();
    write_dataset(root, "v1.0-trainval", &scenes).unwrap();
}

fn eval(args: &[&str]) -> Value {
    ok(&trajtrack(args));
    let path = args
        .iter()
        .position(|a| *a == "--out")
        .map(|i| args[i + 1])
        .unwrap();
    results(Path::new(path))
}

fn summary_of(v: &Value) -> Vec<(String, u64, f64, f64)> {
    v["summary"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| {
            (
                r["category"].as_str().unwrap().to_string(),
                r["frames"].as_u64().unwrap(),
                r["success"].as_f64().unwrap(),
                r["precision"].as_f64().unwrap(),
            )
        })
        .collect()
}

/// Checks each summary row's `tracklets` and `static_share` against a
/// recount from the records' ground truth: static when no frame's centre is
/// 0.5 m or more from the first frame's. The data set has 3 cars (all
/// moving) and 3 pedestrians, one standing.
fn check_counts(results: &Value) {
    let center = |f: &Value| {
        let gt = f["gt"].as_array().unwrap();
        DVec3::new(
            gt[0].as_f64().unwrap(),
            gt[1].as_f64().unwrap(),
            gt[2].as_f64().unwrap(),
        )
    };
    let mut counts = std::collections::BTreeMap::<String, (u64, u64)>::new();
    for t in results["tracklets"].as_array().unwrap() {
        let frames = t["frames"].as_array().unwrap();
        let first = center(&frames[0]);
        let still = frames.iter().all(|f| center(f).distance(first) < 0.5);
        for key in [t["category"].as_str().unwrap(), "Mean"] {
            let c = counts.entry(key.to_string()).or_default();
            *c = (c.0 + 1, c.1 + u64::from(still));
        }
    }
    assert_eq!(counts["Car"], (3, 0));
    assert_eq!(counts["Pedestrian"], (3, 1));
    let rows = results["summary"].as_array().unwrap();
    assert_eq!(rows.len(), counts.len());
    for row in rows {
        let (n, still) = counts[row["category"].as_str().unwrap()];
        assert_eq!(row["tracklets"].as_u64().unwrap(), n, "{row}");
        assert_eq!(
            row["static_share"].as_f64().unwrap(),
            still as f64 / n as f64,
            "{row}"
        );
    }
}

/// Runs `eval` with `method` (and `extra` arguments) on the whole split
/// and as two shards; checks the schema, that the table equals a
/// recomputation from the per-frame records, and that the merged shards
/// equal the whole run. Returns the whole run's results.
fn check_eval(dir: &Path, method: &str, extra: &[&str]) -> Value {
    let data = dir.to_str().unwrap();
    let path = |name: &str| dir.join(format!("{method}-{name}.json"));
    let run = |shard: Option<&str>, out: &Path| {
        let mut args = vec!["eval", "--data", data, "--refine", method, "--batch", "4"];
        args.extend(extra);
        if let Some(s) = shard {
            args.extend(["--shard", s]);
        }
        args.extend(["--out", out.to_str().unwrap()]);
        eval(&args)
    };
    let full = run(None, &path("full"));
    for key in [
        "command",
        "adapter",
        "weights_hash",
        "tracker",
        "tracklets",
        "summary",
    ] {
        assert!(full.get(key).is_some(), "missing `{key}`");
    }
    let tracklets = full["tracklets"].as_array().unwrap();
    assert_eq!(tracklets.len(), 6, "3 cars and 3 pedestrians");
    let mut recomputed = std::collections::BTreeMap::<String, SuccessPrecision>::new();
    for t in tracklets {
        let frames = t["frames"].as_array().unwrap();
        assert_eq!(frames.len(), 8);
        assert_eq!(frames[0]["chosen"], "init");
        assert_eq!(frames[0]["dist"].as_f64().unwrap(), 0.0);
        for f in frames {
            for key in [
                "frame", "gt", "pred", "local", "global", "iou", "dist", "chosen",
            ] {
                assert!(f.get(key).is_some(), "frame record lacks `{key}`");
            }
            assert_eq!(f["gt"].as_array().unwrap().len(), 7);
            recomputed
                .entry(t["category"].as_str().unwrap().to_string())
                .or_default()
                .add(f["iou"].as_f64().unwrap(), f["dist"].as_f64().unwrap());
        }
    }
    let table = summary_of(&full);
    for (name, acc) in &recomputed {
        let row = table.iter().find(|r| &r.0 == name).unwrap();
        assert_eq!(
            (row.1, row.2, row.3),
            (acc.frames(), acc.success(), acc.precision()),
            "{name}"
        );
    }
    assert_eq!(table.last().unwrap().0, "Mean");
    check_counts(&full);

    let (s0, s1) = (path("s0"), path("s1"));
    run(Some("0/2"), &s0);
    run(Some("1/2"), &s1);
    let merged = path("merged");
    let m = eval(&[
        "eval",
        "merge",
        s0.to_str().unwrap(),
        s1.to_str().unwrap(),
        "--out",
        merged.to_str().unwrap(),
    ]);
    assert_eq!(summary_of(&m), table, "{method}: merged shards");
    assert_eq!(m["tracklets"], full["tracklets"], "{method}: merged shards");
    full
}

fn scratch(name: &str) -> std::path::PathBuf {
    let dir = empty_scratch(&format!("eval-{name}"));
    dataset(&dir);
    dir
}

#[test]
fn kalman_eval_writes_the_schema_and_a_consistent_table_and_shards_merge() {
    let dir = scratch("kalman");
    let full = check_eval(&dir, "kalman", &[]);
    assert_eq!(full["adapter"], "cpu");
    // The Kalman baseline holds the first box until the points in it move
    // (src/tracker/kalman.rs): the standing pedestrian of the second scene
    // is held exactly. (The cars jump 1.5 m between these 2 Hz frames, past
    // ICP's match distance, so it does not follow them; following a moving
    // car is tested in tests/tracker/tracker_kalman.rs.)
    let standing = full["tracklets"]
        .as_array()
        .unwrap()
        .iter()
        .find(|t| t["category"] == "Pedestrian" && t["frames"][7]["gt"] == t["frames"][0]["gt"])
        .expect("the standing pedestrian");
    let frames = standing["frames"].as_array().unwrap();
    for f in &frames[1..] {
        assert_eq!(f["pred"], frames[0]["gt"], "the standing pedestrian, held");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn zero_eval_holds_the_first_box_plots_and_reads_files_without_counts() {
    let dir = scratch("zero");
    let full = check_eval(&dir, "zero", &[]);
    assert_eq!(full["adapter"], "cpu");
    assert_eq!(full["tracker"], "zero motion (first box held)");
    for t in full["tracklets"].as_array().unwrap() {
        let frames = t["frames"].as_array().unwrap();
        for f in &frames[1..] {
            assert_eq!(f["pred"], frames[0]["gt"], "the first box, held");
            assert_eq!(f["chosen"], "global");
        }
    }
    let plots = dir.join("plots");
    let plotted = eval(&[
        "eval",
        "--data",
        dir.to_str().unwrap(),
        "--refine",
        "zero",
        "--plot",
        plots.to_str().unwrap(),
        "--out",
        dir.join("plotted.json").to_str().unwrap(),
    ]);
    assert_eq!(plotted["tracklets"], full["tracklets"]);
    let pngs: Vec<String> = std::fs::read_dir(&plots)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(pngs.contains(&"curves.png".to_string()), "{pngs:?}");
    let curves = tiny_skia::Pixmap::load_png(plots.join("curves.png")).unwrap();
    assert!(curves.width() > 100 && curves.height() > 100);
    assert_eq!(
        pngs.iter().filter(|p| p.starts_with("worst-")).count(),
        5,
        "{pngs:?}"
    );
    // A results file written before the summary had counts still merges,
    // and the merged summary has them.
    let mut old = full.clone();
    for row in old["summary"].as_array_mut().unwrap() {
        let row = row.as_object_mut().unwrap();
        row.remove("tracklets").unwrap();
        row.remove("static_share").unwrap();
    }
    let (old_path, merged) = (dir.join("old.json"), dir.join("old-merged.json"));
    std::fs::write(&old_path, old.to_string()).unwrap();
    let m = eval(&[
        "eval",
        "merge",
        old_path.to_str().unwrap(),
        "--out",
        merged.to_str().unwrap(),
    ]);
    assert_eq!(m["summary"], full["summary"]);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn trajtrack_eval_paper_none_and_oracle() {
    let dir = scratch("trajtrack");
    let weights = joined_weights(&dir.join("weights"));
    let w = weights.to_str().unwrap();
    for (method, rule) in [("paper", "prior-mean"), ("paper", "mean")] {
        let full = check_eval(&dir, method, &["--weights", w, "--global-rule", rule]);
        assert!(full["adapter"].as_str().unwrap() != "cpu");
        assert!(full["tracker"].as_str().unwrap().contains(rule));
        let hashes = full["weights_hash"].as_object().unwrap();
        assert_eq!(hashes.len(), 2, "one weight hash per category");
        for t in full["tracklets"].as_array().unwrap() {
            for f in &t["frames"].as_array().unwrap()[1..] {
                assert!(f["global"].is_array(), "b_global of every frame");
                let chosen = f["chosen"].as_str().unwrap();
                let from = if chosen == "local" { "local" } else { "global" };
                assert!(chosen == "local" || chosen == "global");
                assert_eq!(f["pred"], f[from], "pred is the chosen estimate");
            }
        }
    }
    let none = check_eval(&dir, "none", &["--weights", w]);
    for t in none["tracklets"].as_array().unwrap() {
        for f in &t["frames"].as_array().unwrap()[1..] {
            assert_eq!(f["chosen"], "local");
        }
    }
    let oracle = eval(&[
        "eval",
        "--data",
        dir.to_str().unwrap(),
        "--refine",
        "oracle",
        "--weights",
        w,
        "--out",
        dir.join("oracle.json").to_str().unwrap(),
    ]);
    assert_eq!(oracle["tracker"], "oracle (uses ground truth)");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn eval_rejects_bad_arguments_with_a_message() {
    let out = trajtrack(&["eval", "--data", "/nonexistent-dir", "--out", "/tmp/x.json"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent-dir"));
    let out = trajtrack(&["eval", "--data", "/tmp", "--shard", "3/2"]);
    assert!(!out.status.success());
    for deadband in ["-0.1", "NaN", "inf", "half"] {
        let out = trajtrack(&["eval", "--data", "/tmp", "--deadband", deadband]);
        assert!(!out.status.success(), "--deadband {deadband} was accepted");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains("finite number of metres"),
            "--deadband {deadband}: {err}"
        );
    }
}

/// Simulates one validation scene of two frames in `format` (`nuscenes` or
/// `kitti`, with the matching sensor preset) into `dir`.
fn simulate(dir: &Path, format: &str) {
    ok(&trajtrack(&[
        "simulate",
        "--preset",
        format,
        "--format",
        format,
        "--scenes",
        "1",
        "--frames",
        "2",
        "--out",
        dir.to_str().unwrap(),
    ]));
}

fn results(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn simulate_then_eval_with_no_other_flag_on_both_formats() {
    for format in ["nuscenes", "kitti"] {
        let dir = empty_scratch(&format!("eval-noflags-{format}"));
        let data = dir.join("data");
        simulate(&data, format);
        let out = trajtrack_in(&dir, &["eval", "--data", data.to_str().unwrap()]);
        let all = text(&out);
        ok(&out);
        assert!(
            !all.lines().any(|l| l.trim_start().starts_with("error:")),
            "{format}: an error line in\n{all}"
        );
        assert!(
            !shows_progress_bar(&String::from_utf8_lossy(&out.stderr)),
            "{format}: a progress bar on a stderr that is not a terminal:\n{all}"
        );
        let r = results(&dir.join("results.json"));
        assert_ne!(r["adapter"], "cpu", "{format}: the network ran");
        let tracklets = r["tracklets"].as_array().unwrap();
        assert!(!tracklets.is_empty(), "{format}: no tracklets");
        // The shipped weights cover cars and pedestrians: the other
        // categories of the format's table are skipped, with the reason.
        let without: &[&str] = if format == "kitti" {
            // The manifest's validation split: test_tiny, sequence 19.
            for t in tracklets {
                assert!(t["id"].as_str().unwrap().starts_with("0019/"), "{t}");
            }
            &["Cyclist", "Van"]
        } else {
            &["Bus", "Trailer", "Truck"]
        };
        let skipped = r["skipped"].as_object().unwrap();
        assert_eq!(
            skipped.keys().map(String::as_str).collect::<Vec<_>>(),
            without,
            "{format}"
        );
        for category in without {
            assert!(
                all.contains(&format!("skipped: no weights for category {category}")),
                "{format}: {category} not listed as skipped in\n{all}"
            );
        }
        assert!(summary_of(&r).iter().any(|row| row.0 == "Car"), "{format}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}

#[test]
fn eval_opens_both_kitti_folder_levels_and_names_the_sequences_present() {
    let dir = empty_scratch("eval-kitti-levels");
    let data = dir.join("data");
    simulate(&data, "kitti");
    let training = data.join("training");
    let run = |folder: &Path, extra: &[&str], name: &str| {
        let out = dir.join(format!("{name}.json"));
        let mut args = vec![
            "eval",
            "--data",
            folder.to_str().unwrap(),
            "--refine",
            "zero",
        ];
        args.extend(extra);
        args.extend(["--out", out.to_str().unwrap()]);
        eval(&args)["tracklets"].clone()
    };
    let top = run(&data, &[], "top");
    assert!(!top.as_array().unwrap().is_empty());
    assert_eq!(run(&training, &[], "training"), top, "both folder levels");
    assert_eq!(
        run(&training, &["--split", "19"], "seq"),
        top,
        "the manifest's split"
    );
    // Without the manifest the default is KITTI's `test` (sequences 19
    // and 20), which names the absent sequence 20.
    std::fs::remove_file(data.join("trajtrack-sim.json")).unwrap();
    let out = trajtrack(&["eval", "--data", data.to_str().unwrap(), "--refine", "zero"]);
    fails_with(
        &out,
        &[
            "\"test\"",
            "(0020)",
            "present: 0019",
            "select only present sequences: test_tiny",
        ],
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_nuscenes_split_without_the_scenes_present_lists_them_and_the_splits_holding_them() {
    let dir = empty_scratch("eval-nuscenes-split");
    simulate(&dir, "nuscenes");
    let out = trajtrack(&[
        "eval",
        "--data",
        dir.to_str().unwrap(),
        "--refine",
        "zero",
        "--split",
        "train_track",
    ]);
    fails_with(
        &out,
        &[
            "\"train_track\" holds none of the scenes present (scene-0003)",
            "split names that select them: val",
        ],
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn category_all_fails_only_when_no_category_has_weights() {
    let dir = scratch("no-weights");
    let named = |n: &str| dir.join(n).to_str().unwrap().to_string();
    let (a, b) = (
        named("a-bicycle.safetensors"),
        named("b-motorcycle.safetensors"),
    );
    let out = trajtrack(&[
        "eval",
        "--data",
        dir.to_str().unwrap(),
        "--weights",
        &a,
        "--weights",
        &b,
    ]);
    fails_with(
        &out,
        &[
            "no category has weights",
            "category Car",
            "category Truck",
            "*-car.safetensors",
        ],
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_progress_bar_shows_on_a_terminal_unless_quiet() {
    let dir = scratch("progress");
    let d = dir.to_str().unwrap();
    let out_json = dir.join("r.json");
    let args = [
        "eval",
        "--data",
        d,
        "--refine",
        "zero",
        "--out",
        out_json.to_str().unwrap(),
    ];
    let (shown, quiet) = bar_on_terminal_unless_quiet(&args);
    assert!(shown.contains("/48 frames"), "{shown}");
    assert!(quiet.contains("Success / Precision"), "{quiet}");
    let _ = std::fs::remove_dir_all(&dir);
}
