//! Success and precision curves as one PNG: two panels side by side (success over the
//! overlap threshold 0..1, precision over the distance threshold 0..2 m, both 0..100 %)
//! with ticks, a light grid and, below them, one legend row per series.

use super::font::{GLYPH_HEIGHT, draw_text, text_width};
use super::{RenderError, paint, save_png};
use std::path::Path;
use tiny_skia::{Color, PathBuilder, Pixmap, Rect, Stroke, Transform};

/// Width of one panel, pixels.
const PANEL_WIDTH: u32 = 520;
/// Height of one panel (plot area and its margins), pixels.
const PANEL_HEIGHT: u32 = 400;
/// Margins of the plot area inside a panel: left, right, top, bottom.
const MARGIN: [f32; 4] = [64.0, 20.0, 40.0, 60.0];
/// Font scale of all text.
const TEXT_SCALE: u32 = 2;
/// Height of one legend row, pixels.
const LEGEND_ROW: u32 = 24;
/// Space above and below the legend, pixels.
const LEGEND_PAD: u32 = 12;
/// Longest series name shown in the legend, characters.
const NAME_CHARS: usize = 24;

const BACKGROUND: [u8; 3] = [255, 255, 255];
const GRID: [u8; 3] = [225, 225, 230];
const AXIS: [u8; 3] = [60, 60, 70];
const TEXT: [u8; 3] = [30, 30, 35];

/// Series colours, in order (matplotlib's tab10); they repeat after ten series.
const PALETTE: [[u8; 3]; 10] = [
    [31, 119, 180],
    [255, 127, 14],
    [44, 160, 44],
    [214, 39, 40],
    [148, 103, 189],
    [140, 86, 75],
    [227, 119, 194],
    [127, 127, 127],
    [188, 189, 34],
    [23, 190, 207],
];

/// The colour of series `k` (its curves and its legend swatch).
pub fn series_colour(k: usize) -> [u8; 3] {
    PALETTE[k % PALETTE.len()]
}

/// Image size (width, height) in pixels of a plot of `series` series.
pub fn curves_size(series: usize) -> (u32, u32) {
    let legend = 2 * LEGEND_PAD + LEGEND_ROW * series as u32;
    (2 * PANEL_WIDTH, PANEL_HEIGHT + legend)
}

/// One series of a curves plot, in plain numbers.
#[derive(Clone, Debug, PartialEq)]
pub struct CurveSeries {
    /// Its name in the legend.
    pub name: String,
    /// (overlap threshold in 0..1, percent) points of the success curve.
    pub success: Vec<[f64; 2]>,
    /// (distance threshold in 0..2 m, percent) points of the precision curve.
    pub precision: Vec<[f64; 2]>,
    /// The success score the legend prints.
    pub success_score: f64,
    /// The precision score the legend prints.
    pub precision_score: f64,
    /// The frame count the legend prints.
    pub frames: u64,
}

/// One panel: its place in the image and its x axis.
struct Panel {
    title: &'static str,
    x_label: &'static str,
    x_max: f64,
    x_ticks: &'static [f64],
    /// Left edge of the panel, pixels.
    left: f32,
}

impl Panel {
    fn plot_width(&self) -> f32 {
        PANEL_WIDTH as f32 - MARGIN[0] - MARGIN[1]
    }

    fn plot_height(&self) -> f32 {
        PANEL_HEIGHT as f32 - MARGIN[2] - MARGIN[3]
    }

    /// Pixel position of (threshold `x`, `percent`).
    fn to_image(&self, x: f64, percent: f64) -> (f32, f32) {
        let px = self.left + MARGIN[0] + (x / self.x_max) as f32 * self.plot_width();
        let py = MARGIN[2] + (1.0 - percent / 100.0) as f32 * self.plot_height();
        (px, py)
    }
}

const SUCCESS_PANEL: Panel = Panel {
    title: "SUCCESS (%)",
    x_label: "OVERLAP THRESHOLD",
    x_max: 1.0,
    x_ticks: &[0.0, 0.2, 0.4, 0.6, 0.8, 1.0],
    left: 0.0,
};

const PRECISION_PANEL: Panel = Panel {
    title: "PRECISION (%)",
    x_label: "DISTANCE THRESHOLD (M)",
    x_max: 2.0,
    x_ticks: &[0.0, 0.5, 1.0, 1.5, 2.0],
    left: PANEL_WIDTH as f32,
};

const Y_TICKS: [f64; 6] = [0.0, 20.0, 40.0, 60.0, 80.0, 100.0];

/// A tick value as short text: "0", "0.2", "1.5", "100".
fn tick_text(v: f64) -> String {
    let s = format!("{v:.1}");
    s.strip_suffix(".0").map(str::to_string).unwrap_or(s)
}

/// A line segment between two pixel positions.
type Segment = ((f32, f32), (f32, f32));

fn stroke_lines(pixmap: &mut Pixmap, lines: &[Segment], rgb: [u8; 3], width: f32) {
    let mut pb = PathBuilder::new();
    for &(a, b) in lines {
        pb.move_to(a.0, a.1);
        pb.line_to(b.0, b.1);
    }
    if let Some(path) = pb.finish() {
        let stroke = Stroke {
            width,
            ..Stroke::default()
        };
        pixmap.stroke_path(
            &path,
            &paint(rgb, 255),
            &stroke,
            Transform::identity(),
            None,
        );
    }
}

