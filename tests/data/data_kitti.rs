//! KITTI tracking: the docs/data-and-metrics.md §8.8 conversion, parsers, splits, and a
//! writer → reader round trip.

use std::f64::consts::{PI, TAU};
use std::path::Path;

use glam::DVec3;
use trajtrack::data::kitti::{
    IDEAL_TR_VELO_CAM, KittiTracking, KittiWriteOptions, VeloToCam, parse_calib, parse_label_line,
    parse_labels, split_sequences, write_dataset,
};
use trajtrack::data::{Category, CloudSource, SceneInput};

use crate::data_common;
use data_common::{scenes, tempdir};

fn angle_diff(a: f64, b: f64) -> f64 {
    ((a - b + PI).rem_euclid(TAU) - PI).abs()
}

#[test]
fn spec_vector_8_camera_to_velodyne() {
    let path = Path::new("label.txt");
    let row = parse_label_line("0 1 Car 0 0 -10 0 0 0 0 1.5 1.6 4 2 1.7 15 0.3", 1, path).unwrap();
    let velo = VeloToCam::from_rows(&IDEAL_TR_VELO_CAM, path).unwrap();
    let b = velo.label_to_velo(&row, path).unwrap();
    assert!(
        b.center.distance(DVec3::new(15.27, -2.0, -1.03)) < 1e-12,
        "{:?}",
        b.center
    );
    assert_eq!(b.size, DVec3::new(1.6, 4.0, 1.5));
    assert!((b.yaw - -1.8707963267948966).abs() < 1e-12);
    let q = b.quaternion();
    assert!(
        (q[0] - 0.593498).abs() < 1e-6 && (q[3] - -0.804835).abs() < 1e-6,
        "{q:?}"
    );
    // And back.
    let (loc, ry) = velo.velo_to_label(&b);
    assert!(DVec3::from_array(loc).distance(DVec3::new(2.0, 1.7, 15.0)) < 1e-12);
    assert!((ry - 0.3).abs() < 1e-12);
}

#[test]
fn calib_drops_r_rect_and_non_3x4_lines() {
    let text = "P0: 1 0 0 0 0 1 0 0 0 0 1 0\nR_rect 1 0 0 0 1 0 0 0 1\n\nTr_velo_cam 0 -1 0 0 0 0 -1 -0.08 1 0 0 -0.27\ndate: 2011-09-26\nTr_imu_velo 1 0 0 0 0 1 0 0 0 0 1 x\n";
    let calib = parse_calib(text);
    let keys: Vec<&str> = calib.entries.iter().map(|(k, _)| k.as_str()).collect();
    assert_eq!(keys, vec!["P0:", "Tr_velo_cam"]);
    assert_eq!(calib.get("Tr_velo_cam"), Some(&IDEAL_TR_VELO_CAM));
    let err = VeloToCam::from_calib(&parse_calib("P0: 1 2 3\n"), Path::new("calib/0000.txt"))
        .unwrap_err();
    assert!(err.to_string().contains("calib/0000.txt"), "{err}");
    let singular = [0.0; 12];
    assert!(VeloToCam::from_rows(&singular, Path::new("c")).is_err());
}

#[test]
fn label_errors_name_file_and_line() {
    let path = Path::new("label_02/0003.txt");
    let good = "0 1 Car 0 0 -10 0 0 0 0 1.5 1.6 4 2 1.7 15 0.3";
    let text = format!("{good}\n\n{good}\n0 1 Car 0 0 -10 0 0 0 0 1.5 abc 4 2 1.7 15 0.3\n");
    let err = parse_labels(&text, path).unwrap_err().to_string();
    assert!(
        err.contains("label_02/0003.txt:4") && err.contains("width"),
        "{err}"
    );
    let err = parse_labels("0 1 Car 0 0\n", path).unwrap_err().to_string();
    assert!(err.contains(":1") && err.contains("17 columns"), "{err}");
    let err = parse_labels("x 1 Car 0 0 -10 0 0 0 0 1.5 1.6 4 2 1.7 15 0.3", path).unwrap_err();
    assert!(err.to_string().contains("frame"), "{err}");
    // A NaN box is parsed but rejected at conversion, with the line.
    let rows = parse_labels("0 1 Car 0 0 -10 0 0 0 0 nan 1.6 4 2 1.7 15 0.3", path).unwrap();
    let velo = VeloToCam::from_rows(&IDEAL_TR_VELO_CAM, path).unwrap();
    let err = velo.label_to_velo(&rows[0], path).unwrap_err().to_string();
    assert!(
        err.contains("0003.txt:1") && err.contains("non-finite"),
        "{err}"
    );
}

