//! The official nuScenes scene splits (devkit `nuscenes/utils/splits.py`),
//! embedded from `nuscenes_splits.txt`.

use std::collections::HashMap;
use std::sync::OnceLock;

use crate::data::DataError;

/// `<split> <scene-name>` lines of the devkit lists.
const SPLITS_TEXT: &str = include_str!("../nuscenes_splits.txt");

/// The split names that can be asked for. `train` is `train_detect` +
/// `train_track`.
pub const SPLIT_NAMES: [&str; 7] = [
    "train",
    "val",
    "test",
    "train_detect",
    "train_track",
    "mini_train",
    "mini_val",
];

/// Split name → scene names, built once from the embedded text.
fn table() -> &'static HashMap<&'static str, Vec<&'static str>> {
    static TABLE: OnceLock<HashMap<&'static str, Vec<&'static str>>> = OnceLock::new();
    TABLE.get_or_init(|| {
        let mut map: HashMap<&str, Vec<&str>> = HashMap::new();
        let rows = SPLITS_TEXT
            .lines()
            .filter(|l| !l.starts_with('#'))
            .filter_map(|l| l.split_once(' '));
        for (split, scene) in rows {
            map.entry(split).or_default().push(scene);
            if split == "train_detect" || split == "train_track" {
                map.entry("train").or_default().push(scene);
            }
        }
        map
    })
}

/// The scene names of a split (one of [`SPLIT_NAMES`]).
pub fn split_scenes(split: &str) -> Result<&'static [&'static str], DataError> {
    table()
        .get(split)
        .map(Vec::as_slice)
        .ok_or_else(|| DataError::UnknownSplit(split.to_string()))
}

/// TrajTrack's first-frame point filter: 1 for `val`, else 0 (docs/data-and-metrics.md §3.5).
pub fn trajtrack_min_points(split: &str) -> i64 {
    if split == "val" { 1 } else { 0 }
}
