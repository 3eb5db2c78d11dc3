//! Opening a dataset folder whatever its layout: a nuScenes dataroot, a
//! KITTI tracking `training/` folder or the folder holding it. The split
//! read by default is the validation split named in the
//! [`SIM_MANIFEST`] that `trajtrack simulate` writes, else the format's
//! evaluation split; a split naming data that is not there is a
//! [`DataError`] listing what is there and which split names select it.

use std::collections::BTreeSet;
use std::path::Path;

use serde::Deserialize;

use crate::data::kitti::{self, KittiTracking, split_sequences};
use crate::data::nuscenes::{self, NuScenes, split_scenes};
use crate::data::{Category, DataError, Tracklet};
use crate::options::option_values;

/// The manifest `trajtrack simulate` writes at the top of its output.
pub const SIM_MANIFEST: &str = "trajtrack-sim.json";

/// A dataset layout.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DatasetFormat {
    /// KITTI tracking (`label_02/`, `calib/`, `velodyne/`).
    Kitti,
    /// nuScenes v1.0 (`<version>/*.json`, `samples/LIDAR_TOP/`).
    Nuscenes,
}

option_values!(DatasetFormat, "dataset format", {
    Kitti => "kitti",
    Nuscenes => "nuscenes",
});

impl DatasetFormat {
    /// "KITTI" or "nuScenes".
    pub fn name(&self) -> &'static str {
        match self {
            DatasetFormat::Kitti => "KITTI",
            DatasetFormat::Nuscenes => "nuScenes",
        }
    }

    /// The split the single-object-tracking protocol evaluates: nuScenes
    /// `val`, KITTI `test` (sequences 19–20).
    fn eval_split(&self) -> &'static str {
        match self {
            DatasetFormat::Kitti => "test",
            DatasetFormat::Nuscenes => "val",
        }
    }

    /// The categories of the format's published tables.
    pub fn eval_categories(&self) -> &'static [Category] {
        match self {
            DatasetFormat::Kitti => &Category::KITTI_ALL,
            DatasetFormat::Nuscenes => &Category::NUSCENES_EVAL,
        }
    }
}

/// The reader behind a [`Dataset`].
#[derive(Clone, Debug)]
enum Reader {
    Kitti(KittiTracking),
    Nuscenes(NuScenes),
}

/// An opened dataset: its reader and the split it reads by default.
#[derive(Clone, Debug)]
pub struct Dataset {
    reader: Reader,
    default_split: String,
}

/// The parts of a [`SIM_MANIFEST`] the opener reads.
#[derive(Deserialize)]
struct Manifest {
    format: String,
    splits: ManifestSplits,
}

#[derive(Deserialize)]
struct ManifestSplits {
    val: ManifestSplit,
}

#[derive(Deserialize)]
struct ManifestSplit {
    reader_split: Option<String>,
}

impl Dataset {
    /// Opens the dataset at `path`: with `format` `None` the layout is
    /// detected (`<version>/sample.json` for nuScenes; `label_02/` or
    /// `training/label_02/` for KITTI, so both folder levels open). Only
    /// nuScenes reads anything now (its tables, once).
    pub fn open(
        path: &Path,
        format: Option<DatasetFormat>,
        version: &str,
    ) -> Result<Self, DataError> {
        let kitti_training = || {
            let inner = path.join("training");
            if inner.join("label_02").is_dir() {
                inner
            } else {
                path.to_path_buf()
            }
        };
        let format = match format {
            Some(f) => f,
            None if path.join(version).join("sample.json").is_file() => DatasetFormat::Nuscenes,
            None if kitti_training().join("label_02").is_dir() => DatasetFormat::Kitti,
            None => {
                return Err(DataError::UnknownLayout {
                    path: path.to_path_buf(),
                    version: version.to_string(),
                });
            }
        };
        let (reader, top) = match format {
            DatasetFormat::Kitti => {
                let training = kitti_training();
                let top = training.parent().map(Path::to_path_buf);
                (Reader::Kitti(KittiTracking::new(training)), top)
            }
            DatasetFormat::Nuscenes => (
                Reader::Nuscenes(NuScenes::open(path, version)?),
                Some(path.to_path_buf()),
            ),
        };
        let manifest = match top {
            Some(top) => manifest_split(&top.join(SIM_MANIFEST), format)?,
            None => None,
        };
        Ok(Self {
            reader,
            default_split: manifest.unwrap_or_else(|| format.eval_split().to_string()),
        })
    }