/// Text centred horizontally on `x`.
fn text_centred(pixmap: &mut Pixmap, x: f32, y: f32, text: &str) {
    let w = text_width(text, TEXT_SCALE) as f32;
    draw_text(
        pixmap,
        (x - 0.5 * w) as i64,
        y as i64,
        text,
        TEXT,
        TEXT_SCALE,
    );
}

/// Grid, axes, ticks and labels of `panel`.
fn draw_axes(pixmap: &mut Pixmap, panel: &Panel) {
    let glyph_h = (GLYPH_HEIGHT * TEXT_SCALE) as f32;
    let mut grid = Vec::new();
    let mut ticks = Vec::new();
    for &x in panel.x_ticks {
        let (bottom, top) = (panel.to_image(x, 0.0), panel.to_image(x, 100.0));
        grid.push((bottom, top));
        ticks.push((bottom, (bottom.0, bottom.1 + 5.0)));
        text_centred(pixmap, bottom.0, bottom.1 + 10.0, &tick_text(x));
    }
    for y in Y_TICKS {
        let (left, right) = (panel.to_image(0.0, y), panel.to_image(panel.x_max, y));
        grid.push((left, right));
        ticks.push(((left.0 - 5.0, left.1), left));
        let label = tick_text(y);
        let w = text_width(&label, TEXT_SCALE) as f32;
        let (tx, ty) = (left.0 - 9.0 - w, left.1 - 0.5 * glyph_h);
        draw_text(pixmap, tx as i64, ty as i64, &label, TEXT, TEXT_SCALE);
    }
    stroke_lines(pixmap, &grid, GRID, 1.0);
    let origin = panel.to_image(0.0, 0.0);
    let axes = [
        (origin, panel.to_image(panel.x_max, 0.0)),
        (origin, panel.to_image(0.0, 100.0)),
    ];
    stroke_lines(pixmap, &axes, AXIS, 1.5);
    stroke_lines(pixmap, &ticks, AXIS, 1.5);
    let centre = panel.left + MARGIN[0] + 0.5 * panel.plot_width();
    text_centred(pixmap, centre, 0.5 * (MARGIN[2] - glyph_h), panel.title);
    let label_y = PANEL_HEIGHT as f32 - MARGIN[3] + 12.0 + 1.5 * glyph_h;
    text_centred(pixmap, centre, label_y, panel.x_label);
}

fn draw_curve(pixmap: &mut Pixmap, panel: &Panel, points: &[[f64; 2]], rgb: [u8; 3]) {
    let segments: Vec<_> = points
        .windows(2)
        .map(|w| {
            (
                panel.to_image(w[0][0], w[0][1]),
                panel.to_image(w[1][0], w[1][1]),
            )
        })
        .collect();
    stroke_lines(pixmap, &segments, rgb, 2.0);
}

/// Legend row `k`: a swatch in the series colour, its name, success, precision, frames.
fn draw_legend_row(pixmap: &mut Pixmap, k: usize, series: &CurveSeries) {
    let rgb = series_colour(k);
    let top = (PANEL_HEIGHT + LEGEND_PAD + LEGEND_ROW * k as u32) as f32;
    let glyph_h = (GLYPH_HEIGHT * TEXT_SCALE) as f32;
    let y = top + 0.5 * (LEGEND_ROW as f32 - glyph_h);
    if let Some(rect) = Rect::from_xywh(MARGIN[0], y, 28.0, glyph_h) {
        let mut swatch = paint(rgb, 255);
        swatch.anti_alias = false;
        pixmap.fill_rect(rect, &swatch, Transform::identity(), None);
    }
    let name: String = series.name.chars().take(NAME_CHARS).collect();
    let columns = [
        (MARGIN[0] + 40.0, name),
        (
            MARGIN[0] + 360.0,
            format!("SUCCESS {:.2}", series.success_score),
        ),
        (
            MARGIN[0] + 560.0,
            format!("PRECISION {:.2}", series.precision_score),
        ),
        (MARGIN[0] + 790.0, format!("FRAMES {}", series.frames)),
    ];
    for (x, text) in columns {
        draw_text(pixmap, x as i64, y as i64, &text, TEXT, TEXT_SCALE);
    }
}

/// Renders the success and precision curves of `series` in one image of
/// [`curves_size`]; series `k` is drawn in [`series_colour`]`(k)`. With no
/// series only the axes are drawn.
pub fn render_curves(series: &[CurveSeries]) -> Result<Pixmap, RenderError> {
    let (w, h) = curves_size(series.len());
    if h > 8192 {
        return Err(RenderError::Size(h));
    }
    let mut pixmap = Pixmap::new(w, h).ok_or(RenderError::Size(h))?;
    let [r, g, b] = BACKGROUND;
    pixmap.fill(Color::from_rgba8(r, g, b, 255));
    for panel in [&SUCCESS_PANEL, &PRECISION_PANEL] {
        draw_axes(&mut pixmap, panel);
    }
    for (k, s) in series.iter().enumerate() {
        draw_curve(&mut pixmap, &SUCCESS_PANEL, &s.success, series_colour(k));
        draw_curve(
            &mut pixmap,
            &PRECISION_PANEL,
            &s.precision,
            series_colour(k),
        );
        draw_legend_row(&mut pixmap, k, s);
    }
    Ok(pixmap)
}

/// Writes [`render_curves`]`(series)` as a PNG at `path`.
pub fn curves_png(series: &[CurveSeries], path: &Path) -> Result<(), RenderError> {
    save_png(&render_curves(series)?, path)
}
