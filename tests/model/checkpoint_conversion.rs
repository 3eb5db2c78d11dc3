//! The released checkpoints, end to end without torch: for every official
//! category preset, `tests/fixtures/convert/<preset>.txt` lists what
//! train/convert_checkpoint.py writes for a synthetic checkpoint holding the
//! full official key set (train/make_checkpoint_fixtures.py; the pytest
//! train/tests/test_checkpoint_fixtures.py keeps the listings current). Here
//! each listing must hold exactly the tensors the Rust side names, and a
//! file written from it (same names, dtypes, shapes and config metadata,
//! deterministic values) must load with `TrajTrackModel::load`, the loader
//! `trajtrack eval --weights` uses.

use safetensors::{Dtype, tensor::TensorView};
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use trajtrack::model::imm::{ImmConfig, tensor_selection, tensor_specs};
use trajtrack::model::stage1::config::Stage1Config;
use trajtrack::model::stage1::names::{stage1_bn_counters, stage1_tensors};
use trajtrack::model::weights::{ElementKind, TensorSpec};
use trajtrack::tracker::trajtrack::TrajTrackModel;

const FIXTURES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/convert");

/// One listing: the config metadata and the tensors by name.
struct Listing {
    config: String,
    tensors: BTreeMap<String, TensorSpec>,
}

/// Parses `<preset>.txt`: a comment, `config <json>`, then `DTYPE NAME [d0,d1,...]`.
fn listing(preset: &str) -> Listing {
    let path = Path::new(FIXTURES).join(format!("{preset}.txt"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| {
        panic!(
            "{}: {e} (train/make_checkpoint_fixtures.py)",
            path.display()
        )
    });
    let mut config = None;
    let mut tensors = BTreeMap::new();
    for line in text.lines().filter(|l| !l.starts_with('#')) {
        if let Some(json) = line.strip_prefix("config ") {
            config = Some(json.to_string());
            continue;
        }
        let fields: Vec<&str> = line.split(' ').collect();
        let [dtype, name, shape] = fields[..] else {
            panic!("{}: malformed line `{line}`", path.display());
        };
        let dims = shape
            .strip_prefix('[')
            .and_then(|s| s.strip_suffix(']'))
            .unwrap_or_else(|| panic!("{}: shape `{shape}`", path.display()));
        let shape: Vec<usize> = dims
            .split(',')
            .filter(|d| !d.is_empty())
            .map(|d| d.parse().unwrap())
            .collect();
        let spec = match dtype {
            "F32" => TensorSpec::new(name, &shape),
            "I64" => TensorSpec::int64(name, &shape),
            other => panic!("{}: dtype {other} of {name}", path.display()),
        };
        assert!(
            tensors.insert(name.to_string(), spec).is_none(),
            "{name} twice"
        );
    }
    Listing {
        config: config.unwrap_or_else(|| panic!("{}: no config line", path.display())),
        tensors,
    }
}

/// The official presets: every preset but the lite variants.
fn official_presets() -> Vec<&'static str> {
    Stage1Config::PRESETS
        .into_iter()
        .filter(|p| !p.starts_with("lite-"))
        .collect()
}

#[test]
fn every_official_preset_has_a_listing_and_nothing_else_does() {
    let mut listed: Vec<String> = std::fs::read_dir(FIXTURES)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "txt"))
        .map(|p| p.file_stem().unwrap().to_string_lossy().into_owned())
        .collect();
    listed.sort();
    let mut official: Vec<String> = official_presets().iter().map(|p| p.to_string()).collect();
    official.sort();
    assert_eq!(listed, official);
    assert_eq!(official.len(), 6);
}

