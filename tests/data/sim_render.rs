//! The BEV renderer draws a generated frame into a PNG of the requested size.

use glam::DVec2;
use std::collections::BTreeMap;
use trajtrack::render::{
    BevBox, BevContent, BevTrack, BevView, category_colour, render_bev, save_png,
};
use trajtrack::sim::{AgentKind, Difficulty, SensorPreset, SimConfig, SimScene, generate_scene};

/// Display name of a kind, used to pick its colour.
fn kind_name(kind: AgentKind) -> &'static str {
    match kind {
        AgentKind::Car => "car",
        AgentKind::Truck => "truck",
        AgentKind::Bus => "bus",
        AgentKind::Trailer => "trailer",
        AgentKind::Pedestrian => "pedestrian",
        AgentKind::Cyclist => "bicycle",
    }
}

/// Frame `f` of `scene` in the global frame: its points, its boxes, and the trajectories of
/// its objects over frames `0..=f`.
fn frame_bev(scene: &SimScene, f: usize) -> BevContent {
    let to_global = scene.sensor_to_global(f);
    let frame = &scene.frames[f];
    let points = (0..frame.points.len())
        .map(|i| to_global.apply(frame.points.xyz(i)))
        .collect();
    let boxes = frame
        .objects
        .iter()
        .map(|o| BevBox {
            bbox: o.global_box,
            rgb: category_colour(kind_name(o.kind)),
            highlight: false,
        })
        .collect();
    let mut paths: BTreeMap<u32, (AgentKind, Vec<DVec2>)> = BTreeMap::new();
    for fr in &scene.frames[..=f] {
        for o in &fr.objects {
            paths
                .entry(o.instance)
                .or_insert((o.kind, Vec::new()))
                .1
                .push(o.global_box.center.truncate());
        }
    }
    let mut tracks: Vec<BevTrack> = paths
        .into_values()
        .filter(|(_, c)| c.len() > 1)
        .map(|(kind, centers)| BevTrack {
            centers,
            rgb: category_colour(kind_name(kind)),
        })
        .collect();
    let ego: Vec<DVec2> = scene.frames[..=f]
        .iter()
        .map(|fr| fr.ego_pose.translation.truncate())
        .collect();
    tracks.push(BevTrack {
        centers: ego,
        rgb: [90, 200, 255],
    });
    BevContent {
        points,
        boxes,
        tracks,
    }
}

#[test]
fn renders_a_generated_frame_to_png() {
    let config = SimConfig {
        preset: SensorPreset::Nuscenes,
        difficulty: Difficulty::Standard,
        frames: 4,
        seed: 3,
    };
    let scene = generate_scene(&config, 0);
    let f = 3;
    let content = frame_bev(&scene, f);
    let view = BevView {
        center: scene.frames[f].ego_pose.translation.truncate(),
        half_extent: 50.0,
        pixels: 600,
    };
    let pixmap = render_bev(&content, &view).expect("render");
    assert_eq!((pixmap.width(), pixmap.height()), (600, 600));
    // Points are drawn: many pixels differ from the background and the grid.
    let lit = pixmap
        .pixels()
        .iter()
        .filter(|p| p.green() > 150 || p.red() > 150 || p.blue() > 150)
        .count();
    assert!(lit > 2000, "only {lit} bright pixels");
    let path = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("sim_render_frame.png");
    save_png(&pixmap, &path).expect("write png");
    assert!(std::fs::metadata(&path).expect("png exists").len() > 1000);
    println!("wrote {}", path.display());
}

#[test]
fn rejects_bad_views() {
    let content = trajtrack::render::BevContent::default();
    let bad = BevView {
        center: glam::DVec2::ZERO,
        half_extent: 0.0,
        pixels: 100,
    };
    assert!(render_bev(&content, &bad).is_err());
    let tiny = BevView {
        center: glam::DVec2::ZERO,
        half_extent: 10.0,
        pixels: 2,
    };
    assert!(render_bev(&content, &tiny).is_err());
}
