//! Reading KITTI tracking tracklets (docs/data-and-metrics.md §4).

use std::path::{Path, PathBuf};

use super::calib::{VeloToCam, parse_calib};
use super::label::{LabelRow, parse_labels};
use crate::data::{Category, CloudSource, DataError, Frame, FrameMeta, Tracklet};

/// The split names [`split_sequences`] tells apart (any other name reads
/// all 21 sequences).
pub const SPLIT_NAMES: [&str; 6] = [
    "train",
    "train_tiny",
    "valid",
    "valid_tiny",
    "test",
    "test_tiny",
];

/// The sequences of a KITTI split string, matched case-insensitively:
/// TRAIN → 0–16 (TINY: 0), VALID → 17–18 (TINY: 18), TEST → 19–20
/// (TINY: 19), anything else → all 21 (docs/data-and-metrics.md §4.3).
pub fn split_sequences(split: &str) -> Vec<u32> {
    let s = split.to_uppercase();
    let tiny = s.contains("TINY");
    if s.contains("TRAIN") {
        if tiny { vec![0] } else { (0..17).collect() }
    } else if s.contains("VALID") {
        if tiny { vec![18] } else { vec![17, 18] }
    } else if s.contains("TEST") {
        if tiny { vec![19] } else { vec![19, 20] }
    } else {
        (0..21).collect()
    }
}

/// A KITTI tracking `training/` folder (holding `velodyne/`, `label_02/`
/// and `calib/`).
#[derive(Clone, Debug)]
pub struct KittiTracking {
    root: PathBuf,
}

impl KittiTracking {
    /// The dataset under `root` (nothing is read yet).
    pub fn new(root: impl Into<PathBuf>) -> Self {
        Self { root: root.into() }
    }

    /// The folder (`training/`).
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// The sequences present: the numbers of the `label_02/SSSS.txt`
    /// files, ascending.
    pub fn sequences(&self) -> Result<Vec<u32>, DataError> {
        let dir = self.root.join("label_02");
        let entries = std::fs::read_dir(&dir).map_err(|e| DataError::io(&dir, e))?;
        let mut out = Vec::new();
        for entry in entries {
            let name = entry.map_err(|e| DataError::io(&dir, e))?.file_name();
            let name = name.to_string_lossy();
            let sequence = name.strip_suffix(".txt").filter(|s| s.len() == 4);
            if let Some(n) = sequence.and_then(|s| s.parse().ok()) {
                out.push(n);
            }
        }
        out.sort_unstable();
        Ok(out)
    }

    /// `label_02/SSSS.txt`.
    pub fn label_path(&self, sequence: u32) -> PathBuf {
        self.root
            .join("label_02")
            .join(format!("{sequence:04}.txt"))
    }

    /// `calib/SSSS.txt`.
    pub fn calib_path(&self, sequence: u32) -> PathBuf {
        self.root.join("calib").join(format!("{sequence:04}.txt"))
    }

    /// `velodyne/SSSS/FFFFFF.bin`.
    pub fn velodyne_path(&self, sequence: u32, frame: u32) -> PathBuf {
        self.root
            .join("velodyne")
            .join(format!("{sequence:04}"))
            .join(format!("{frame:06}.bin"))
    }

    /// The tracklets of `classes` in the sequences of `split` (see
    /// [`split_sequences`]).
    pub fn tracklets(
        &self,
        split: &str,
        classes: &[Category],
        preload_offset: Option<f64>,
    ) -> Result<Vec<Tracklet>, DataError> {
        let mut out = Vec::new();
        for seq in split_sequences(split) {
            out.extend(self.sequence_tracklets(seq, classes, preload_offset)?);
        }
        Ok(out)
    }

    /// The tracklets of one sequence (docs/data-and-metrics.md §4.4): rows whose type is one of
    /// `classes` exactly, grouped by track_id in order of first appearance,
    /// each group sorted by frame. No point filter; frame gaps are kept.
    /// With `preload_offset = Some(o)` each cloud is cropped to ±o m around
    /// its GT (training); the test protocol uses `None`.
    pub fn sequence_tracklets(
        &self,
        sequence: u32,
        classes: &[Category],
        preload_offset: Option<f64>,
    ) -> Result<Vec<Tracklet>, DataError> {
        let label_path = self.label_path(sequence);
        let calib_path = self.calib_path(sequence);
        let labels = read_text(&label_path)?;
        let rows = parse_labels(&labels, &label_path)?;
        let calib = parse_calib(&read_text(&calib_path)?);
        let velo = VeloToCam::from_calib(&calib, &calib_path)?;

        let mut groups: Vec<(i64, Category, Vec<&LabelRow>)> = Vec::new();
        for row in &rows {
            let Some(&cat) = classes
                .iter()
                .find(|c| c.kitti_type() == Some(row.kind.as_str()))
            else {
                continue;
            };
            match groups.iter_mut().find(|(id, _, _)| *id == row.track_id) {
                Some((_, _, g)) => g.push(row),
                None => groups.push((row.track_id, cat, vec![row])),
            }
        }
        let scene = format!("{sequence:04}");
        groups
            .into_iter()
            .map(|(track_id, category, mut group)| {
                group.sort_by_key(|r| r.frame);
                let frames = group
                    .iter()
                    .map(|row| {
                        let gt = velo.label_to_velo(row, &label_path)?;
                        let meta = FrameMeta {
                            scene: scene.clone(),
                            frame_index: row.frame as usize,
                            annotation_token: String::new(),
                            num_lidar_pts: None,
                        };
                        let source = CloudSource::KittiBin(self.velodyne_path(sequence, row.frame));
                        Ok(Frame::new(gt, meta, source, preload_offset))
                    })
                    .collect::<Result<_, DataError>>()?;
                Ok(Tracklet {
                    id: format!("{scene}/{track_id}"),
                    category,
                    frames,
                })
            })
            .collect()
    }
}

/// Reads a UTF-8 text file.
fn read_text(path: &Path) -> Result<String, DataError> {
    std::fs::read_to_string(path).map_err(|e| DataError::io(path, e))
}
