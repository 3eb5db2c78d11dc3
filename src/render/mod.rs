//! Bird's-eye-view PNG rendering of point clouds, boxes and trajectories (tiny-skia).
//!
//! Shared by `trajtrack render` (any dataset the readers open) and the simulator. Image x
//! points along world +x and image up along world +y; one view is a square window.

pub mod curves;
pub mod font;

use crate::geometry::Box3;
use glam::{DVec2, DVec3};
use std::path::Path;
use tiny_skia::{Color, Paint, PathBuilder, Pixmap, Stroke, Transform};

/// Errors of the renderer.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    /// The requested image size is zero or too large.
    #[error("invalid image size {0} px (allowed 16..=8192)")]
    Size(u32),
    /// The view window is empty or not finite.
    #[error("invalid view: half extent {0} m")]
    View(f64),
    /// Encoding or writing the PNG failed.
    #[error("writing PNG {path}: {message}")]
    Png {
        /// Output path.
        path: String,
        /// What went wrong.
        message: String,
    },
}

/// A box to draw, with its colour (RGB) and whether to draw it thick.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BevBox {
    /// The box.
    pub bbox: Box3,
    /// Outline colour.
    pub rgb: [u8; 3],
    /// Thick outline (e.g. the tracked object).
    pub highlight: bool,
}

/// A trajectory to draw as a polyline with a dot per sample.
#[derive(Clone, Debug, PartialEq)]
pub struct BevTrack {
    /// Centers in time order.
    pub centers: Vec<DVec2>,
    /// Line colour.
    pub rgb: [u8; 3],
}

/// What to draw. All coordinates share one frame.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BevContent {
    /// Points, coloured by height.
    pub points: Vec<DVec3>,
    /// Boxes.
    pub boxes: Vec<BevBox>,
    /// Trajectories.
    pub tracks: Vec<BevTrack>,
}

/// The window to render: a square of side `2·half_extent` metres around `center`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BevView {
    /// Window center.
    pub center: DVec2,
    /// Half the window side, metres.
    pub half_extent: f64,
    /// Image side, pixels.
    pub pixels: u32,
}

impl BevView {
    fn scale(&self) -> f64 {
        self.pixels as f64 / (2.0 * self.half_extent)
    }

    /// Image coordinates of a world point.
    pub fn to_image(&self, p: DVec2) -> (f32, f32) {
        let s = self.scale();
        let x = (p.x - self.center.x + self.half_extent) * s;
        let y = (self.center.y + self.half_extent - p.y) * s;
        (x as f32, y as f32)
    }
}

/// Colour ramp for heights: blue (low) → green → yellow → red (high), over [z_lo, z_hi].
fn height_colour(z: f64, z_lo: f64, z_hi: f64) -> [u8; 3] {
    let t = ((z - z_lo) / (z_hi - z_lo)).clamp(0.0, 1.0);
    let stops = [
        [40.0, 90.0, 220.0],
        [40.0, 200.0, 120.0],
        [240.0, 220.0, 40.0],
        [240.0, 60.0, 40.0],
    ];
    let x = t * 3.0;
    let i = (x.floor() as usize).min(2);
    let f = x - i as f64;
    let c = |k: usize| (stops[i][k] * (1.0 - f) + stops[i + 1][k] * f) as u8;
    [c(0), c(1), c(2)]
}

/// Renders `content` in `view` onto a dark background with a 10 m grid.
pub fn render_bev(content: &BevContent, view: &BevView) -> Result<Pixmap, RenderError> {
    if !(16..=8192).contains(&view.pixels) {
        return Err(RenderError::Size(view.pixels));
    }
    let valid = view.half_extent.is_finite() && view.half_extent > 0.0 && view.center.is_finite();
    if !valid {
        return Err(RenderError::View(view.half_extent));
    }
    let mut pixmap = Pixmap::new(view.pixels, view.pixels).ok_or(RenderError::Size(view.pixels))?;
    pixmap.fill(Color::from_rgba8(18, 18, 24, 255));
    grid(&mut pixmap, view);
    // Heights relative to the lowest 5 % of points (≈ the ground).
    let mut zs: Vec<f64> = content
        .points
        .iter()
        .map(|p| p.z)
        .filter(|z| z.is_finite())
        .collect();
    zs.sort_by(f64::total_cmp);
    let z_lo = zs.get(zs.len() / 20).copied().unwrap_or(0.0);
    let dot = (view.scale() * 0.15).round().clamp(1.0, 3.0) as i64;
    let n = view.pixels as i64;
    let data = pixmap.data_mut();
    for p in &content.points {
        let (x, y) = view.to_image(DVec2::new(p.x, p.y));
        if !(x.is_finite() && y.is_finite()) {
            continue;
        }
        let rgb = height_colour(p.z, z_lo - 0.2, z_lo + 3.0);
        let (x0, y0) = (x as i64, y as i64);
        for yy in y0..y0 + dot {
            for xx in x0..x0 + dot {
                if (0..n).contains(&xx) && (0..n).contains(&yy) {
                    let o = 4 * (yy * n + xx) as usize;
                    data[o..o + 4].copy_from_slice(&[rgb[0], rgb[1], rgb[2], 255]);
                }
            }
        }
    }
    for track in &content.tracks {
        draw_track(&mut pixmap, view, track);
    }
    for b in &content.boxes {
        draw_box(&mut pixmap, view, b);
    }
    Ok(pixmap)
}

