//! The dataset options `eval` and `render` share, and the opening of the
//! dataset they name ([`trajtrack::data::Dataset`]).

use std::path::Path;
use trajtrack::data::{DataError, Dataset, DatasetFormat};

/// Dataset layout on the command line.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum FormatArg {
    /// Detect from the folder.
    Auto,
    /// KITTI tracking (`training/` or the folder holding it).
    Kitti,
    /// nuScenes v1.0 dataroot (`<version>/*.json`, `samples/LIDAR_TOP/`).
    Nuscenes,
}

/// Layout, version and split of the dataset a command reads.
#[derive(clap::Args)]
pub struct DatasetArgs {
    /// Dataset layout.
    #[arg(long, value_enum, default_value_t = FormatArg::Auto)]
    format: FormatArg,
    /// nuScenes version folder.
    #[arg(long, default_value = "v1.0-trainval")]
    version: String,
    /// Split: nuScenes `val`/`train_track`/…; KITTI `test`/`test_tiny`/`valid`/`train`/…
    /// or a sequence number such as 19 (default: the validation split named in
    /// `trajtrack-sim.json`, else nuScenes `val`, KITTI `test`).
    #[arg(long)]
    split: Option<String>,
}

impl DatasetArgs {
    /// Opens the dataset at `path` (either KITTI folder level); returns it
    /// with the split to read.
    pub fn open(&self, path: &Path) -> Result<(Dataset, String), DataError> {
        let format = match self.format {
            FormatArg::Auto => None,
            FormatArg::Kitti => Some(DatasetFormat::Kitti),
            FormatArg::Nuscenes => Some(DatasetFormat::Nuscenes),
        };
        let dataset = Dataset::open(path, format, &self.version)?;
        let split = self
            .split
            .clone()
            .unwrap_or_else(|| dataset.default_split().to_string());
        Ok((dataset, split))
    }
}
