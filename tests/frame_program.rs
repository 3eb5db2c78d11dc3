//! Stage 1 and the IMM recorded into one program: one encoder, one compute
//! pass, one submit and one read-back for the whole frame, with each stage's
//! results equal to its reference (Stage 1: the PyTorch fixture; IMM: the
//! f64 CPU reference). Tolerance: 1e-4 relative.

mod common;
mod imm_common;

use common::{assert_close, gpu};
use glam::DVec3;
use imm_common::{flatten, load, relative_error};
use trajtrack::geometry::{Box3, PointCloud};
use trajtrack::gpu::ProgramBuilder;
use trajtrack::model::imm::{Latent, record_imm};
use trajtrack::model::stage1::load::load_stage1;
use trajtrack::model::stage1::program::record_stage1;
use trajtrack::model::weights::{TensorSelection, TensorSpec, WeightFile};

const FIXTURES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/stage1");

fn io_tensor(io: &WeightFile, name: &str, shape: &[usize]) -> Vec<f32> {
    let selection = TensorSelection {
        scope: name.to_string(),
        ..Default::default()
    };
    io.check(&[TensorSpec::new(name, shape)], &selection)
        .unwrap()
        .get(name)
        .unwrap()
        .to_f32()
}

#[test]
fn stage1_and_imm_share_one_submit() {
    let stage1 =
        load_stage1(&WeightFile::open(format!("{FIXTURES}/tiny_car.safetensors")).unwrap())
            .unwrap();
    let io = WeightFile::open(format!("{FIXTURES}/tiny_car_io.safetensors")).unwrap();
    let n = io_tensor(&io, "point_counts", &[2]);
    let cloud = |name: &str, rows: f32| {
        let flat = io_tensor(&io, name, &[rows as usize, 4]);
        PointCloud::from_points(
            flat.chunks_exact(4)
                .map(|p| [p[0], p[1], p[2], p[3]])
                .collect(),
        )
    };
    let (prev, this) = (cloud("points_prev", n[0]), cloud("points_this", n[1]));
    let reference = Box3::new(DVec3::ZERO, DVec3::new(1.9, 4.5, 1.6), 0.0);

    let imm = load("trajformer");
    let k = imm.model.config().num_samples;
    let latent = Latent::Injected {
        eps: &imm.eps,
        samples: k,
    };

    let mut b = ProgramBuilder::new(gpu());
    let s1 = record_stage1(&mut b, &stage1, 1, 1024).unwrap();
    let s1_dispatches = b.step_count();
    let imm_t = record_imm(&mut b, &imm.model, imm.targets.len(), k).unwrap();
    let mut p = b.build().unwrap();
    assert!(
        p.dispatch_count() > s1_dispatches,
        "the IMM's passes are in the same program"
    );
    s1.write(&p, &prev, &this, &[reference]).unwrap();
    let call = imm_t
        .write(
            &p,
            imm.model.config(),
            imm.targets.len(),
            k,
            &imm.targets,
            &latent,
        )
        .unwrap();
    p.run().unwrap();

    let local = s1.read(&p, &[reference]).unwrap();
    let expected: Vec<f64> = io_tensor(&io, "output", &[1, 6])
        .iter()
        .map(|&v| v as f64)
        .collect();
    assert_close(
        "Stage 1 in the frame program",
        &local[0].raw,
        &expected,
        1e-4,
    );
    let trajectories = imm_t.read(&p, imm.model.config(), &call);
    let cpu = imm.model.predict(&imm.targets, &latent).unwrap();
    let err = relative_error(&trajectories, &flatten(&cpu));
    assert!(err <= 1e-4, "IMM in the frame program vs CPU: {err:.3e}");
    if let Some(profile) = p.profile() {
        let names: Vec<&str> = profile.passes.iter().map(|(n, _)| n.as_str()).collect();
        assert!(
            names.contains(&"fuser") && names.contains(&"imm.decoder"),
            "{names:?}"
        );
    }
}
