//! nuScenes: splits, writer → reader round trip in the global frame, the
//! tracklet rules of docs/data-and-metrics.md §3.5, and bad-input errors.

use std::path::Path;

use glam::DVec3;
use trajtrack::data::nuscenes::{
    DEVKIT_TABLES, NuScenes, split_scenes, trajtrack_min_points, write_dataset,
};
use trajtrack::data::{Category, DataError, SceneInput, total_frames};
use trajtrack::geometry::crop_pc_axis_aligned;

use crate::data_common;
use data_common::{scenes, tempdir};

const VERSION: &str = "v1.0-trainval";

fn input() -> Vec<SceneInput> {
    // Two val scenes and one train_track scene.
    scenes(&["scene-0003", "scene-0012", "scene-0004"], Category::Bus)
}

#[test]
fn official_splits_are_embedded() {
    let count = |s| split_scenes(s).unwrap().len();
    assert_eq!(count("train_detect"), 350);
    assert_eq!(count("train_track"), 350);
    assert_eq!(count("train"), 700);
    assert_eq!(count("val"), 150);
    assert_eq!(count("test"), 150);
    let mut all: Vec<&str> = ["train", "val", "test"]
        .iter()
        .flat_map(|s| split_scenes(s).unwrap().to_vec())
        .collect();
    all.sort();
    all.dedup();
    assert_eq!(all.len(), 1000, "disjoint and covering");
    assert!(split_scenes("val").unwrap().contains(&"scene-0003"));
    assert!(split_scenes("train_track").unwrap().contains(&"scene-0004"));
    assert!(matches!(
        split_scenes("nope"),
        Err(DataError::UnknownSplit(_))
    ));
    assert_eq!(trajtrack_min_points("val"), 1);
    assert_eq!(trajtrack_min_points("train_track"), 0);
}

fn write(name: &str) -> std::path::PathBuf {
    let dir = tempdir(name);
    write_dataset(&dir, VERSION, &input()).unwrap();
    dir
}