fn paint(rgb: [u8; 3], alpha: u8) -> Paint<'static> {
    let mut p = Paint::default();
    p.set_color_rgba8(rgb[0], rgb[1], rgb[2], alpha);
    p.anti_alias = true;
    p
}

fn grid(pixmap: &mut Pixmap, view: &BevView) {
    let step = 10.0;
    let mut pb = PathBuilder::new();
    let lo = view.center - DVec2::splat(view.half_extent);
    let hi = view.center + DVec2::splat(view.half_extent);
    let mut x = (lo.x / step).ceil() * step;
    while x <= hi.x {
        let (a, b) = (
            view.to_image(DVec2::new(x, lo.y)),
            view.to_image(DVec2::new(x, hi.y)),
        );
        pb.move_to(a.0, a.1);
        pb.line_to(b.0, b.1);
        x += step;
    }
    let mut y = (lo.y / step).ceil() * step;
    while y <= hi.y {
        let (a, b) = (
            view.to_image(DVec2::new(lo.x, y)),
            view.to_image(DVec2::new(hi.x, y)),
        );
        pb.move_to(a.0, a.1);
        pb.line_to(b.0, b.1);
        y += step;
    }
    if let Some(path) = pb.finish() {
        let stroke = Stroke {
            width: 1.0,
            ..Stroke::default()
        };
        pixmap.stroke_path(
            &path,
            &paint([70, 70, 80], 255),
            &stroke,
            Transform::identity(),
            None,
        );
    }
}

fn draw_box(pixmap: &mut Pixmap, view: &BevView, b: &BevBox) {
    let bx = &b.bbox;
    let (hl, hw) = (0.5 * bx.size.y, 0.5 * bx.size.x);
    let corner = |x: f64, y: f64| {
        let r = bx.rotate(DVec3::new(x, y, 0.0));
        view.to_image(DVec2::new(bx.center.x + r.x, bx.center.y + r.y))
    };
    let ring = [
        corner(hl, hw),
        corner(hl, -hw),
        corner(-hl, -hw),
        corner(-hl, hw),
    ];
    let mut pb = PathBuilder::new();
    pb.move_to(ring[0].0, ring[0].1);
    for c in &ring[1..] {
        pb.line_to(c.0, c.1);
    }
    pb.close();
    // Heading tick: from the center to the middle of the front face.
    let (c, f) = (corner(0.0, 0.0), corner(hl, 0.0));
    pb.move_to(c.0, c.1);
    pb.line_to(f.0, f.1);
    if let Some(path) = pb.finish() {
        let stroke = Stroke {
            width: if b.highlight { 3.0 } else { 1.5 },
            ..Stroke::default()
        };
        pixmap.stroke_path(
            &path,
            &paint(b.rgb, 255),
            &stroke,
            Transform::identity(),
            None,
        );
    }
}

fn draw_track(pixmap: &mut Pixmap, view: &BevView, t: &BevTrack) {
    // Consecutive centres on the same pixel add nothing; a track that never
    // leaves its first pixel has no line to stroke (tiny-skia would warn).
    let mut pb = PathBuilder::new();
    let mut last: Option<(f32, f32)> = None;
    let mut moved = false;
    for c in &t.centers {
        let (x, y) = view.to_image(*c);
        match last {
            None => pb.move_to(x, y),
            Some(p) if p == (x, y) => continue,
            Some(_) => {
                pb.line_to(x, y);
                moved = true;
            }
        }
        last = Some((x, y));
    }
    if let Some(path) = pb.finish().filter(|_| moved) {
        let stroke = Stroke {
            width: 2.0,
            ..Stroke::default()
        };
        pixmap.stroke_path(
            &path,
            &paint(t.rgb, 200),
            &stroke,
            Transform::identity(),
            None,
        );
    }
    for c in &t.centers {
        let (x, y) = view.to_image(*c);
        if let Some(circle) = PathBuilder::from_circle(x, y, 2.5) {
            pixmap.fill_path(
                &circle,
                &paint(t.rgb, 255),
                tiny_skia::FillRule::Winding,
                Transform::identity(),
                None,
            );
        }
    }
}

/// Writes `pixmap` as a PNG file.
pub fn save_png(pixmap: &Pixmap, path: &Path) -> Result<(), RenderError> {
    pixmap.save_png(path).map_err(|e| RenderError::Png {
        path: path.display().to_string(),
        message: e.to_string(),
    })
}

/// A distinct outline colour per category name (nuScenes or KITTI spelling).
pub fn category_colour(name: &str) -> [u8; 3] {
    let n = name.to_ascii_lowercase();
    if n.contains("pedestrian") || n.contains("person") {
        [255, 120, 200]
    } else if n.contains("bicycle") || n.contains("cyclist") {
        [120, 255, 255]
    } else if n.contains("trailer") {
        [255, 170, 60]
    } else if n.contains("truck") || n.contains("van") {
        [255, 230, 80]
    } else if n.contains("bus") || n.contains("tram") {
        [180, 130, 255]
    } else {
        [255, 255, 255]
    }
}