    /// The layout.
    pub fn format(&self) -> DatasetFormat {
        match self.reader {
            Reader::Kitti(_) => DatasetFormat::Kitti,
            Reader::Nuscenes(_) => DatasetFormat::Nuscenes,
        }
    }

    /// The folder read: the nuScenes dataroot or the KITTI `training/`.
    pub fn folder(&self) -> &Path {
        match &self.reader {
            Reader::Kitti(k) => k.root(),
            Reader::Nuscenes(n) => n.root(),
        }
    }

    /// The split read when none is asked for: the validation split of the
    /// [`SIM_MANIFEST`] next to the data, else the format's evaluation split
    /// (nuScenes `val`, KITTI `test`).
    pub fn default_split(&self) -> &str {
        &self.default_split
    }

    /// The tracklets of `categories` (those the format has) in `split`
    /// (KITTI: a split name of [`split_sequences`] or a bare sequence
    /// number such as `19`), clouds as stored and not cropped. nuScenes
    /// keeps tracklets whose first annotation has at least `min_points`
    /// lidar points (KITTI has no such count). A KITTI split naming an
    /// absent sequence, or a nuScenes split holding none of the scenes,
    /// is an error listing what is present.
    pub fn tracklets(
        &self,
        split: &str,
        categories: &[Category],
        min_points: i64,
    ) -> Result<Vec<Tracklet>, DataError> {
        match &self.reader {
            Reader::Kitti(ds) => {
                let classes: Vec<Category> = categories
                    .iter()
                    .copied()
                    .filter(|c| c.kitti_type().is_some())
                    .collect();
                match split.parse::<u32>() {
                    Ok(sequence) => {
                        check_sequences(ds, split, &[sequence])?;
                        ds.sequence_tracklets(sequence, &classes, None)
                    }
                    Err(_) => {
                        check_sequences(ds, split, &split_sequences(split))?;
                        ds.tracklets(split, &classes, None)
                    }
                }
            }
            Reader::Nuscenes(ds) => {
                check_scenes(ds, split)?;
                let mut out = Vec::new();
                for &c in categories.iter().filter(|c| !c.nuscenes_names().is_empty()) {
                    out.extend(ds.tracklets(split, c, min_points, None)?);
                }
                Ok(out)
            }
        }
    }
}

/// The validation split named in the manifest at `path`, when there is
/// one for `format`.
fn manifest_split(path: &Path, format: DatasetFormat) -> Result<Option<String>, DataError> {
    let text = match std::fs::read_to_string(path) {
        Ok(text) => text,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(DataError::io(path, e)),
    };
    let manifest: Manifest = serde_json::from_str(&text).map_err(|source| DataError::Json {
        path: path.to_path_buf(),
        source,
    })?;
    let same_format = manifest.format.eq_ignore_ascii_case(format.name());
    Ok(manifest.splits.val.reader_split.filter(|_| same_format))
}

/// Fails when a sequence of `wanted` has no label file.
fn check_sequences(ds: &KittiTracking, split: &str, wanted: &[u32]) -> Result<(), DataError> {
    let present: BTreeSet<u32> = ds.sequences()?.into_iter().collect();
    let missing: Vec<u32> = wanted
        .iter()
        .copied()
        .filter(|s| !present.contains(s))
        .collect();
    if missing.is_empty() {
        return Ok(());
    }
    let name = |s: &u32| format!("{s:04}");
    let selecting = kitti::SPLIT_NAMES
        .iter()
        .filter(|n| split_sequences(n).iter().all(|s| present.contains(s)))
        .map(|n| n.to_string())
        .collect();
    Err(DataError::AbsentSequences {
        folder: ds.root().to_path_buf(),
        split: split.to_string(),
        missing: missing.iter().map(name).collect(),
        present: present.iter().map(name).collect(),
        selecting,
    })
}

/// Fails when `split` is unknown or holds none of the dataset's scenes.
fn check_scenes(ds: &NuScenes, split: &str) -> Result<(), DataError> {
    let present: BTreeSet<&str> = ds
        .index()
        .sample_scene
        .values()
        .map(String::as_str)
        .collect();
    let holds_one = |name: &str| -> Result<bool, DataError> {
        Ok(split_scenes(name)?.iter().any(|s| present.contains(s)))
    };
    if holds_one(split)? {
        return Ok(());
    }
    let mut selecting = Vec::new();
    for name in nuscenes::SPLIT_NAMES {
        if holds_one(name)? {
            selecting.push(name.to_string());
        }
    }
    Err(DataError::NoSceneInSplit {
        folder: ds.root().to_path_buf(),
        split: split.to_string(),
        present: present.iter().map(|s| s.to_string()).collect(),
        selecting,
    })
}
