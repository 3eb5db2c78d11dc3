//! Generic safetensors weight loading with all-at-once validation.
//!
//! A weight file is a safetensors file whose metadata entry
//! [`CONFIG_METADATA_KEY`] holds a JSON object with one member per model part
//! (for example `"imm"` or `"stage1"`). A model asks for the tensors it
//! expects with [`WeightFile::check`]: every expected name and shape is
//! compared at once, and all problems (missing, unexpected, wrong shape,
//! wrong dtype, non-finite values) are reported together in one
//! [`WeightsError::Tensors`] that names the file and every tensor.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt;
use std::path::{Path, PathBuf};

use safetensors::{Dtype, SafeTensorError, SafeTensors};
use serde::de::DeserializeOwned;

/// Metadata key of the JSON configuration inside a weight file.
pub const CONFIG_METADATA_KEY: &str = "config";

/// The element types a model can ask for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ElementKind {
    /// F32 or F64.
    Float,
    /// I64 (e.g. BatchNorm's `num_batches_tracked`).
    Int64,
}

/// A tensor a model expects: its full name, shape and element type.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TensorSpec {
    /// Full tensor name, e.g. `imm.past_encoder.input_fc.weight`.
    pub name: String,
    /// Expected shape, outermost dimension first.
    pub shape: Vec<usize>,
    /// Expected element type.
    pub kind: ElementKind,
}

impl TensorSpec {
    /// A floating-point tensor (F32 or F64 in the file).
    pub fn new(name: impl Into<String>, shape: &[usize]) -> Self {
        Self {
            name: name.into(),
            shape: shape.to_vec(),
            kind: ElementKind::Float,
        }
    }

    /// An I64 tensor.
    pub fn int64(name: impl Into<String>, shape: &[usize]) -> Self {
        Self {
            kind: ElementKind::Int64,
            ..Self::new(name, shape)
        }
    }

    /// Number of elements the shape holds.
    pub fn numel(&self) -> usize {
        self.shape.iter().product()
    }
}

/// Which tensors of a file a model looks at.
///
/// Tensors outside `scope` belong to another model part and are skipped.
/// Inside `scope`, tensors under one of `ignored_prefixes` or ending in one
/// of `ignored_suffixes` are accepted whether present or not (training-only
/// modules, batch-norm step counters); every other tensor that is not
/// expected is reported as unexpected.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct TensorSelection {
    /// Name prefix of the model part, e.g. `imm.`; empty selects everything.
    pub scope: String,
    /// Name prefixes inside the scope that are ignored.
    pub ignored_prefixes: Vec<String>,
    /// Name suffixes inside the scope that are ignored.
    pub ignored_suffixes: Vec<String>,
}

impl TensorSelection {
    /// Whether `name` is neither outside the scope nor ignored.
    fn considers(&self, name: &str) -> bool {
        name.starts_with(&self.scope)
            && !self
                .ignored_prefixes
                .iter()
                .any(|prefix| name.starts_with(prefix.as_str()))
            && !self
                .ignored_suffixes
                .iter()
                .any(|suffix| name.ends_with(suffix.as_str()))
    }
}

/// Tensor values as stored in the file.
#[derive(Debug, Clone, PartialEq)]
pub enum TensorValues {
    /// 32-bit floats.
    F32(Vec<f32>),
    /// 64-bit floats.
    F64(Vec<f64>),
    /// 64-bit signed integers.
    I64(Vec<i64>),
}

impl TensorValues {
    fn kind(&self) -> ElementKind {
        match self {
            TensorValues::F32(_) | TensorValues::F64(_) => ElementKind::Float,
            TensorValues::I64(_) => ElementKind::Int64,
        }
    }
}

/// One tensor read from a weight file.
#[derive(Debug, Clone, PartialEq)]
pub struct Tensor {
    shape: Vec<usize>,
    values: TensorValues,
}

impl Tensor {
    /// Shape, outermost dimension first.
    pub fn shape(&self) -> &[usize] {
        &self.shape
    }

    /// The values in the file's own precision.
    pub fn values(&self) -> &TensorValues {
        &self.values
    }

