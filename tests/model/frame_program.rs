//! Stage 1 and the IMM recorded into one program: one encoder, one compute
//! pass, one submit and one read-back for the whole frame, with each stage's
//! results equal to its reference (Stage 1: the PyTorch fixture; IMM: the
//! f64 CPU reference). Tolerance: 1e-4 relative.

use crate::common;
use crate::imm_common;
use crate::stage1_common;

use common::{assert_close, gpu};
use glam::DVec3;
use imm_common::{flatten, load, relative_error};
use stage1_common::{clouds, fixture, io_tensor};
use trajtrack::geometry::Box3;
use trajtrack::gpu::ProgramBuilder;
use trajtrack::model::imm::{ImmGpuTensors, ImmSpec, Latent};
use trajtrack::model::stage1::program::{CloudCuts, Stage1Spec, Stage1Tensors, VOXELS_PER_ITEM};
use trajtrack::model::step::GpuStep;

#[test]
fn stage1_and_imm_share_one_submit() {
    let (stage1, io) = fixture();
    let (prev, this) = clouds(&io);
    let reference = Box3::new(DVec3::ZERO, DVec3::new(1.9, 4.5, 1.6), 0.0);

    let imm = load("trajformer");
    let k = imm.model.config().num_samples;
    let latent = Latent::Injected {
        eps: &imm.eps,
        samples: k,
    };

    let mut b = ProgramBuilder::new(gpu());
    let spec = Stage1Spec {
        weights: &stage1,
        targets: 1,
        points: 2048,
        voxels_per_crop: VOXELS_PER_ITEM,
        read_crops: false,
        sweep_rows: 0,
    };
    let s1 = Stage1Tensors::record(&mut b, spec).unwrap();
    let s1_dispatches = b.step_count();
    let spec = ImmSpec {
        weights: imm.model.weights(),
        targets: imm.targets.len(),
        samples: k,
    };
    let imm_t = ImmGpuTensors::record(&mut b, spec).unwrap();
    let mut p = b.build().unwrap();
    assert!(
        p.dispatch_count() > s1_dispatches,
        "the IMM's passes are in the same program"
    );
    let cuts = CloudCuts::new(&stage1.config.point_cloud_range, &prev, &this, &[reference]);
    let pending = s1.write(&p, &cuts.items()).unwrap();
    let call = imm_t.write(&p, (&imm.targets, &latent)).unwrap();
    p.run().unwrap();

    let local = s1.read(&p, pending).unwrap();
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
    let trajectories = imm_t.read(&p, call).unwrap();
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
