//! Every written dataset reads back through the readers with identical tracklets:
//! nuScenes (global boxes, val / train_track splits by scene name) and KITTI (velodyne-frame
//! boxes, train / test splits by sequence number).

use std::collections::BTreeMap;
use std::path::PathBuf;
use trajtrack::data::{Category, kitti, nuscenes};
use trajtrack::geometry::Box3;
use trajtrack::sim::{
    Difficulty, OutputFormat, SensorPreset, SimConfig, SimScene, generate_scene, scene_input,
    scene_tracklets,
};

/// A fresh, empty directory for one test.
fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("trajtrack-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("create scratch dir");
    dir
}

fn config(preset: SensorPreset, frames: usize) -> SimConfig {
    SimConfig {
        preset,
        difficulty: Difficulty::Standard,
        frames,
        seed: 77,
    }
}

/// Expected tracklets of one scene: instance → boxes in frame order, mapped by `frame_box`.
fn expected(
    scene: &SimScene,
    format: OutputFormat,
    category: Category,
    frame_box: impl Fn(usize, &Box3) -> Box3,
) -> BTreeMap<u32, Vec<Box3>> {
    let mut out: BTreeMap<u32, Vec<Box3>> = BTreeMap::new();
    for (f, frame) in scene.frames.iter().enumerate() {
        for o in &frame.objects {
            if trajtrack::sim::category(o.kind, format) == Some(category) {
                out.entry(o.instance)
                    .or_default()
                    .push(frame_box(f, &o.global_box));
            }
        }
    }
    out
}

fn assert_same_boxes(what: &str, got: &[Box3], want: &[Box3], tol: f64) {
    assert_eq!(got.len(), want.len(), "{what}: frame count");
    for (k, (g, w)) in got.iter().zip(want).enumerate() {
        let yaw = trajtrack::sim::wrap_angle(g.yaw - w.yaw).abs();
        assert!(
            (g.center - w.center).abs().max_element() < tol
                && (g.size - w.size).abs().max_element() < tol
                && yaw < tol,
            "{what} frame {k}: read {g:?}, wrote {w:?}"
        );
    }
}

#[test]
fn nuscenes_round_trip() {
    let root = scratch("sim-nuscenes");
    let cfg = config(SensorPreset::Nuscenes, 3);
    let train_name = nuscenes::split_scenes("train_track").unwrap()[0].to_string();
    let val_name = nuscenes::split_scenes("val").unwrap()[0].to_string();
    let scenes = [generate_scene(&cfg, 0), generate_scene(&cfg, 1)];
    let inputs = [
        scene_input(&scenes[0], train_name, OutputFormat::Nuscenes, None),
        scene_input(&scenes[1], val_name, OutputFormat::Nuscenes, None),
    ];
    nuscenes::write_dataset(&root, "v1.0-trainval", &inputs).expect("write nuScenes");
    let ds = nuscenes::NuScenes::open(&root, "v1.0-trainval").expect("open nuScenes");
    let mut checked = 0;
    for (split, scene) in [("train_track", &scenes[0]), ("val", &scenes[1])] {
        for category in [
            Category::Car,
            Category::Pedestrian,
            Category::Truck,
            Category::Bus,
            Category::Trailer,
        ] {
            let want = expected(scene, OutputFormat::Nuscenes, category, |_, b| *b);
            let got = ds.tracklets(split, category, 0, None).expect("tracklets");
            assert_eq!(got.len(), want.len(), "{split} {category}: tracklet count");
            // Instances are written in order of first appearance; match by first box.
            for t in &got {
                let boxes: Vec<Box3> = t.frames.iter().map(|f| f.gt).collect();
                let w = want
                    .values()
                    .find(|w| (w[0].center - boxes[0].center).length() < 1e-6)
                    .unwrap_or_else(|| panic!("{split} {category}: tracklet {} not written", t.id));
                assert_same_boxes(&format!("{split} {category} {}", t.id), &boxes, w, 1e-9);
                checked += 1;
            }
        }
        // Stored counts and clouds: frame 0 of the first car tracklet.
        if let Some(t) = ds.tracklets(split, Category::Car, 0, None).unwrap().first() {
            let cloud = t.frames[0].cloud().unwrap();
            assert!(cloud.len() > 1000, "cloud of {} points", cloud.len());
        }
    }
    assert!(checked >= 5, "only {checked} tracklets compared");
    // The val filter (first num_lidar_pts ≥ 1) keeps exactly the instances seen at once.
    let val_cars = ds.tracklets("val", Category::Car, 1, None).unwrap();
    let firsts = {
        let mut first: BTreeMap<u32, u32> = BTreeMap::new();
        for frame in &scenes[1].frames {
            for o in frame
                .objects
                .iter()
                .filter(|o| o.kind == trajtrack::sim::AgentKind::Car)
            {
                first.entry(o.instance).or_insert(o.num_lidar_pts);
            }
        }
        first.values().filter(|&&n| n >= 1).count()
    };
    assert_eq!(val_cars.len(), firsts);
    // The in-memory tracklets (the demo's) equal the ones read back, with
    // the same clouds.
    let cats = [Category::Car, Category::Pedestrian];
    let memory = scene_tracklets(&scenes[1], "val-scene", &cats, 1);
    let mut read = Vec::new();
    for c in cats {
        read.extend(ds.tracklets("val", c, 1, None).unwrap());
    }
    assert_eq!(memory.len(), read.len());
    for t in &memory {
        let r = read
            .iter()
            .find(|r| {
                r.category == t.category
                    && (r.frames[0].gt.center - t.frames[0].gt.center).length() < 1e-6
            })
            .unwrap_or_else(|| panic!("{} not read back", t.id));
        let boxes =
            |x: &trajtrack::data::Tracklet| x.frames.iter().map(|f| f.gt).collect::<Vec<_>>();
        assert_same_boxes(&t.id, &boxes(t), &boxes(r), 1e-9);
        let (a, b) = (t.frames[0].cloud().unwrap(), r.frames[0].cloud().unwrap());
        assert_eq!(a.len(), b.len(), "{}: cloud size", t.id);
        let d = (a.xyz(0) - b.xyz(0)).length();
        assert!(d < 1e-3, "{}: first point {d} m apart", t.id);
    }
    std::fs::remove_dir_all(&root).ok();
}

