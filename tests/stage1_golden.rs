//! Stage 1 against the PyTorch + spconv reference (train/trajtrack_ref/stage1.py):
//! golden fixtures from train/make_stage1_fixtures.py, small widths.
//! Tolerance: relative L2 error ≤ 1e-4 (f32 chains in both).

mod common;

use common::{assert_close, gpu, poison};
use safetensors::SafeTensors;
use trajtrack::gpu::ProgramBuilder;
use trajtrack::model::stage1::Stage1Config;
use trajtrack::model::stage1::dense::dense_tail;
use trajtrack::model::stage1::load::dense_tail_weights;

const FIXTURES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/stage1");

fn f32s(st: &SafeTensors, name: &str) -> Result<Vec<f32>, String> {
    let t = st.tensor(name).map_err(|e| format!("{name}: {e}"))?;
    Ok(t.data()
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect())
}

#[test]
fn dense_tail_matches_pytorch_reference() {
    let weights = std::fs::read(format!("{FIXTURES}/tiny_car.safetensors")).unwrap();
    let io = std::fs::read(format!("{FIXTURES}/tiny_car_io.safetensors")).unwrap();
    let (_, meta) = SafeTensors::read_metadata(&weights).unwrap();
    let config_json = meta
        .metadata()
        .as_ref()
        .and_then(|m| m.get("config"))
        .expect("config metadata");
    let cfg: Stage1Config = serde_json::from_str(config_json).unwrap();
    let st = SafeTensors::deserialize(&weights).unwrap();
    let io = SafeTensors::deserialize(&io).unwrap();
    let w = dense_tail_weights(&cfg, |n| f32s(&st, n)).unwrap();

    let bev = f32s(&io, "bev").unwrap();
    assert_eq!(bev.len(), 2 * cfg.bev_in_channels() * 16 * 16);
    let mut b = ProgramBuilder::new(gpu());
    let tb = b.constant("bev", &bev);
    let tw = b.constant("wlh", &f32s(&io, "wlh").unwrap());
    let out = dense_tail(&mut b, &cfg, &w, 1, tb, tw).unwrap();
    b.read_back(out);
    let mut p = b.build().unwrap();
    p.write(out, &poison(6)).unwrap();
    p.run().unwrap();
    let expected: Vec<f64> = f32s(&io, "output")
        .unwrap()
        .iter()
        .map(|&v| v as f64)
        .collect();
    assert_close(
        "tiny-car dense tail vs PyTorch",
        p.read(out),
        &expected,
        1e-4,
    );
}