#[test]
fn writer_reader_round_trip_in_global_frame() {
    let dir = write("nusc_round_trip");
    // All 13 devkit tables and the map mask the devkit checks for exist.
    for table in DEVKIT_TABLES {
        assert!(
            dir.join(VERSION).join(format!("{table}.json")).is_file(),
            "{table}"
        );
    }
    assert!(dir.join("maps/trajtrack.png").is_file());
    let data = NuScenes::open(&dir, VERSION).unwrap();
    // Tables are parsed once at open: deleting them does not matter later.
    std::fs::remove_dir_all(dir.join(VERSION)).unwrap();
    let cars = data.tracklets("val", Category::Car, 1, None).unwrap();
    assert_eq!(cars.len(), 2, "one car per val scene");
    assert_eq!(total_frames(&cars), 8);
    let input = input();
    for (t, scene) in cars.iter().zip(&input) {
        assert_eq!(t.category, Category::Car);
        for (frame, want) in t.frames.iter().zip(&scene.frames) {
            let b = want.boxes.iter().find(|b| b.instance_id == 7).unwrap();
            assert!(frame.gt.center.distance(b.bbox.center) < 1e-12);
            assert_eq!(frame.gt.size, b.bbox.size);
            assert!((frame.gt.yaw - b.bbox.yaw).abs() < 1e-12);
            assert_eq!(frame.meta.scene, scene.name);
            assert_eq!(frame.meta.num_lidar_pts, Some(30));
            let cloud = frame.cloud().unwrap();
            let pose = want.sensor_to_global();
            assert_eq!(cloud.len(), want.points.len());
            for (got, p) in cloud.points().iter().zip(want.points.points()) {
                let g = pose.apply(DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64));
                let got3 = DVec3::new(got[0] as f64, got[1] as f64, got[2] as f64);
                // f32 rounding after each of the four steps: 1e-4 m.
                assert!(got3.distance(g) < 1e-4, "{got3} vs {g}");
                assert_eq!(got[3], p[3], "intensity kept");
            }
        }
    }
    // Pedestrian: first annotation has num_lidar_pts 0 → dropped at val
    // (min 1), kept with min 0; the frame gap is skipped silently.
    assert!(
        data.tracklets("val", Category::Pedestrian, 1, None)
            .unwrap()
            .is_empty()
    );
    let peds = data
        .tracklets("val", Category::Pedestrian, 0, None)
        .unwrap();
    assert_eq!(peds.len(), 2);
    assert_eq!(peds[0].frames.len(), 3);
    let buses = data
        .tracklets("train_track", Category::Bus, 0, None)
        .unwrap();
    assert_eq!(buses.len(), 1);
    assert_eq!(buses[0].frames[0].meta.scene, "scene-0004");
    assert!(
        data.tracklets("val", Category::Truck, 0, None)
            .unwrap()
            .is_empty()
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn preload_offset_crops_around_the_gt() {
    let dir = write("nusc_preload");
    let data = NuScenes::open(&dir, VERSION).unwrap();
    let plain = data.tracklets("val", Category::Car, 1, None).unwrap();
    let cropped = data.tracklets("val", Category::Car, 1, Some(10.0)).unwrap();
    for (a, b) in plain.iter().zip(&cropped) {
        for (fa, fb) in a.frames.iter().zip(&b.frames) {
            let want = crop_pc_axis_aligned(fa.cloud().unwrap(), &fa.gt, 10.0, 1.0);
            assert_eq!(fb.cloud().unwrap(), &want);
            assert!(
                want.len() < fa.cloud().unwrap().len(),
                "the far point is cropped"
            );
        }
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Rewrites one table through `edit` on its JSON value.
fn edit_table(dir: &Path, table: &str, edit: impl FnOnce(&mut serde_json::Value)) {
    let path = dir.join(VERSION).join(format!("{table}.json"));
    let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    edit(&mut v);
    std::fs::write(&path, serde_json::to_vec(&v).unwrap()).unwrap();
}

#[test]
fn missing_field_names_the_table() {
    let dir = write("nusc_missing_field");
    edit_table(&dir, "sample_annotation", |v| {
        v[1].as_object_mut().unwrap().remove("num_lidar_pts");
    });
    let err = NuScenes::open(&dir, VERSION).unwrap_err();
    let msg = err.to_string();
    assert!(matches!(err, DataError::Json { .. }));
    assert!(
        msg.contains("sample_annotation.json")
            && msg.contains("num_lidar_pts")
            && msg.contains("line"),
        "{msg}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn dangling_token_names_record_and_field() {
    let dir = write("nusc_dangling");
    edit_table(&dir, "instance", |v| {
        v[0]["category_token"] = "feedbeef".into()
    });
    let err = NuScenes::open(&dir, VERSION).unwrap_err();
    assert!(
        matches!(
            err,
            DataError::DanglingToken {
                table: "instance",
                field: "category_token",
                ..
            }
        ),
        "{err}"
    );
    assert!(err.to_string().contains("feedbeef"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();

    let dir = write("nusc_dangling_next");
    edit_table(&dir, "sample_annotation", |v| v[0]["next"] = "0bad".into());
    let err = NuScenes::open(&dir, VERSION).unwrap_err().to_string();
    assert!(err.contains("next") && err.contains("0bad"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn looping_next_chain_is_an_error() {
    let dir = write("nusc_loop");
    edit_table(&dir, "sample_annotation", |v| {
        let first = v[0]["token"].clone();
        // Find the last annotation of the first instance and point it back.
        let inst = v[0]["instance_token"].clone();
        let last = v
            .as_array()
            .unwrap()
            .iter()
            .rposition(|a| a["instance_token"] == inst)
            .unwrap();
        v[last]["next"] = first;
    });
    let data = NuScenes::open(&dir, VERSION).unwrap();
    let err = data
        .tracklets("val", Category::Car, 0, None)
        .unwrap_err()
        .to_string();
    assert!(err.contains("loops"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn nan_box_and_bad_rotation_are_rejected() {
    let dir = write("nusc_nan_box");
    edit_table(&dir, "sample_annotation", |v| {
        v[0]["size"][0] = f64::INFINITY.into()
    });
    // serde_json writes a non-finite number as null, which fails to parse.
    assert!(NuScenes::open(&dir, VERSION).is_err());
    std::fs::remove_dir_all(&dir).unwrap();

    let dir = write("nusc_tilted_box");
    edit_table(&dir, "sample_annotation", |v| {
        v[0]["rotation"] = serde_json::json!([0.9, 0.4, 0.0, 0.1])
    });
    let data = NuScenes::open(&dir, VERSION).unwrap();
    let err = data
        .tracklets("val", Category::Car, 0, None)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("sample_annotation record") && err.contains("not a rotation about z"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn missing_table_and_bad_point_file() {
    let dir = write("nusc_missing");
    std::fs::remove_file(dir.join(VERSION).join("ego_pose.json")).unwrap();
    let err = NuScenes::open(&dir, VERSION).unwrap_err();
    assert!(
        matches!(err, DataError::Io { .. }) && err.to_string().contains("ego_pose.json"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();

    let dir = write("nusc_bad_bin");
    let data = NuScenes::open(&dir, VERSION).unwrap();
    let cars = data.tracklets("val", Category::Car, 1, None).unwrap();
    let frame = &cars[0].frames[0];
    let trajtrack::data::CloudSource::NuscenesBin { path, .. } = frame.source() else {
        panic!()
    };
    std::fs::write(path, [0u8; 24]).unwrap();
    let err = frame.cloud().unwrap_err().to_string();
    assert!(err.contains(".pcd.bin") && err.contains("20-byte"), "{err}");
    std::fs::remove_file(path).unwrap();
    let err = frame.cloud().unwrap_err();
    assert!(
        matches!(err, DataError::Io { .. }),
        "a missing .pcd.bin is an error: {err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn writer_rejects_van_and_bad_input() {
    let dir = tempdir("nusc_bad_writer");
    let mut bad = input();
    bad[0].frames[0].boxes[0].category = Category::Van;
    assert!(matches!(
        write_dataset(&dir, VERSION, &bad),
        Err(DataError::UnsupportedCategory { .. })
    ));
    let mut bad = input();
    bad[0].frames[2].timestamp_us = 0;
    assert!(matches!(
        write_dataset(&dir, VERSION, &bad),
        Err(DataError::InvalidInput(_))
    ));
    let mut bad = input();
    bad[0].frames[0].boxes[0].bbox.center.x = f64::NAN;
    assert!(matches!(
        write_dataset(&dir, VERSION, &bad),
        Err(DataError::BadBox { .. })
    ));
    let _ = std::fs::remove_dir_all(&dir);
}
