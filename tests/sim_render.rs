//! The BEV renderer draws a generated frame into a PNG of the requested size.

use trajtrack::render::{BevView, render_bev, save_png};
use trajtrack::sim::{Difficulty, SensorPreset, SimConfig, frame_bev, generate_scene};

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
