//! The typed error of every reader and writer in `data`.

use std::path::PathBuf;

use crate::geometry::GeometryError;

/// What went wrong while reading or writing a dataset. Every variant names
/// the file, and the line or record where there is one.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    /// The file could not be opened, read, created or written.
    #[error("{path}: {source}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A point file whose length is not a whole number of records.
    #[error("{path}: {len} bytes is not a multiple of the {record}-byte point record")]
    BinSize {
        /// The point file.
        path: PathBuf,
        /// Its length in bytes.
        len: usize,
        /// The record size in bytes (16 for KITTI, 20 for nuScenes).
        record: usize,
    },
    /// A malformed line in a KITTI label file.
    #[error("{path}:{line}: {message}")]
    Label {
        /// The label file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong with it.
        message: String,
    },
    /// A KITTI calibration file without a usable `Tr_velo_cam`.
    #[error("{path}: {message}")]
    Calib {
        /// The calibration file.
        path: PathBuf,
        /// What is wrong with it.
        message: String,
    },
    /// A nuScenes table that is not valid JSON or lacks a field; serde's
    /// message gives the line and column.
    #[error("{path}: {source}")]
    Json {
        /// The table file.
        path: PathBuf,
        /// The parse error, with line and column.
        source: serde_json::Error,
    },
    /// A nuScenes record naming a token that its target table does not hold.
    #[error("{table} record {record}: {field} = {token:?} names no {target} record")]
    DanglingToken {
        /// The table of the referring record.
        table: &'static str,
        /// The referring record's token.
        record: String,
        /// The field holding the reference.
        field: &'static str,
        /// The missing token.
        token: String,
        /// The table it should be in.
        target: &'static str,
    },
    /// A record that parses but makes no sense (duplicate token, cycle, …).
    #[error("{table} record {record}: {message}")]
    BadRecord {
        /// The table (or file) of the record.
        table: String,
        /// The record's token, or line.
        record: String,
        /// What is wrong with it.
        message: String,
    },
    /// A box with a NaN/Inf field, a negative size, or a bad rotation.
    #[error("{location}: invalid box: {source}")]
    BadBox {
        /// File and line, or table and record token.
        location: String,
        /// Why the box was rejected.
        source: GeometryError,
    },
    /// A split name the dataset does not define.
    #[error("unknown split {0:?}")]
    UnknownSplit(String),
    /// A folder that holds neither dataset layout.
    #[error(
        "{path}: neither a nuScenes dataroot ({version}/sample.json) nor KITTI tracking (label_02/ or training/label_02/)"
    )]
    UnknownLayout {
        /// The folder.
        path: PathBuf,
        /// The nuScenes version folder looked for.
        version: String,
    },
    /// A KITTI split naming sequences that the folder lacks.
    #[error(
        "{folder}: split {split:?} names sequences that are not present ({}); present: {}; split names that select only present sequences: {} (or a sequence number)",
        listing(.missing),
        listing(.present),
        listing(.selecting)
    )]
    AbsentSequences {
        /// The KITTI `training/` folder.
        folder: PathBuf,
        /// The split asked for.
        split: String,
        /// The split's sequences without a label file.
        missing: Vec<String>,
        /// The sequences with a label file.
        present: Vec<String>,
        /// The split names whose sequences are all present.
        selecting: Vec<String>,
    },
    /// A nuScenes split that holds none of the dataset's scenes.
    #[error(
        "{folder}: split {split:?} holds none of the scenes present ({}); split names that select them: {}",
        listing(.present),
        listing(.selecting)
    )]
    NoSceneInSplit {
        /// The dataroot.
        folder: PathBuf,
        /// The split asked for.
        split: String,
        /// The scenes of the dataset.
        present: Vec<String>,
        /// The split names holding at least one of them.
        selecting: Vec<String>,
    },
    /// A category name trajtrack does not know.
    #[error("unknown category {0:?}")]
    UnknownCategory(String),
    /// A category the target format cannot represent.
    #[error("category {category:?} cannot be written as {format}")]
    UnsupportedCategory {
        /// The format, "KITTI" or "nuScenes".
        format: &'static str,
        /// The category.
        category: crate::data::Category,
    },
    /// Writer input that cannot form a valid dataset.
    #[error("invalid writer input: {0}")]
    InvalidInput(String),
}

/// At most the first 12 of `items`, comma-separated, with the total when
/// some are left out; "none" when empty.
fn listing(items: &[String]) -> String {
    const SHOWN: usize = 12;
    match items.len() {
        0 => "none".to_string(),
        n if n <= SHOWN => items.join(", "),
        n => format!("{}, … ({n} in all)", items[..SHOWN].join(", ")),
    }
}

impl DataError {
    /// An [`DataError::Io`] for `path`.
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io {
            path: path.into(),
            source,
        }
    }
}