#[test]
fn kitti_round_trip() {
    kitti_round_trip_of(SensorPreset::Kitti, "sim-kitti");
}

/// The nuScenes sensor is turned by −90° in the ego frame: its boxes must still come back
/// right in the velodyne frame of a KITTI dataset.
#[test]
fn kitti_round_trip_with_the_turned_nuscenes_sensor() {
    kitti_round_trip_of(SensorPreset::Nuscenes, "sim-kitti-nu");
}

fn kitti_round_trip_of(preset: SensorPreset, tag: &str) {
    let root = scratch(tag);
    let cfg = config(preset, 4);
    let scene = generate_scene(&cfg, 2);
    let input = scene_input(&scene, "0019".into(), OutputFormat::Kitti, None);
    let options = kitti::KittiWriteOptions {
        first_sequence: 19,
        ..Default::default()
    };
    kitti::write_dataset(&root, std::slice::from_ref(&input), &options).expect("write KITTI");
    let ds = kitti::KittiTracking::new(&root);
    let mut checked = 0;
    for category in [Category::Car, Category::Pedestrian, Category::Cyclist] {
        let to_sensor =
            |f: usize, b: &Box3| scene.sensor_to_global(f).inverse().apply_box(b).unwrap();
        let want = expected(&scene, OutputFormat::Kitti, category, to_sensor);
        let got = ds
            .tracklets("test_tiny", &[category], None)
            .expect("tracklets");
        assert_eq!(got.len(), want.len(), "{category}: tracklet count");
        for t in &got {
            let id: u32 = t.id.rsplit('/').next().unwrap().parse().unwrap();
            let boxes: Vec<Box3> = t.frames.iter().map(|f| f.gt).collect();
            // Labels are text with limited decimals.
            assert_same_boxes(&format!("{category} {}", t.id), &boxes, &want[&id], 2e-3);
            checked += 1;
        }
    }
    assert!(checked >= 3, "only {checked} tracklets compared");
    // Clouds come back as written, in the velodyne frame.
    let t = &ds.tracklets("test_tiny", &[Category::Car], None).unwrap()[0];
    let cloud = t.frames[0].cloud().unwrap();
    assert_eq!(cloud.len(), input.frames[0].points.len());
    std::fs::remove_dir_all(&root).ok();
}

/// Every file under `dir` with its bytes, in path order.
fn files(dir: &std::path::Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push((
                    p.strip_prefix(dir).unwrap().to_path_buf(),
                    std::fs::read(&p).unwrap(),
                ));
            }
        }
    }
    out.sort();
    out
}

#[test]
fn same_seed_writes_the_same_bytes() {
    let cfg = config(SensorPreset::Nuscenes, 2);
    let name = nuscenes::split_scenes("val").unwrap()[1].to_string();
    let write = |tag: &str| {
        let root = scratch(tag);
        let input = scene_input(
            &generate_scene(&cfg, 3),
            name.clone(),
            OutputFormat::Nuscenes,
            None,
        );
        nuscenes::write_dataset(&root, "v1.0-trainval", &[input]).unwrap();
        let out = files(&root);
        std::fs::remove_dir_all(&root).ok();
        out
    };
    let (a, b) = (write("sim-bytes-a"), write("sim-bytes-b"));
    assert!(a.len() > 10, "{} files", a.len());
    assert!(a == b, "two runs with the same seed wrote different files");
}
