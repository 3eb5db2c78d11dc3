//! Stage 1 against the PyTorch + spconv reference (train/trajtrack_ref/stage1.py):
//! golden fixtures from train/make_stage1_fixtures.py, small widths.
//! Tolerance: relative L2 error ≤ 1e-4 (f32 chains in both).

mod common;

use common::{assert_close, gpu, poison};
use trajtrack::gpu::ProgramBuilder;
use trajtrack::model::stage1::dense::dense_tail;
use trajtrack::model::stage1::load::load_dense_tail;
use trajtrack::model::weights::{TensorSelection, TensorSpec, WeightFile};

const FIXTURES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/stage1");

/// The fixture's input/output tensors, read through the same loader.
fn io_tensor(io: &WeightFile, name: &str, shape: &[usize]) -> Vec<f32> {
    let selection = TensorSelection {
        scope: name.to_string(),
        ..Default::default()
    };
    let set = io
        .check(&[TensorSpec::new(name, shape)], &selection)
        .unwrap();
    set.get(name).unwrap().to_f32()
}

#[test]
fn dense_tail_matches_pytorch_reference() {
    let file = WeightFile::open(format!("{FIXTURES}/tiny_car.safetensors")).unwrap();
    let (cfg, w) = load_dense_tail(&file).unwrap();
    assert_eq!(cfg.name, "tiny-car");
    let io = WeightFile::open(format!("{FIXTURES}/tiny_car_io.safetensors")).unwrap();
    let bev = io_tensor(&io, "bev", &[2, cfg.bev_in_channels(), 16, 16]);
    let wlh = io_tensor(&io, "wlh", &[1, 3]);
    let expected: Vec<f64> = io_tensor(&io, "output", &[1, 6])
        .iter()
        .map(|&v| v as f64)
        .collect();

    let mut b = ProgramBuilder::new(gpu());
    let tb = b.constant("bev", &bev);
    let tw = b.constant("wlh", &wlh);
    let out = dense_tail(&mut b, &cfg, &w, 1, tb, tw).unwrap();
    b.read_back(out);
    let mut p = b.build().unwrap();
    p.write(out, &poison(6)).unwrap();
    p.run().unwrap();
    assert_close(
        "tiny-car dense tail vs PyTorch",
        p.read(out),
        &expected,
        1e-4,
    );
}

#[test]
fn a_stage1_file_missing_tensors_reports_them_all() {
    // The IMM fixture holds no Stage 1 tensor (and no stage1 config), so
    // loading Stage 1 from it must fail with a typed error, not a panic.
    let imm = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/imm");
    let any = std::fs::read_dir(imm)
        .unwrap()
        .filter_map(Result::ok)
        .find(|e| {
            e.file_name()
                .to_string_lossy()
                .ends_with("_small.safetensors")
        });
    let file = WeightFile::open(any.expect("an IMM fixture").path()).unwrap();
    let err = load_dense_tail(&file).err().expect("must fail");
    assert!(err.to_string().contains("stage1"), "{err}");
}
