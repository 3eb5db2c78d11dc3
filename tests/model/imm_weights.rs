//! The generic weight loader: every problem is reported at once, with the
//! file and tensor names, and bad files give typed errors, never panics.

use std::collections::HashMap;
use std::path::Path;

use safetensors::Dtype;
use safetensors::tensor::TensorView;
use trajtrack::model::imm::{ImmError, ImmWeights};
use trajtrack::model::weights::{
    DtypeMismatch, ElementKind, ShapeMismatch, TensorSelection, TensorSpec, TensorValues,
    WeightFile, WeightsError,
};

/// A tensor to serialize: name, dtype, shape, raw little-endian bytes.
type RawTensor = (String, Dtype, Vec<usize>, Vec<u8>);

fn f32_tensor(name: &str, shape: &[usize], values: &[f32]) -> RawTensor {
    let bytes = values.iter().flat_map(|v| v.to_le_bytes()).collect();
    (name.to_string(), Dtype::F32, shape.to_vec(), bytes)
}

fn serialize(tensors: &[RawTensor], config: Option<&str>) -> Vec<u8> {
    let views: Vec<(String, TensorView)> = tensors
        .iter()
        .map(|(name, dtype, shape, bytes)| {
            (
                name.clone(),
                TensorView::new(*dtype, shape.clone(), bytes).expect("valid view"),
            )
        })
        .collect();
    let metadata = config.map(|c| HashMap::from([("config".to_string(), c.to_string())]));
    safetensors::serialize(views, metadata).expect("serializable")
}

fn selection(scope: &str, ignored: &[&str]) -> TensorSelection {
    TensorSelection {
        scope: scope.to_string(),
        ignored_prefixes: ignored.iter().map(|s| s.to_string()).collect(),
        ignored_suffixes: Vec::new(),
    }
}

#[test]
fn reports_every_problem_at_once() {
    let tensors = vec![
        f32_tensor("m.good", &[2, 3], &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]),
        f32_tensor("m.reshaped", &[3, 2], &[0.0; 6]),
        f32_tensor("m.nan", &[2], &[1.0, f32::NAN]),
        ("m.ints".to_string(), Dtype::I32, vec![2], vec![0; 8]),
        (
            "m.count".to_string(),
            Dtype::I64,
            vec![],
            7i64.to_le_bytes().to_vec(),
        ),
        f32_tensor("m.float_count", &[], &[1.0]),
        f32_tensor("m.stray", &[1], &[0.0]),
        f32_tensor("m.train_only.x", &[1], &[0.0]),
        f32_tensor("other.part", &[1], &[0.0]),
    ];
    let file = WeightFile::from_bytes("mem.safetensors", &serialize(&tensors, None)).unwrap();
    let expected = [
        TensorSpec::new("m.good", &[2, 3]),
        TensorSpec::new("m.reshaped", &[2, 3]),
        TensorSpec::new("m.nan", &[2]),
        TensorSpec::new("m.ints", &[2]),
        TensorSpec::new("m.absent", &[4]),
        TensorSpec::int64("m.count", &[]),
        TensorSpec::int64("m.float_count", &[]),
    ];
    let err = file
        .check(&expected, &selection("m.", &["m.train_only."]))
        .unwrap_err();
    let WeightsError::Tensors { path, report } = &err else {
        panic!("expected a tensor report, got {err}");
    };
    assert_eq!(path, Path::new("mem.safetensors"));
    assert_eq!(report.missing, vec![TensorSpec::new("m.absent", &[4])]);
    assert_eq!(report.unexpected, vec!["m.stray".to_string()]);
    assert_eq!(
        report.mismatched,
        vec![ShapeMismatch {
            name: "m.reshaped".into(),
            expected: vec![2, 3],
            found: vec![3, 2],
        }]
    );
    let wrong = |name: &str, expected, found: &str| DtypeMismatch {
        name: name.into(),
        expected,
        found: found.into(),
    };
    assert_eq!(
        report.wrong_dtype,
        vec![
            wrong("m.ints", ElementKind::Float, "I32"),
            wrong("m.float_count", ElementKind::Int64, "F32"),
        ]
    );
    assert_eq!(report.non_finite, vec!["m.nan".to_string()]);
    let message = err.to_string();
    for needle in [
        "mem.safetensors",
        "m.absent",
        "m.stray",
        "m.reshaped",
        "m.ints",
        "m.nan",
    ] {
        assert!(
            message.contains(needle),
            "message lacks {needle}: {message}"
        );
    }
}

#[test]
fn checked_tensors_keep_their_values() {
    let tensors = vec![
        f32_tensor("a", &[2, 2], &[1.0, -2.0, 3.5, 4.0]),
        (
            "b".to_string(),
            Dtype::F64,
            vec![1],
            0.1f64.to_le_bytes().to_vec(),
        ),
        (
            "n".to_string(),
            Dtype::I64,
            vec![],
            (-3i64).to_le_bytes().to_vec(),
        ),
    ];
    let file = WeightFile::from_bytes("x", &serialize(&tensors, None)).unwrap();
    let specs = [
        TensorSpec::new("a", &[2, 2]),
        TensorSpec::new("b", &[1]),
        TensorSpec::int64("n", &[]),
    ];
    let set = file.check(&specs, &TensorSelection::default()).unwrap();
    assert_eq!(set.len(), 3);
    assert_eq!(set.get("n").unwrap().values(), &TensorValues::I64(vec![-3]));
    let a = set.get("a").unwrap();
    assert_eq!(a.shape(), &[2, 2]);
    assert_eq!(a.values(), &TensorValues::F32(vec![1.0, -2.0, 3.5, 4.0]));
    assert_eq!(set.get("b").unwrap().to_f64(), vec![0.1]);
    assert!(matches!(set.get("c"), Err(WeightsError::Unchecked { .. })));
}