    /// The values as f64, row-major (integers converted).
    pub fn to_f64(&self) -> Vec<f64> {
        match &self.values {
            TensorValues::F32(v) => v.iter().map(|&x| f64::from(x)).collect(),
            TensorValues::F64(v) => v.clone(),
            TensorValues::I64(v) => v.iter().map(|&x| x as f64).collect(),
        }
    }

    /// The values as f32, row-major (f64 values are rounded).
    pub fn to_f32(&self) -> Vec<f32> {
        match &self.values {
            TensorValues::F32(v) => v.clone(),
            TensorValues::F64(v) => v.iter().map(|&x| x as f32).collect(),
            TensorValues::I64(v) => v.iter().map(|&x| x as f32).collect(),
        }
    }

    fn dtype_name(&self) -> &'static str {
        match &self.values {
            TensorValues::F32(_) => "F32",
            TensorValues::F64(_) => "F64",
            TensorValues::I64(_) => "I64",
        }
    }

    fn is_finite(&self) -> bool {
        match &self.values {
            TensorValues::F32(v) => v.iter().all(|x| x.is_finite()),
            TensorValues::F64(v) => v.iter().all(|x| x.is_finite()),
            TensorValues::I64(_) => true,
        }
    }
}

/// A tensor whose shape differs from the expected one.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ShapeMismatch {
    /// Tensor name.
    pub name: String,
    /// Shape the model expects.
    pub expected: Vec<usize>,
    /// Shape found in the file.
    pub found: Vec<usize>,
}

/// A tensor whose element type differs from the expected one.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DtypeMismatch {
    /// Tensor name.
    pub name: String,
    /// Element type the model expects.
    pub expected: ElementKind,
    /// Dtype found in the file, e.g. `I32`.
    pub found: String,
}

/// Every problem found when checking a file's tensors against a model.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct TensorReport {
    /// Expected tensors absent from the file.
    pub missing: Vec<TensorSpec>,
    /// Tensors in the selection that the model does not expect.
    pub unexpected: Vec<String>,
    /// Expected tensors with another shape.
    pub mismatched: Vec<ShapeMismatch>,
    /// Expected tensors stored with another element type.
    pub wrong_dtype: Vec<DtypeMismatch>,
    /// Expected tensors holding NaN or infinite values.
    pub non_finite: Vec<String>,
}

impl TensorReport {
    /// Whether no problem was found.
    pub fn is_empty(&self) -> bool {
        self.missing.is_empty()
            && self.unexpected.is_empty()
            && self.mismatched.is_empty()
            && self.wrong_dtype.is_empty()
            && self.non_finite.is_empty()
    }
}

impl fmt::Display for TensorReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for spec in &self.missing {
            writeln!(f, "  missing: {} {:?}", spec.name, spec.shape)?;
        }
        for name in &self.unexpected {
            writeln!(f, "  unexpected: {name}")?;
        }
        for m in &self.mismatched {
            writeln!(
                f,
                "  wrong shape: {} expected {:?}, found {:?}",
                m.name, m.expected, m.found
            )?;
        }
        for m in &self.wrong_dtype {
            writeln!(
                f,
                "  wrong dtype: {} expected {:?}, found {}",
                m.name, m.expected, m.found
            )?;
        }
        for name in &self.non_finite {
            writeln!(f, "  non-finite values: {name}")?;
        }
        Ok(())
    }
}

