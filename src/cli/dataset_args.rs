//! The dataset options `eval` and `render` share, and the opening of the
//! dataset they name ([`trajtrack::data::Dataset`]).

use clap::builder::{PossibleValuesParser, TypedValueParser};
use std::path::Path;
use trajtrack::data::{DataError, Dataset, DatasetFormat};
use trajtrack::options::OptionValue;

/// `--format`: `auto` (detect from the folder, `None`) or a
/// [`DatasetFormat`] by name.
fn format_parser() -> impl TypedValueParser<Value = Option<DatasetFormat>> {
    PossibleValuesParser::new(
        std::iter::once(AUTO).chain(DatasetFormat::VALUES.iter().map(|f| f.value_name())),
    )
    .try_map(|s| match s.as_str() {
        AUTO => Ok(None),
        name => DatasetFormat::from_name(name).map(Some),
    })
}

/// The `--format` value that detects the layout.
const AUTO: &str = "auto";

/// Layout, version and split of the dataset a command reads.
#[derive(clap::Args)]
pub struct DatasetArgs {
    /// Dataset layout (`auto`: detected from the folder).
    // Spelled out so that clap takes the parser's `Option` as the value,
    // not as an optional argument.
    #[arg(long, value_parser = format_parser(), default_value = AUTO)]
    format: ::std::option::Option<DatasetFormat>,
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
        let dataset = Dataset::open(path, self.format, &self.version)?;
        let split = self
            .split
            .clone()
            .unwrap_or_else(|| dataset.default_split().to_string());
        Ok((dataset, split))
    }
}
