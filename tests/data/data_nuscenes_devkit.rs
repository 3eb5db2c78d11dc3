//! The nuScenes reader against the official devkit: a dataset made by our
//! writer was loaded with nuscenes-devkit 1.2.0, and TrajTrack's tracklet
//! rules (docs/data-and-metrics.md §3.5, `preload_offset` 10 m) were run there; the fixture
//! `data_nuscenes_devkit.txt` holds the devkit's tokens, boxes and the
//! global-frame points of every frame. Points must match bit for bit.

use glam::DVec3;
use trajtrack::data::nuscenes::{NuScenes, trajtrack_min_points, write_dataset};
use trajtrack::data::{AnnotatedBox, Category, FrameInput, PointCloud, SceneInput};
use trajtrack::geometry::{Box3, Pose};

use crate::data_common;

const FIXTURE: &str = include_str!("data_nuscenes_devkit.txt");

/// The drive the fixture was made from: a slightly tilted sensor, an ego at
/// global-scale coordinates, four objects (a truck missing from frame 2, a
/// pedestrian whose first annotation has 0 points).
/// The sensor quaternion is deliberately a little off unit length.
#[allow(clippy::approx_constant)]
fn drive() -> Vec<SceneInput> {
    let sensor = Pose::from_wxyz([0.94, 0.0, 1.84], [0.7071, -0.002, 0.0015, -0.7071]).unwrap();
    ["scene-0003", "scene-0012", "scene-0004"]
        .iter()
        .enumerate()
        .map(|(s, name)| SceneInput {
            name: name.to_string(),
            frames: (0..5)
                .map(|f| {
                    let ff = f as f64;
                    let yaw = 0.3 + 0.02 * ff;
                    let ego = Pose::from_wxyz(
                        [400.0 + 3.0 * ff, 1100.0 + s as f64, 0.0],
                        [yaw.cos(), 0.0, 0.0, yaw.sin()],
                    )
                    .unwrap();
                    let points = (0..200)
                        .map(|k| {
                            let t = k as f32 * 0.37 + f as f32;
                            [20.0 * t.sin(), 15.0 * t.cos(), (t * 0.3).sin(), k as f32]
                        })
                        .collect();
                    let objects = [
                        (1u32, Category::Car, 10u32),
                        (2, Category::Pedestrian, if f == 0 { 0 } else { 3 }),
                        (3, Category::Bus, 5),
                        (4, Category::Truck, 7),
                    ];
                    let boxes = objects
                        .into_iter()
                        .filter(|(id, _, _)| !(*id == 4 && f == 2))
                        .map(|(id, category, num_lidar_pts)| AnnotatedBox {
                            instance_id: id,
                            category,
                            bbox: Box3::new(
                                DVec3::new(405.0 + ff + id as f64, 1102.0 - id as f64, 0.9),
                                DVec3::new(1.9, 4.5, 1.7),
                                0.4 * id as f64 - 2.0 + 0.01 * ff,
                            ),
                            num_lidar_pts,
                        })
                        .collect();
                    FrameInput {
                        timestamp_us: 1_532_402_927_000_000
                            + 500_000 * f as u64
                            + s as u64 * 100_000_000,
                        points: PointCloud::from_points(points),
                        sensor_to_ego: sensor,
                        ego_to_global: ego,
                        boxes,
                    }
                })
                .collect(),
        })
        .collect()
}

/// Parses "[a, b, c]" at the start of `s`; returns the numbers and the rest.
fn list(s: &str) -> (Vec<f64>, &str) {
    let end = s.find(']').unwrap();
    let v = s[1..end].split(", ").map(|x| x.parse().unwrap()).collect();
    (v, s[end + 1..].trim_start())
}

#[test]
fn tracklets_and_clouds_match_the_devkit() {
    let dir = data_common::tempdir("nusc_devkit");
    write_dataset(&dir, "v1.0-trainval", &drive()).unwrap();
    let data = NuScenes::open(&dir, "v1.0-trainval").unwrap();
    let mut lines = FIXTURE.lines().filter(|l| !l.starts_with('#'));
    let mut frames = 0;
    let queries = [
        ("val", Category::Car),
        ("val", Category::Pedestrian),
        ("val", Category::Truck),
        ("train_track", Category::Bus),
    ];
    for (split, category) in queries {
        let tracklets = data
            .tracklets(split, category, trajtrack_min_points(split), Some(10.0))
            .unwrap();
        for t in &tracklets {
            for f in &t.frames {
                let line = lines.next().expect("fixture has fewer frames");
                let mut head = line.splitn(5, ' ');
                assert_eq!(head.next(), Some(split));
                assert_eq!(head.next(), Some(category.name()));
                assert_eq!(head.next(), Some(t.id.as_str()));
                assert_eq!(head.next(), Some(f.meta.annotation_token.as_str()));
                let (center, rest) = list(head.next().unwrap());
                let (q, rest) = list(rest);
                assert_eq!(f.gt.center.to_array().to_vec(), center);
                let ours = f.gt.quaternion();
                assert!(
                    ours.iter().zip(&q).all(|(a, b)| (a - b).abs() < 1e-15),
                    "{ours:?} vs {q:?}"
                );
                let mut rest = rest.split(' ');
                assert_eq!(rest.next().unwrap().parse::<f64>().unwrap(), f.gt.size.x);
                let n: usize = rest.next().unwrap().parse().unwrap();
                let cloud = f.cloud().unwrap();
                assert_eq!(cloud.len(), n, "{line:.120}");
                let coords: Vec<f32> = rest.map(|x| x.parse::<f64>().unwrap() as f32).collect();
                let ours: Vec<f32> = cloud
                    .points()
                    .iter()
                    .flat_map(|p| [p[0], p[1], p[2]])
                    .collect();
                assert_eq!(ours, coords, "bit-exact global points");
                frames += 1;
            }
        }
    }
    assert!(lines.next().is_none(), "fixture has more frames");
    assert_eq!(frames, 23);
    std::fs::remove_dir_all(&dir).unwrap();
}