/// Errors from reading or checking a weight file.
#[derive(Debug, thiserror::Error)]
pub enum WeightsError {
    /// The file could not be read.
    #[error("cannot read weight file {path}: {source}")]
    Io {
        /// File path.
        path: PathBuf,
        /// Underlying I/O error.
        source: std::io::Error,
    },
    /// The file is not a valid safetensors file.
    #[error("{path} is not a valid safetensors file: {source}")]
    Format {
        /// File path.
        path: PathBuf,
        /// Underlying parse error.
        source: SafeTensorError,
    },
    /// The metadata has no `config` entry.
    #[error("{path} has no `{CONFIG_METADATA_KEY}` metadata entry")]
    MissingConfig {
        /// File path.
        path: PathBuf,
    },
    /// The `config` metadata is not a JSON object.
    #[error("{path}: `{CONFIG_METADATA_KEY}` metadata is not a JSON object: {source}")]
    ConfigJson {
        /// File path.
        path: PathBuf,
        /// Underlying JSON error.
        source: serde_json::Error,
    },
    /// The config has no member for the requested model part.
    #[error("{path}: config has no section `{section}`")]
    MissingConfigSection {
        /// File path.
        path: PathBuf,
        /// Requested section.
        section: String,
    },
    /// A config section does not deserialize into the model's config type.
    #[error("{path}: config section `{section}` is invalid: {source}")]
    ConfigSection {
        /// File path.
        path: PathBuf,
        /// Section name.
        section: String,
        /// Underlying JSON error.
        source: serde_json::Error,
    },
    /// The tensors do not match the model; lists every problem.
    #[error("{path}: tensors do not match the model:\n{report}")]
    Tensors {
        /// File path.
        path: PathBuf,
        /// All problems found.
        report: Box<TensorReport>,
    },
    /// Tensors that one file stores in one layout use two.
    #[error(
        "{path}: {first} is stored in the {first_layout} layout but {second} in the {second_layout} layout; one file uses one"
    )]
    MixedLayouts {
        /// File path.
        path: PathBuf,
        /// A tensor in the first layout.
        first: String,
        /// Name of the first layout.
        first_layout: String,
        /// A tensor in the second layout.
        second: String,
        /// Name of the second layout.
        second_layout: String,
    },
    /// A tensor was requested that the check did not cover.
    #[error("{path}: tensor {name} was not among the checked tensors")]
    Unchecked {
        /// File path.
        path: PathBuf,
        /// Tensor name.
        name: String,
    },
}

enum Entry {
    Supported(Tensor),
    Unsupported { dtype: Dtype, shape: Vec<usize> },
}

/// A parsed safetensors weight file.
pub struct WeightFile {
    path: PathBuf,
    config: Option<String>,
    entries: BTreeMap<String, Entry>,
}

impl WeightFile {
    /// Reads and parses the file at `path`.
    pub fn open(path: impl AsRef<Path>) -> Result<Self, WeightsError> {
        let path = path.as_ref().to_path_buf();
        let bytes = std::fs::read(&path).map_err(|source| WeightsError::Io {
            path: path.clone(),
            source,
        })?;
        Self::from_bytes(path, &bytes)
    }

    /// Parses an in-memory safetensors buffer; `path` is used in errors.
    pub fn from_bytes(path: impl Into<PathBuf>, bytes: &[u8]) -> Result<Self, WeightsError> {
        let path = path.into();
        let format = |source| WeightsError::Format {
            path: path.clone(),
            source,
        };
        let (_, metadata) = SafeTensors::read_metadata(bytes).map_err(format)?;
        let config = metadata
            .metadata()
            .as_ref()
            .and_then(|m| m.get(CONFIG_METADATA_KEY).cloned());
        let tensors = SafeTensors::deserialize(bytes).map_err(format)?;
        let entries = tensors
            .iter()
            .map(|(name, view)| {
                (
                    name.to_string(),
                    read_entry(view.dtype(), view.shape(), view.data()),
                )
            })
            .collect();
        Ok(Self {
            path,
            config,
            entries,
        })
    }

