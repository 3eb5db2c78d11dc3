//! Stage 1 against the PyTorch + spconv reference (train/trajtrack_ref/stage1.py):
//! golden fixtures from train/make_stage1_fixtures.py, small widths.
//! Tolerance: relative L2 error ≤ 1e-4 (f32 chains in both).

mod common;
mod stage1_common;

use common::{assert_close, gpu, poison};
use glam::DVec3;
use stage1_common::{clouds, fixture, io_tensor};
use trajtrack::geometry::{Box3, PointCloud};
use trajtrack::gpu::ProgramBuilder;
use trajtrack::model::stage1::backbone::{capacities, sparse_backbone};
use trajtrack::model::stage1::dense::dense_tail;
use trajtrack::model::stage1::load::load_stage1;
use trajtrack::model::stage1::program::Stage1Program;
use trajtrack::model::weights::WeightFile;
use trajtrack::ops::voxelize::{CropItem, CropShape, crop};

#[test]
fn dense_tail_matches_pytorch_reference() {
    let (w, io) = fixture();
    let cfg = &w.config;
    let bev = io_tensor(&io, "bev", &[2, cfg.bev_in_channels(), 16, 16]);
    let wlh = io_tensor(&io, "wlh", &[1, 3]);
    let expected: Vec<f64> = io_tensor(&io, "output", &[1, 6])
        .iter()
        .map(|&v| v as f64)
        .collect();

    let mut b = ProgramBuilder::new(gpu());
    let tb = b.constant("bev", &bev);
    let tw = b.constant("wlh", &wlh);
    let out = dense_tail(&mut b, cfg, &w.dense, 1, tb, tw).unwrap();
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
fn sparse_backbone_matches_pytorch_spconv_reference() {
    // The fixture's crops are already in the reference box frame, so the GPU
    // crop uses the identity box; then voxelize → backbone → dense BEV.
    let (w, io) = fixture();
    let cfg = &w.config;
    let (prev, this) = clouds(&io);
    let n = (prev.len(), this.len());
    let cloud: Vec<f32> = prev
        .as_flat()
        .iter()
        .chain(this.as_flat())
        .copied()
        .collect();
    let identity = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    let items = [
        CropItem::new([0.0; 3], identity, 0, n.0 as u32),
        CropItem::new([0.0; 3], identity, n.0 as u32, n.1 as u32),
    ];
    let mut b = ProgramBuilder::new(gpu());
    let tc = b.constant("cloud", &cloud);
    let ti = b.constant("items", &items);
    let shape = CropShape {
        batch: 2,
        pcap: n.0.max(n.1),
        cloud_points: n.0 + n.1,
        range: cfg.point_cloud_range,
    };
    let cropped = crop(&mut b, &shape, tc, ti).unwrap();
    let out =
        sparse_backbone(&mut b, cfg, &w.backbone, &cropped, capacities(cfg, 2, 4096)).unwrap();
    b.read_back(out.bev);
    let counts: Vec<_> = out.sets.iter().map(|s| s.count).collect();
    for &c in &counts {
        b.read_back(c);
    }
    let mut p = b.build().unwrap();
    p.run().unwrap();
    for c in counts {
        assert_eq!(p.read::<u32>(c)[2], 0, "a stage overflowed its capacity");
    }
    let expected: Vec<f64> = io_tensor(&io, "bev", &[2, cfg.bev_in_channels(), 16, 16])
        .iter()
        .map(|&v| v as f64)
        .collect();
    assert_close(
        "tiny-car sparse backbone vs spconv",
        p.read(out.bev),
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
    let err = load_stage1(&file).err().expect("must fail");
    assert!(err.to_string().contains("stage1"), "{err}");
}

#[test]
fn a_whole_stage1_step_matches_the_reference_and_moves_the_box() {
    // Put the fixture's box-frame crops back into a global frame around a
    // reference box; the program must crop them back, run both stages of
    // the network in one submit and apply c + R·(dx, dy, dz).
    let (w, io) = fixture();
    let reference = Box3::new(DVec3::new(20.0, 5.0, 0.8), DVec3::new(1.9, 4.5, 1.6), 0.4);
    let to_global = |pts: PointCloud| {
        let v: Vec<[f32; 4]> = pts
            .points()
            .iter()
            .map(|p| {
                let g = reference.to_parent(DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64));
                [g.x as f32, g.y as f32, g.z as f32, p[3]]
            })
            .collect();
        PointCloud::from_points(v)
    };
    let (prev, this) = clouds(&io);
    let (prev, this) = (to_global(prev), to_global(this));
    let mut step = Stage1Program::new(gpu(), &w, 2, 1024).unwrap();
    // Two targets with the same box: batching must not mix them.
    let out = step.run(&prev, &this, &[reference, reference]).unwrap();
    let expected: Vec<f64> = io_tensor(&io, "output", &[1, 6])
        .iter()
        .map(|&v| v as f64)
        .collect();
    assert_close(
        "tiny-car Stage 1 step vs PyTorch",
        &out[0].raw,
        &expected,
        1e-3,
    );
    assert_eq!(out[0].raw, out[1].raw, "identical targets in one batch");
    assert_eq!(out[0].crop_points, [prev.len() as u32, this.len() as u32]);
    let d = DVec3::new(
        out[0].raw[0] as f64,
        out[0].raw[1] as f64,
        out[0].raw[2] as f64,
    );
    let moved = out[0].local.center - reference.center;
    assert!((moved - reference.rotate(d)).length() < 1e-9);
    assert_eq!(out[0].local.size, reference.size);
    assert_eq!(out[0].local.yaw, reference.yaw);
    if let Some(profile) = step.profile() {
        let names: Vec<&str> = profile.passes.iter().map(|(n, _)| n.as_str()).collect();
        eprintln!("Stage 1 step passes: {names:?}");
        assert!(names.contains(&"voxelize") && names.contains(&"fuser") && names.contains(&"head"));
    }
    // Bad input: too many targets and an oversized cloud are typed errors.
    assert!(step.run(&prev, &this, &[reference; 3]).is_err());
    // 2000 points at the box centre: more than the 1024 a frame holds.
    let big = PointCloud::from_points(vec![[20.0, 5.0, 0.8, 0.0]; 2000]);
    assert!(step.run(&big, &this, &[reference]).is_err());
}