#[test]
fn the_converter_writes_exactly_the_tensors_rust_names() {
    let imm = ImmConfig::released();
    let imm_ignored = tensor_selection(&imm).ignored_prefixes;
    for preset in official_presets() {
        let cfg = Stage1Config::preset(preset).unwrap();
        let mut expected: BTreeMap<String, TensorSpec> = stage1_tensors(&cfg)
            .into_iter()
            .chain(
                stage1_bn_counters(&cfg)
                    .into_iter()
                    .map(|n| TensorSpec::int64(n, &[])),
            )
            .chain(tensor_specs(&imm))
            .map(|s| (s.name.clone(), s))
            .collect();
        let mut listed = listing(preset).tensors;
        // The IMM's training-only future encoder is written but never read.
        let unread: Vec<String> = listed
            .keys()
            .filter(|n| imm_ignored.iter().any(|p| n.starts_with(p.as_str())))
            .cloned()
            .collect();
        assert!(
            !unread.is_empty(),
            "{preset}: no imm.future_encoder tensors"
        );
        for name in &unread {
            listed.remove(name);
        }
        let missing: Vec<&String> = expected
            .keys()
            .filter(|n| !listed.contains_key(*n))
            .collect();
        let extra: Vec<&String> = listed
            .keys()
            .filter(|n| !expected.contains_key(*n))
            .collect();
        assert!(
            missing.is_empty() && extra.is_empty(),
            "{preset}: missing from the converter's output {missing:?}, not named in Rust {extra:?}"
        );
        for (name, spec) in &listed {
            let want = expected.remove(name).unwrap();
            assert_eq!(spec, &want, "{preset}: {name}");
        }
    }
}

/// Deterministic values for a tensor of `spec`: floats in [0.5, 1.5) (BN
/// variances stay positive), counters 0; little-endian bytes.
fn values(spec: &TensorSpec, salt: usize) -> (Dtype, Vec<u8>) {
    match spec.kind {
        ElementKind::Float => {
            let bytes = (0..spec.numel())
                .flat_map(|i| {
                    let v = 0.5 + ((i * 7919 + salt * 104_729) % 1000) as f32 / 1000.0;
                    v.to_le_bytes()
                })
                .collect();
            (Dtype::F32, bytes)
        }
        ElementKind::Int64 => (Dtype::I64, vec![0; 8 * spec.numel()]),
    }
}

/// Writes the file the listing describes into the temporary directory.
fn write_converted(preset: &str, listing: &Listing) -> PathBuf {
    let data: Vec<(String, Vec<usize>, Dtype, Vec<u8>)> = listing
        .tensors
        .values()
        .enumerate()
        .map(|(k, s)| {
            let (dtype, bytes) = values(s, k);
            (s.name.clone(), s.shape.clone(), dtype, bytes)
        })
        .collect();
    let views: Vec<(String, TensorView)> = data
        .iter()
        .map(|(n, shape, dtype, bytes)| {
            (
                n.clone(),
                TensorView::new(*dtype, shape.clone(), bytes).unwrap(),
            )
        })
        .collect();
    let metadata = HashMap::from([("config".to_string(), listing.config.clone())]);
    let path = std::env::temp_dir().join(format!(
        "trajtrack-converted-{preset}-{}.safetensors",
        std::process::id()
    ));
    safetensors::serialize_to_file(views, Some(metadata), &path).unwrap();
    path
}

#[test]
fn every_converted_official_checkpoint_loads_in_rust() {
    for preset in official_presets() {
        let listing = listing(preset);
        let path = write_converted(preset, &listing);
        let loaded = TrajTrackModel::load(&path);
        std::fs::remove_file(&path).unwrap();
        let model = loaded.unwrap_or_else(|e| panic!("{preset}: {e}"));
        assert_eq!(
            Some(&model.stage1.config),
            Stage1Config::preset(preset).as_ref()
        );
        assert_eq!(model.imm.config(), &ImmConfig::released(), "{preset}");
    }
}

#[test]
fn a_converted_file_missing_a_tensor_is_refused_by_name() {
    let mut listing = listing("nuscenes-pedestrian");
    let gone = "head.regression_head.9.bias";
    assert!(listing.tensors.remove(gone).is_some());
    let path = write_converted("pedestrian-incomplete", &listing);
    let loaded = TrajTrackModel::load(&path);
    std::fs::remove_file(&path).unwrap();
    match loaded {
        Ok(_) => panic!("a file without {gone} loaded"),
        Err(e) => assert!(e.to_string().contains(gone), "{e}"),
    }
}