    /// Path the file was read from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Names of all tensors in the file, sorted.
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.entries.keys().map(String::as_str)
    }

    /// Shape of tensor `name` as stored, if the file holds it.
    pub fn shape(&self, name: &str) -> Option<&[usize]> {
        self.entries.get(name).map(|e| match e {
            Entry::Supported(t) => t.shape.as_slice(),
            Entry::Unsupported { shape, .. } => shape.as_slice(),
        })
    }

    /// The whole `config` metadata as JSON.
    pub fn config_json(&self) -> Result<serde_json::Value, WeightsError> {
        let text = self
            .config
            .as_ref()
            .ok_or_else(|| WeightsError::MissingConfig {
                path: self.path.clone(),
            })?;
        let value: serde_json::Value =
            serde_json::from_str(text).map_err(|source| WeightsError::ConfigJson {
                path: self.path.clone(),
                source,
            })?;
        Ok(value)
    }

    /// Deserializes the member `section` of the `config` metadata object.
    pub fn config_section<T: DeserializeOwned>(&self, section: &str) -> Result<T, WeightsError> {
        let mut value = self.config_json()?;
        let member = value
            .get_mut(section)
            .map(serde_json::Value::take)
            .ok_or_else(|| WeightsError::MissingConfigSection {
                path: self.path.clone(),
                section: section.to_string(),
            })?;
        serde_json::from_value(member).map_err(|source| WeightsError::ConfigSection {
            path: self.path.clone(),
            section: section.to_string(),
            source,
        })
    }

    /// Checks the selected tensors against `expected` and returns them.
    ///
    /// All problems are collected into one [`WeightsError::Tensors`].
    pub fn check(
        &self,
        expected: &[TensorSpec],
        selection: &TensorSelection,
    ) -> Result<TensorSet, WeightsError> {
        let mut report = TensorReport::default();
        let mut tensors = BTreeMap::new();
        let expected_names: BTreeSet<&str> = expected.iter().map(|s| s.name.as_str()).collect();
        for spec in expected {
            match self.entries.get(&spec.name) {
                None => report.missing.push(spec.clone()),
                Some(Entry::Unsupported { dtype, shape }) => {
                    if shape != &spec.shape {
                        report.mismatched.push(mismatch(spec, shape));
                    }
                    report.wrong_dtype.push(DtypeMismatch {
                        name: spec.name.clone(),
                        expected: spec.kind,
                        found: format!("{dtype:?}"),
                    });
                }
                Some(Entry::Supported(tensor)) => {
                    if tensor.shape != spec.shape {
                        report.mismatched.push(mismatch(spec, &tensor.shape));
                    }
                    if tensor.values.kind() != spec.kind {
                        report.wrong_dtype.push(DtypeMismatch {
                            name: spec.name.clone(),
                            expected: spec.kind,
                            found: tensor.dtype_name().to_string(),
                        });
                    } else if !tensor.is_finite() {
                        report.non_finite.push(spec.name.clone());
                    } else if tensor.shape == spec.shape {
                        tensors.insert(spec.name.clone(), tensor.clone());
                    }
                }
            }
        }
        report.unexpected = self
            .entries
            .keys()
            .filter(|name| selection.considers(name) && !expected_names.contains(name.as_str()))
            .cloned()
            .collect();
        if report.is_empty() {
            Ok(TensorSet {
                path: self.path.clone(),
                tensors,
            })
        } else {
            Err(WeightsError::Tensors {
                path: self.path.clone(),
                report: Box::new(report),
            })
        }
    }
}

fn mismatch(spec: &TensorSpec, found: &[usize]) -> ShapeMismatch {
    ShapeMismatch {
        name: spec.name.clone(),
        expected: spec.shape.clone(),
        found: found.to_vec(),
    }
}

fn eight(c: &[u8]) -> [u8; 8] {
    [c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]
}

fn read_entry(dtype: Dtype, shape: &[usize], data: &[u8]) -> Entry {
    let values = match dtype {
        Dtype::F32 => TensorValues::F32(
            data.chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect(),
        ),
        Dtype::F64 => TensorValues::F64(
            data.chunks_exact(8)
                .map(|c| f64::from_le_bytes(eight(c)))
                .collect(),
        ),
        Dtype::I64 => TensorValues::I64(
            data.chunks_exact(8)
                .map(|c| i64::from_le_bytes(eight(c)))
                .collect(),
        ),
        other => {
            return Entry::Unsupported {
                dtype: other,
                shape: shape.to_vec(),
            };
        }
    };
    Entry::Supported(Tensor {
        shape: shape.to_vec(),
        values,
    })
}

/// The checked tensors of one model part, keyed by full name.
#[derive(Debug, Clone)]
pub struct TensorSet {
    path: PathBuf,
    tensors: BTreeMap<String, Tensor>,
}

impl TensorSet {
    /// The checked tensor `name`.
    pub fn get(&self, name: &str) -> Result<&Tensor, WeightsError> {
        self.tensors
            .get(name)
            .ok_or_else(|| WeightsError::Unchecked {
                path: self.path.clone(),
                name: name.to_string(),
            })
    }

    /// Number of checked tensors.
    pub fn len(&self) -> usize {
        self.tensors.len()
    }

    /// Whether the set holds no tensor.
    pub fn is_empty(&self) -> bool {
        self.tensors.is_empty()
    }
}
