//! Helpers shared by the data tests: a fresh temp folder and a small
//! synthetic drive to feed the writers.

// Each test crate uses only some of these helpers.
#![allow(dead_code)]

use std::path::PathBuf;

use glam::DVec3;
use trajtrack::data::{AnnotatedBox, Category, FrameInput, PointCloud, SceneInput};
use trajtrack::geometry::{Box3, Pose};

/// An empty folder under the system temp dir, unique to this process.
pub fn tempdir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("trajtrack-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// Scenes named `names`, four frames each. The sensor sits 1.7 m up with a
/// small yaw on an ego that moves and turns. Objects: instance 7 (`Car`, in
/// every frame), 2 (`Pedestrian`, missing from frame 1, first
/// num_lidar_pts 0), 9 (`third`).
pub fn scenes(names: &[&str], third: Category) -> Vec<SceneInput> {
    let sensor = Pose::from_yaw(DVec3::new(0.9, 0.1, 1.7), 0.03);
    names
        .iter()
        .enumerate()
        .map(|(s, name)| SceneInput {
            name: name.to_string(),
            frames: (0..4)
                .map(|f| {
                    let ff = f as f64;
                    let ego = Pose::from_yaw(DVec3::new(2.0 * ff, 0.5 * s as f64, 0.0), 0.1 * ff);
                    let points = PointCloud::from_points(vec![
                        [1.0 + f as f32, 2.0, 0.5, 0.25],
                        [-3.0, 4.5, -1.0, 0.75],
                        [20.0, -30.0, 2.0, 0.5],
                        [f32::NAN, 0.0, 0.0, 0.0],
                    ]);
                    let mut boxes = vec![AnnotatedBox {
                        instance_id: 7,
                        category: Category::Car,
                        bbox: Box3::new(
                            DVec3::new(10.0 + ff, 3.0, 0.8),
                            DVec3::new(1.8, 4.5, 1.6),
                            0.2 + 0.05 * ff,
                        ),
                        num_lidar_pts: 30,
                    }];
                    if f != 1 {
                        boxes.push(AnnotatedBox {
                            instance_id: 2,
                            category: Category::Pedestrian,
                            bbox: Box3::new(
                                DVec3::new(5.0, -2.0, 0.9),
                                DVec3::new(0.6, 0.7, 1.8),
                                -2.9,
                            ),
                            num_lidar_pts: if f == 0 { 0 } else { 4 },
                        });
                    }
                    boxes.push(AnnotatedBox {
                        instance_id: 9,
                        category: third,
                        bbox: Box3::new(DVec3::new(-8.0, 1.0, 1.0), DVec3::new(2.0, 5.0, 2.2), 3.0),
                        num_lidar_pts: 12,
                    });
                    FrameInput {
                        timestamp_us: 1_000_000 + 500_000 * f,
                        points,
                        sensor_to_ego: sensor,
                        ego_to_global: ego,
                        boxes,
                    }
                })
                .collect(),
        })
        .collect()
}
