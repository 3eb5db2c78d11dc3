//! KITTI tracking `label_02/SSSS.txt` rows (docs/data-and-metrics.md §4.1).

use std::path::Path;

use crate::data::DataError;

/// Number of space-separated columns of a label line.
pub const LABEL_COLUMNS: usize = 17;

/// One label row, in camera coordinates.
#[derive(Clone, Debug, PartialEq)]
pub struct LabelRow {
    /// 1-based line in the file, for error messages.
    pub line: usize,
    /// Frame number.
    pub frame: u32,
    /// Track id (−1 for DontCare).
    pub track_id: i64,
    /// Object type (`Car`, `Van`, `Pedestrian`, `Cyclist`, `DontCare`, …).
    pub kind: String,
    /// truncated, occluded, alpha.
    pub truncated: f64,
    /// Occlusion state.
    pub occluded: f64,
    /// Observation angle.
    pub alpha: f64,
    /// 2-D box left, top, right, bottom (pixels).
    pub bbox_2d: [f64; 4],
    /// Box height (m).
    pub height: f64,
    /// Box width (m).
    pub width: f64,
    /// Box length (m).
    pub length: f64,
    /// Bottom center (x, y, z) in camera coordinates (x right, y down, z forward).
    pub location: [f64; 3],
    /// Rotation about the camera y axis.
    pub rotation_y: f64,
}

/// Column names, for error messages.
const NAMES: [&str; LABEL_COLUMNS] = [
    "frame",
    "track_id",
    "type",
    "truncated",
    "occluded",
    "alpha",
    "bbox_left",
    "bbox_top",
    "bbox_right",
    "bbox_bottom",
    "height",
    "width",
    "length",
    "x",
    "y",
    "z",
    "rotation_y",
];

/// Parses a whole label file. Blank lines are skipped; every other line
/// must have exactly 17 whitespace-separated columns with numeric values
/// where numbers belong. `path` only names the file in errors.
pub fn parse_labels(text: &str, path: &Path) -> Result<Vec<LabelRow>, DataError> {
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| parse_label_line(l, i + 1, path))
        .collect()
}

/// Parses one label line (`line` is its 1-based number, for errors).
pub fn parse_label_line(text: &str, line: usize, path: &Path) -> Result<LabelRow, DataError> {
    let err = |message: String| DataError::Label {
        path: path.to_path_buf(),
        line,
        message,
    };
    let cols: Vec<&str> = text.split_whitespace().collect();
    if cols.len() != LABEL_COLUMNS {
        return Err(err(format!(
            "expected {LABEL_COLUMNS} columns, found {}",
            cols.len()
        )));
    }
    let num = |i: usize| -> Result<f64, DataError> {
        cols[i].parse::<f64>().map_err(|_| {
            err(format!(
                "column {} is not a number: {:?}",
                NAMES[i], cols[i]
            ))
        })
    };
    let frame = cols[0]
        .parse::<u32>()
        .map_err(|_| err(format!("frame is not a frame number: {:?}", cols[0])))?;
    let track_id = cols[1]
        .parse::<i64>()
        .map_err(|_| err(format!("track_id is not an integer: {:?}", cols[1])))?;
    Ok(LabelRow {
        line,
        frame,
        track_id,
        kind: cols[2].to_string(),
        truncated: num(3)?,
        occluded: num(4)?,
        alpha: num(5)?,
        bbox_2d: [num(6)?, num(7)?, num(8)?, num(9)?],
        height: num(10)?,
        width: num(11)?,
        length: num(12)?,
        location: [num(13)?, num(14)?, num(15)?],
        rotation_y: num(16)?,
    })
}

/// Formats a row as a label line (shortest round-trip float formatting).
pub fn format_label_line(row: &LabelRow) -> String {
    let [l, t, r, b] = row.bbox_2d;
    let [x, y, z] = row.location;
    format!(
        "{} {} {} {} {} {} {l} {t} {r} {b} {} {} {} {x} {y} {z} {}",
        row.frame,
        row.track_id,
        row.kind,
        row.truncated,
        row.occluded,
        row.alpha,
        row.height,
        row.width,
        row.length,
        row.rotation_y
    )
}
