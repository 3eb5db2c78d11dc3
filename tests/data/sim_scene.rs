//! Scene-level checks: determinism, point counts, motion physics and overlaps.

use glam::DVec3;
use parry2d_f64::math::{Isometry, Vector};
use parry2d_f64::shape::Cuboid;
use std::collections::BTreeMap;
use trajtrack::data::{NUSCENES_VALUES_PER_POINT, encode_point_bin};
use trajtrack::geometry::Box3;
use trajtrack::sim::{AgentKind, Difficulty, SensorPreset, SimConfig, SimScene, generate_scene};

fn seed() -> u64 {
    let seed = std::env::var("SIM_TEST_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(2024);
    println!("SIM_TEST_SEED={seed}");
    seed
}

fn config(preset: SensorPreset, frames: usize, seed: u64) -> SimConfig {
    SimConfig {
        preset,
        difficulty: Difficulty::Standard,
        frames,
        seed,
    }
}

/// The points of a scene as raw little-endian bytes (the on-disk payload).
fn point_bytes(scene: &SimScene) -> Vec<u8> {
    let mut out = Vec::new();
    for f in &scene.frames {
        out.extend(encode_point_bin(&f.points, NUSCENES_VALUES_PER_POINT));
    }
    out
}

#[test]
fn same_seed_gives_the_same_scene_and_bytes() {
    let s = seed();
    let a = generate_scene(&config(SensorPreset::Nuscenes, 3, s), 1);
    let b = generate_scene(&config(SensorPreset::Nuscenes, 3, s), 1);
    assert_eq!(point_bytes(&a), point_bytes(&b));
    assert_eq!(a, b);
    let c = generate_scene(&config(SensorPreset::Nuscenes, 3, s), 2);
    assert_ne!(
        point_bytes(&a),
        point_bytes(&c),
        "another scene index must differ"
    );
}

/// Independent recount in the global frame, with the corner test of docs/data-and-metrics.md §1.3
/// (`points_in_box`, inclusive): 0 ≤ i·v ≤ i·i along the three box edges.
fn recount(scene: &SimScene, f: usize, b: &Box3) -> u32 {
    let to_global = scene.sensor_to_global(f);
    let corner = |sx: f64, sy: f64, sz: f64| {
        b.center + b.rotate(DVec3::new(sx * b.size.y, sy * b.size.x, sz * b.size.z) * 0.5)
    };
    let p1 = corner(1.0, 1.0, 1.0);
    let i = corner(-1.0, 1.0, 1.0) - p1;
    let j = corner(1.0, -1.0, 1.0) - p1;
    let k = corner(1.0, 1.0, -1.0) - p1;
    let tol = 1e-6;
    let points = &scene.frames[f].points;
    (0..points.len())
        .filter(|&n| {
            let v = to_global.apply(points.xyz(n)) - p1;
            [i, j, k].iter().all(|e| {
                let d = e.dot(v);
                d >= -tol && d <= e.dot(*e) + tol
            })
        })
        .count() as u32
}

#[test]
fn num_lidar_pts_matches_a_recount() {
    let scene = generate_scene(&config(SensorPreset::Nuscenes, 2, seed()), 0);
    let mut objects = 0;
    let mut with_points = 0;
    for (f, frame) in scene.frames.iter().enumerate() {
        for o in &frame.objects {
            // A point within 1 µm of a face may fall either way between the two frames.
            let n = recount(&scene, f, &o.global_box);
            assert!(
                n.abs_diff(o.num_lidar_pts) <= 1,
                "instance {}: stored {} recount {n}",
                o.instance,
                o.num_lidar_pts
            );
            objects += 1;
            with_points += (o.num_lidar_pts > 0) as usize;
        }
    }
    assert!(
        objects > 10 && with_points > 5,
        "{objects} objects, {with_points} with points"
    );
}

/// Per-category bounds on speed (m/s), acceleration (m/s²) and yaw rate (rad/s).
fn limits(kind: AgentKind) -> (f64, f64, f64) {
    match kind {
        AgentKind::Pedestrian => (2.2, 6.0, 2.1),
        AgentKind::Cyclist => (7.5, 9.0, 1.5),
        _ => (16.5, 9.0, 1.0),
    }
}

#[test]
fn motion_has_no_jumps_beyond_physics() {
    // KITTI's 10 Hz makes the finite differences meaningful.
    let scene = generate_scene(&config(SensorPreset::Kitti, 25, seed()), 3);
    let dt = scene.sensor.frame_dt();
    let mut tracks: BTreeMap<u32, Vec<(usize, AgentKind, Box3)>> = BTreeMap::new();
    for (f, frame) in scene.frames.iter().enumerate() {
        for o in &frame.objects {
            tracks
                .entry(o.instance)
                .or_default()
                .push((f, o.kind, o.global_box));
        }
    }
    let mut checked = 0;
    for (id, track) in &tracks {
        let (v_max, a_max, w_max) = limits(track[0].1);
        for w in track.windows(2) {
            let ((f0, _, a), (f1, _, b)) = (w[0], w[1]);
            assert_eq!(a.size, b.size, "instance {id} changed size");
            let t = (f1 - f0) as f64 * dt;
            let v = (b.center - a.center).truncate().length() / t;
            assert!(
                v <= v_max,
                "instance {id} ({:?}) moved at {v} m/s",
                track[0].1
            );
            let yaw_rate = trajtrack::sim::wrap_angle(b.yaw - a.yaw).abs() / t;
            assert!(
                yaw_rate <= w_max,
                "instance {id} ({:?}) turned at {yaw_rate} rad/s",
                track[0].1
            );
            checked += 1;
        }
        for w in track.windows(3) {
            if w[2].0 - w[0].0 != 2 {
                continue;
            }
            let acc = (w[2].2.center - 2.0 * w[1].2.center + w[0].2.center)
                .truncate()
                .length()
                / (dt * dt);
            assert!(
                acc <= a_max,
                "instance {id} ({:?}) accelerated at {acc} m/s²",
                track[0].1
            );
        }
    }
    assert!(checked > 100, "only {checked} steps checked");
}

#[test]
fn annotated_boxes_never_overlap() {
    let scene = generate_scene(&config(SensorPreset::Kitti, 10, seed()), 4);
    for (f, frame) in scene.frames.iter().enumerate() {
        for (x, a) in frame.objects.iter().enumerate() {
            for b in &frame.objects[x + 1..] {
                // A tractor and its trailer (consecutive ids) are hitched together.
                let hitched = a.kind == AgentKind::Truck
                    && b.kind == AgentKind::Trailer
                    && b.instance == a.instance + 1;
                if hitched {
                    continue;
                }
                let iso = |o: &Box3| Isometry::new(Vector::new(o.center.x, o.center.y), o.yaw);
                let cub = |o: &Box3| Cuboid::new(Vector::new(0.5 * o.size.y, 0.5 * o.size.x));
                let (ba, bb) = (&a.global_box, &b.global_box);
                let hit =
                    parry2d_f64::query::intersection_test(&iso(ba), &cub(ba), &iso(bb), &cub(bb))
                        .unwrap();
                assert!(
                    !hit,
                    "frame {f}: instances {} and {} overlap",
                    a.instance, b.instance
                );
            }
        }
    }
}

#[test]
fn ego_pose_and_calibration_are_consistent() {
    let scene = generate_scene(&config(SensorPreset::Nuscenes, 4, seed()), 5);
    for f in 0..scene.frames.len() {
        // Ground points are about 1.84 m below the sensor, so ~0 m in global z relative to
        // the ego pose (which sits on the ground).
        let ego = scene.frames[f].ego_pose;
        let to_global = scene.sensor_to_global(f);
        let sensor_origin = to_global.apply(DVec3::ZERO);
        assert!((sensor_origin.z - ego.translation.z - 1.84).abs() < 1e-9);
        // Boxes stand on the ground: their bottoms are within bumps of the ego's ground level.
        for o in &scene.frames[f].objects {
            let bottom = o.global_box.center.z - 0.5 * o.global_box.size.z;
            assert!(
                (bottom - ego.translation.z).abs() < 3.0,
                "box bottom {bottom} vs ego z {}",
                ego.translation.z
            );
        }
    }
}

/// The motion-only scene (no sweep) has the scanned scene's world, poses and
/// boxes, frame by frame; its trajectories hold exactly the car and
/// pedestrian boxes, in the global frame (nuScenes) or each frame's sensor
/// frame (KITTI).
#[test]
fn motion_only_scene_has_the_same_boxes_and_trajectories() {
    use trajtrack::data::Category;
    use trajtrack::sim::{OutputFormat, generate_scene_motion, scene_trajectories};
    let s = seed();
    let cfg = config(SensorPreset::Nuscenes, 4, s);
    let scanned = generate_scene(&cfg, 3);
    let motion = generate_scene_motion(&cfg, 3);
    assert_eq!(scanned.frames.len(), motion.frames.len());
    for (a, b) in scanned.frames.iter().zip(&motion.frames) {
        assert_eq!(a.ego_pose, b.ego_pose);
        assert!(b.points.is_empty());
        let boxes = |f: &trajtrack::sim::SimFrame| {
            f.objects
                .iter()
                .map(|o| (o.instance, o.kind, o.global_box))
                .collect::<Vec<_>>()
        };
        assert_eq!(boxes(a), boxes(b));
        assert!(b.objects.iter().all(|o| o.num_lidar_pts == 0));
    }
    let cats = [Category::Car, Category::Pedestrian];
    let wanted = |kind: AgentKind| matches!(kind, AgentKind::Car | AgentKind::Pedestrian);
    let expected: usize = motion
        .frames
        .iter()
        .map(|f| f.objects.iter().filter(|o| wanted(o.kind)).count())
        .sum();
    assert!(expected > 0, "the scene must hold cars or pedestrians");
    for format in [OutputFormat::Nuscenes, OutputFormat::Kitti] {
        let trajectories = scene_trajectories(&motion, format, &cats);
        let total: usize = trajectories.iter().map(|t| t.boxes.len()).sum();
        assert_eq!(total, expected, "{format:?}");
        for t in &trajectories {
            assert!(t.frames.windows(2).all(|w| w[0] < w[1]));
            for (&f, b) in t.frames.iter().zip(&t.boxes) {
                let o = motion.frames[f]
                    .objects
                    .iter()
                    .find(|o| o.instance == t.instance)
                    .expect("annotated in that frame");
                let want = match format {
                    OutputFormat::Nuscenes => o.global_box,
                    OutputFormat::Kitti => motion
                        .sensor_to_global(f)
                        .inverse()
                        .apply_box(&o.global_box)
                        .expect("upright"),
                };
                assert_eq!(*b, want);
            }
        }
    }
}