#[test]
fn malformed_files_are_typed_errors() {
    let good = serialize(&[f32_tensor("a", &[1], &[1.0])], None);
    let cases: Vec<(&str, Vec<u8>)> = vec![
        ("empty", Vec::new()),
        ("short", vec![1, 2, 3]),
        ("huge header", u64::MAX.to_le_bytes().to_vec()),
        ("truncated", good[..good.len() - 2].to_vec()),
        (
            "garbage header",
            [16u64.to_le_bytes().to_vec(), vec![b'{'; 16]].concat(),
        ),
    ];
    for (what, bytes) in cases {
        match WeightFile::from_bytes(what, &bytes) {
            Err(WeightsError::Format { path, .. }) => assert_eq!(path, Path::new(what)),
            Err(other) => panic!("{what}: unexpected error {other}"),
            Ok(_) => panic!("{what}: accepted a malformed file"),
        }
    }
    let missing = WeightFile::open("/nonexistent/weights.safetensors");
    assert!(matches!(missing, Err(WeightsError::Io { .. })));
}

#[test]
fn config_errors_are_typed() {
    #[derive(serde::Deserialize, Debug, PartialEq)]
    struct Part {
        width: usize,
    }
    let t = [f32_tensor("a", &[1], &[1.0])];
    let no_config = WeightFile::from_bytes("f", &serialize(&t, None)).unwrap();
    assert!(matches!(
        no_config.config_section::<Part>("imm"),
        Err(WeightsError::MissingConfig { .. })
    ));
    let not_json = WeightFile::from_bytes("f", &serialize(&t, Some("{oops"))).unwrap();
    assert!(matches!(
        not_json.config_section::<Part>("imm"),
        Err(WeightsError::ConfigJson { .. })
    ));
    let file = WeightFile::from_bytes(
        "f",
        &serialize(&t, Some(r#"{"imm":{"width":3},"bad":{"width":-1}}"#)),
    )
    .unwrap();
    assert_eq!(
        file.config_section::<Part>("imm").unwrap(),
        Part { width: 3 }
    );
    assert!(matches!(
        file.config_section::<Part>("stage1"),
        Err(WeightsError::MissingConfigSection { .. })
    ));
    assert!(matches!(
        file.config_section::<Part>("bad"),
        Err(WeightsError::ConfigSection { .. })
    ));
}

/// Re-serializes a fixture with `edit` applied to its tensor list.
fn edited_fixture(edit: impl FnOnce(&mut Vec<RawTensor>)) -> Vec<u8> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/imm/trajformer_small.safetensors");
    let bytes = std::fs::read(&path).unwrap();
    let (_, metadata) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
    let config = metadata.metadata().as_ref().unwrap()["config"].clone();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let mut tensors: Vec<RawTensor> = st
        .iter()
        .map(|(n, v)| {
            (
                n.to_string(),
                v.dtype(),
                v.shape().to_vec(),
                v.data().to_vec(),
            )
        })
        .collect();
    edit(&mut tensors);
    serialize(&tensors, Some(&config))
}

#[test]
fn imm_loader_lists_all_bad_tensors_and_ignores_other_parts() {
    let bytes = edited_fixture(|tensors| {
        tensors.retain(|t| t.0 != "imm.trajectory_decoder.out_fc.bias");
        let w = tensors
            .iter_mut()
            .find(|t| t.0 == "imm.past_encoder.input_fc.weight")
            .unwrap();
        w.2 = vec![w.2[1], w.2[0]];
        tensors.push(f32_tensor("imm.trajectory_decoder.extra", &[1], &[0.0]));
        tensors.push(f32_tensor("stage1.backbone.w", &[1], &[0.0]));
    });
    let file = WeightFile::from_bytes("edited.safetensors", &bytes).unwrap();
    let err = ImmWeights::from_weights(&file).err().expect("must fail");
    let ImmError::Weights(WeightsError::Tensors { report, .. }) = &err else {
        panic!("unexpected error {err}");
    };
    assert_eq!(report.missing.len(), 1);
    assert_eq!(report.missing[0].name, "imm.trajectory_decoder.out_fc.bias");
    assert_eq!(report.mismatched.len(), 1);
    assert_eq!(
        report.mismatched[0].name,
        "imm.past_encoder.input_fc.weight"
    );
    assert_eq!(
        report.unexpected,
        vec!["imm.trajectory_decoder.extra".to_string()]
    );

    // Out-of-scope and training-only tensors alone are fine.
    let bytes = edited_fixture(|tensors| {
        tensors.retain(|t| !t.0.starts_with("imm.future_encoder."));
        tensors.push(f32_tensor("stage1.backbone.w", &[1], &[0.0]));
    });
    let file = WeightFile::from_bytes("no_future.safetensors", &bytes).unwrap();
    assert!(ImmWeights::from_weights(&file).is_ok());
}