#[test]
fn splits_follow_the_reference_order() {
    assert_eq!(split_sequences("Train"), (0..17).collect::<Vec<_>>());
    assert_eq!(split_sequences("TRAIN_TINY"), vec![0]);
    assert_eq!(split_sequences("valid"), vec![17, 18]);
    assert_eq!(split_sequences("tiny_valid"), vec![18]);
    assert_eq!(split_sequences("Test"), vec![19, 20]);
    assert_eq!(split_sequences("testtiny"), vec![19]);
    assert_eq!(split_sequences("all").len(), 21);
}

fn input() -> Vec<SceneInput> {
    scenes(&["seq-a", "seq-b"], Category::Van)
}

#[test]
fn writer_reader_round_trip() {
    let dir = tempdir("kitti_round_trip");
    let input = input();
    let options = KittiWriteOptions {
        first_sequence: 19,
        ..Default::default()
    };
    write_dataset(&dir, &input, &options).unwrap();
    let data = KittiTracking::new(&dir);
    let cars = data.tracklets("test", &[Category::Car], None).unwrap();
    assert_eq!(cars.len(), 2);
    let all = data.tracklets("Test", &Category::KITTI_ALL, None).unwrap();
    // Per sequence, in first-appearance order: car 7, pedestrian 2, van 9.
    let ids: Vec<&str> = all.iter().map(|t| t.id.as_str()).collect();
    assert_eq!(
        ids,
        vec!["0019/7", "0019/2", "0019/9", "0020/7", "0020/2", "0020/9"]
    );
    let ped = &all[1];
    assert_eq!(ped.category, Category::Pedestrian);
    let frames: Vec<usize> = ped.frames.iter().map(|f| f.meta.frame_index).collect();
    assert_eq!(frames, vec![0, 2, 3], "frame gap kept");

    for (s, scene) in input.iter().enumerate() {
        for (k, want_id) in [7u32, 2, 9].into_iter().enumerate() {
            let t = &all[3 * s + k];
            let mut frames = t.frames.iter();
            for (f, frame) in scene.frames.iter().enumerate() {
                let Some(want) = frame.boxes.iter().find(|b| b.instance_id == want_id) else {
                    continue;
                };
                let got = frames.next().unwrap();
                let expect = frame
                    .sensor_to_global()
                    .inverse()
                    .apply_box(&want.bbox)
                    .unwrap();
                assert_eq!(got.meta.frame_index, f);
                assert!(
                    got.gt.center.distance(expect.center) < 1e-9,
                    "{:?} vs {:?}",
                    got.gt,
                    expect
                );
                assert!((got.gt.size - expect.size).length() < 1e-12);
                assert!(angle_diff(got.gt.yaw, expect.yaw) < 1e-9);
                let cloud = got.cloud().unwrap();
                assert_eq!(cloud.points(), frame.points.points());
                assert!(matches!(got.source(), CloudSource::KittiBin(_)));
            }
        }
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn missing_velodyne_file_gives_one_zero_point() {
    let dir = tempdir("kitti_missing_bin");
    write_dataset(&dir, &input()[..1], &KittiWriteOptions::default()).unwrap();
    let data = KittiTracking::new(&dir);
    std::fs::remove_file(data.velodyne_path(0, 2)).unwrap();
    let t = data.sequence_tracklets(0, &[Category::Car], None).unwrap();
    let cloud = t[0].frames[2].cloud().unwrap();
    assert_eq!(cloud.points(), &[[0.0f32; 4]]);
    // A truncated .bin is an error naming the file.
    std::fs::write(data.velodyne_path(0, 3), [0u8; 17]).unwrap();
    let err = t[0].frames[3].cloud().unwrap_err().to_string();
    assert!(
        err.contains("000003.bin") && err.contains("17 bytes"),
        "{err}"
    );
    // A missing label file is an error naming it.
    let err = data
        .sequence_tracklets(5, &[Category::Car], None)
        .unwrap_err()
        .to_string();
    assert!(err.contains("0005.txt"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn writer_rejects_classes_kitti_lacks() {
    let dir = tempdir("kitti_bad_class");
    let mut input = input();
    input[0].frames[0].boxes[0].category = Category::Bus;
    let err = write_dataset(&dir, &input, &KittiWriteOptions::default()).unwrap_err();
    assert!(err.to_string().contains("Bus"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
