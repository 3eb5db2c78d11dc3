//! Stage 1 against the PyTorch + spconv reference (train/trajtrack_ref/stage1.py):
//! golden fixtures from train/make_stage1_fixtures.py, small widths.
//! Tolerance: relative L2 error ≤ 1e-4 (f32 chains in both).

use crate::common;
use crate::stage1_common;

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use common::{assert_close, gpu, poison};
use glam::DVec3;
use rand::Rng;
use safetensors::tensor::TensorView;
use safetensors::{Dtype, SafeTensors};
use stage1_common::{clouds, dense_fixture, fixture, fixture_paths, io_tensor, to_global};
use std::sync::OnceLock;
use trajtrack::geometry::{Box3, PointCloud};
use trajtrack::gpu::{AdapterRequest, Gpu, ProgramBuilder};
use trajtrack::model::stage1::backbone::{capacities, sparse_backbone};
use trajtrack::model::stage1::config::Stage1Config;
use trajtrack::model::stage1::dense::dense_tail;
use trajtrack::model::stage1::load::{CONFIG_SECTION, Stage1Weights, load_stage1};
use trajtrack::model::stage1::names::stage1_tensors;
use trajtrack::model::stage1::program::{Stage1Spec, Stage1Tensors};
use trajtrack::model::step::Standalone;
use trajtrack::model::weights::{TensorSelection, TensorSpec, WeightFile, WeightsError};
use trajtrack::ops::sparse::SparseGrid;
use trajtrack::ops::variant::{KernelChoice, KernelVariant};
use trajtrack::ops::voxelize::{CropItem, CropShape, VoxelGrid, crop, voxelize};

#[test]
fn dense_tail_matches_pytorch_reference() {
    let (w, io) = fixture();
    let cfg = &w.config;
    let bev = io_tensor(&io, "bev", &[2, cfg.bev_in_channels(), 16, 16]);
    let wlh = io_tensor(&io, "wlh", &[1, 3]);
    let expected = io_reference(&io, "output", &[1, 6]);

    let mut b = ProgramBuilder::new(gpu());
    let tb = b.constant("bev", &bev);
    let tw = b.constant("wlh", &wlh);
    let out = dense_tail(&mut b, cfg, &w.dense, 1, tb, tw).unwrap();
    b.read_back(out);
    let mut p = b.build().unwrap();
    p.write(out, &poison(6)).unwrap();
    p.run().unwrap();
    let got = p.read::<f32>(out);
    print_max_relative("dense tail output", got, &expected);
    assert_close("dense tail vs PyTorch", got, &expected, 1e-4);
    assert_offset_within(got, &expected, OFFSET_TOL_M);
}

/// Tolerance on the (dx, dy, dz) offset, metres.
const OFFSET_TOL_M: f64 = 1e-4;

/// Asserts |dx|, |dy|, |dz| errors (the first three outputs) ≤ `tol` metres.
fn assert_offset_within(out: &[f32], reference: &[f64], tol: f64) {
    let err = (0..3)
        .map(|i| (out[i] as f64 - reference[i]).abs())
        .fold(0.0, f64::max);
    eprintln!("offset: max abs error {err:.3e} m (tolerance {tol:.0e} m)");
    assert!(err <= tol, "offset error {err:.3e} m exceeds {tol:.0e} m");
}

/// The reference tensor `name` of the fixture, as f64.
fn io_reference(io: &WeightFile, name: &str, shape: &[usize]) -> Vec<f64> {
    io_tensor(io, name, shape)
        .iter()
        .map(|&v| v as f64)
        .collect()
}

/// One sparse stage's GPU output: site keys and features [sites, C].
struct StageOutput {
    grid: SparseGrid,
    keys: Vec<u32>,
    features: Vec<f32>,
}

/// The test device (`common::gpu`'s adapter, timestamps on) with the
/// tiled kernel variant forced through the request
/// (docs/gpu-runtime.md §5.3), for the golden comparisons under it.
fn tiled_gpu() -> &'static Gpu {
    static GPU: OnceLock<Gpu> = OnceLock::new();
    GPU.get_or_init(|| {
        let request = AdapterRequest::from_env()
            .with_profile(true)
            .with_kernels(KernelChoice::Forced(KernelVariant::Tiled));
        let gpu = Gpu::new(&request).unwrap_or_else(|e| panic!("no GPU adapter: {e}"));
        eprintln!("adapter: {}", gpu.describe());
        gpu
    })
}

/// The GPU BEV map [2, C·D, 16, 16] and every sparse stage's output for
/// the fixture's two crops under `w`, on `gpu`.
fn backbone_outputs(
    gpu: &'static Gpu,
    w: &Stage1Weights,
    io: &WeightFile,
) -> (Vec<f32>, Vec<StageOutput>) {
    // The fixture's crops are already in the reference box frame, so the GPU
    // crop uses the identity box; then voxelize → backbone → dense BEV.
    let cfg = &w.config;
    let (prev, this) = clouds(io);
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
    let mut b = ProgramBuilder::new(gpu);
    let tc = b.constant("cloud", &cloud);
    let ti = b.constant("items", &items);
    let shape = CropShape {
        batch: 2,
        cloud_points: n.0 + n.1,
        range: cfg.point_cloud_range,
    };
    let cropped = crop(&mut b, &shape, tc, ti).unwrap();
    let out =
        sparse_backbone(&mut b, cfg, &w.backbone, &cropped, capacities(cfg, 2, 4096)).unwrap();
    b.read_back(out.bev);
    for (set, &f) in out.sets.iter().zip(&out.features) {
        for t in [set.count, set.keys, f] {
            b.read_back(t);
        }
    }
    let mut p = b.build().unwrap();
    p.run().unwrap();
    let stages = out
        .sets
        .iter()
        .zip(&out.features)
        .zip(&cfg.backbone_channels[1..])
        .map(|((set, &f), &c)| {
            let count = p.read::<u32>(set.count);
            assert_eq!(count[2], 0, "a stage overflowed its capacity");
            let sites = count[0] as usize;
            StageOutput {
                grid: set.grid,
                keys: p.read::<u32>(set.keys)[..sites].to_vec(),
                features: p.read::<f32>(f)[..sites * c].to_vec(),
            }
        })
        .collect();
    (p.read(out.bev).to_vec(), stages)
}

/// The GPU BEV map of the fixture's two crops under `w`.
fn backbone_bev(w: &Stage1Weights, io: &WeightFile) -> Vec<f32> {
    backbone_outputs(gpu(), w, io).0
}

/// Prints max |out − ref| / max |ref|, the per-layer figure of the report.
fn print_max_relative(what: &str, out: &[f32], reference: &[f64]) {
    let max_abs = out
        .iter()
        .zip(reference)
        .map(|(&o, &r)| (o as f64 - r).abs())
        .fold(0.0, f64::max);
    let scale = reference.iter().map(|r| r.abs()).fold(0.0, f64::max);
    eprintln!(
        "{what}: max abs error / max |ref| = {:.3e}",
        max_abs / scale
    );
}

/// The GPU rows of `stage` in the order of spconv's sites of stage `name`
/// (the fixture's `{name}.coords`); panics if the active sets differ.
fn rows_in_spconv_order(io: &WeightFile, name: &str, stage: &StageOutput, c: usize) -> Vec<f32> {
    let sites = stage.keys.len();
    let spec = TensorSpec::int64(format!("{name}.coords"), &[sites, 4]);
    let selection = TensorSelection {
        scope: spec.name.clone(),
        ..Default::default()
    };
    let coords = io
        .check(std::slice::from_ref(&spec), &selection)
        .unwrap_or_else(|e| panic!("{name}: the GPU has {sites} sites, spconv not: {e}"))
        .get(&spec.name)
        .unwrap()
        .to_f64();
    let row_of: HashMap<u32, usize> = stage
        .keys
        .iter()
        .enumerate()
        .map(|(i, &k)| (k, i))
        .collect();
    let mut rows = Vec::with_capacity(sites * c);
    for site in coords.chunks_exact(4) {
        let [b, z, y, x] = [0, 1, 2, 3].map(|i| site[i] as usize);
        let row = row_of
            .get(&stage.grid.key(b, z, y, x))
            .unwrap_or_else(|| panic!("{name}: spconv site {site:?} is not active on the GPU"));
        rows.extend_from_slice(&stage.features[row * c..(row + 1) * c]);
    }
    rows
}

#[test]
fn every_sparse_stage_matches_pytorch_spconv_reference() {
    sparse_stages_match_spconv(gpu());
}

#[test]
fn every_sparse_stage_matches_spconv_with_tiled_kernels() {
    sparse_stages_match_spconv(tiled_gpu());
}

/// The same active sites (b, z, y, x) as spconv and the same features
/// site by site, for each stage; then the dense BEV of the last stage.
fn sparse_stages_match_spconv(gpu: &'static Gpu) {
    let (w, io) = fixture();
    let cfg = &w.config;
    let (bev, stages) = backbone_outputs(gpu, &w, &io);
    for (k, (stage, &c)) in stages.iter().zip(&cfg.backbone_channels[1..]).enumerate() {
        let name = format!("sparse.conv{}", k + 1);
        let rows = rows_in_spconv_order(&io, &name, stage, c);
        let expected = io_reference(&io, &format!("{name}.features"), &[stage.keys.len(), c]);
        print_max_relative(&name, &rows, &expected);
        assert_close(&format!("{name} vs spconv"), &rows, &expected, 1e-4);
    }
    let expected = io_reference(&io, "bev", &[2, cfg.bev_in_channels(), 16, 16]);
    print_max_relative("bev", &bev, &expected);
    assert_close("sparse backbone BEV vs spconv", &bev, &expected, 1e-4);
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
    let err = load_stage1(&file).expect_err("must fail");
    assert!(err.to_string().contains("stage1"), "{err}");
}

#[test]
fn a_whole_stage1_step_matches_the_reference_and_moves_the_box() {
    whole_step_matches_the_reference(gpu());
}

#[test]
fn a_whole_stage1_step_matches_the_reference_with_tiled_kernels() {
    whole_step_matches_the_reference(tiled_gpu());
}

/// Puts the fixture's box-frame crops back into a global frame around a
/// reference box; the program on `gpu` must crop them back, run both
/// stages of the network in one submit and apply c + R·(dx, dy, dz).
fn whole_step_matches_the_reference(gpu: &'static Gpu) {
    let (w, io) = fixture();
    let reference = Box3::new(DVec3::new(20.0, 5.0, 0.8), DVec3::new(1.9, 4.5, 1.6), 0.4);
    let (prev, this) = clouds(&io);
    let (prev, this) = (to_global(&reference, prev), to_global(&reference, this));
    // 4096 rows: both targets' crops of both frames, shared.
    let mut step = Standalone::<Stage1Tensors>::new(gpu, Stage1Spec::new(&w, 2, 4096)).unwrap();
    // Two targets with the same box: batching must not mix them.
    let out = step
        .run_clouds(&prev, &this, &[reference, reference])
        .unwrap();
    let expected = io_reference(&io, "output", &[1, 6]);
    assert_close("Stage 1 step vs PyTorch", &out[0].raw, &expected, 1e-3);
    assert_offset_within(&out[0].raw, &expected, OFFSET_TOL_M);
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
    assert!(step.run_clouds(&prev, &this, &[reference; 3]).is_err());
    // 4000 points at the box centre: more than the 4096 rows hold with the
    // current frame and the unused target.
    let big = PointCloud::from_points(vec![[20.0, 5.0, 0.8, 0.0]; 4000]);
    assert!(step.run_clouds(&big, &this, &[reference]).is_err());
}

/// Relative L2 tolerance of voxel means against the f64 NumPy means.
const MEAN_TOL: f64 = 1e-6;

#[test]
fn a_crop_of_more_than_8192_points_matches_the_reference_uncut() {
    // The released model voxelizes every point of a crop. The dense
    // fixture's current crop holds more than 8,192 points: its voxel means
    // (GPU crop + voxelize, all points) and the whole step's output must
    // match PyTorch (which saw all of them; an 8,192-point cap moves the
    // output by ~3e-2, see train/make_stage1_fixtures.py).
    let (w, _) = fixture();
    let io = dense_fixture();
    let cfg = &w.config;
    let (prev, this) = clouds(&io);
    let n = this.len();
    assert!(n > 8192, "{n} points");

    // Voxel means of the current crop, one batch item, identity box.
    let identity = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    let mut b = ProgramBuilder::new(gpu());
    let tc = b.constant("cloud", this.as_flat());
    let ti = b.constant("items", &[CropItem::new([0.0; 3], identity, 0, n as u32)]);
    let shape = CropShape {
        batch: 1,
        cloud_points: n,
        range: cfg.point_cloud_range,
    };
    let cropped = crop(&mut b, &shape, tc, ti).unwrap();
    let [d, h, wd] = cfg.grid_size;
    let grid = SparseGrid {
        batch: 1,
        d,
        h,
        w: wd,
    };
    let vg = VoxelGrid::from_range(cfg.point_cloud_range, cfg.voxel_size);
    let vox = voxelize(&mut b, "voxels", &vg, grid, n, &cropped).unwrap();
    for t in [cropped.counts, vox.set.count, vox.set.keys, vox.feat] {
        b.read_back(t);
    }
    let mut p = b.build().unwrap();
    p.write(vox.feat, &poison(n * 4)).unwrap();
    p.run().unwrap();
    assert_eq!(
        p.read::<u32>(cropped.counts),
        &[n as u32, 0],
        "every point is kept"
    );
    let sites = p.read::<u32>(vox.set.count)[0] as usize;
    let coords = io
        .check(
            &[TensorSpec::int64("voxel_coords", &[sites, 3])],
            &TensorSelection {
                scope: "voxel_coords".into(),
                ..Default::default()
            },
        )
        .unwrap_or_else(|e| panic!("the GPU has {sites} voxels, NumPy not: {e}"))
        .get("voxel_coords")
        .unwrap()
        .to_f64();
    let keys: Vec<u32> = coords
        .chunks_exact(3)
        .map(|c| grid.key(0, c[0] as usize, c[1] as usize, c[2] as usize))
        .collect();
    assert_eq!(
        &p.read::<u32>(vox.set.keys)[..sites],
        &keys[..],
        "voxel keys"
    );
    let expected = io_reference(&io, "voxel_features", &[sites, 4]);
    let got = &p.read::<f32>(vox.feat)[..sites * 4];
    print_max_relative("dense voxel means", got, &expected);
    assert_close("dense voxel means vs NumPy", got, &expected, MEAN_TOL);

    // The whole step in a global frame: every point reaches the network.
    let reference = Box3::new(DVec3::new(12.0, -3.0, 0.8), DVec3::new(1.9, 4.5, 1.6), -0.2);
    let (prev, this) = (to_global(&reference, prev), to_global(&reference, this));
    let mut step =
        Standalone::<Stage1Tensors>::new(gpu(), Stage1Spec::new(&w, 1, prev.len() + n)).unwrap();
    let out = step.run_clouds(&prev, &this, &[reference]).unwrap();
    assert_eq!(out[0].crop_points, [prev.len() as u32, n as u32]);
    let expected = io_reference(&io, "output", &[1, 6]);
    assert_close(
        "dense Stage 1 step vs PyTorch",
        &out[0].raw,
        &expected,
        1e-3,
    );
    assert_offset_within(&out[0].raw, &expected, OFFSET_TOL_M);
}

/// A tensor to serialize: name, dtype, shape, raw little-endian bytes.
type RawTensor = (String, Dtype, Vec<usize>, Vec<u8>);

/// The tensors and the `config` metadata of a weights file.
fn raw_tensors(path: &Path) -> (Vec<RawTensor>, String) {
    let bytes = std::fs::read(path).unwrap();
    let (_, metadata) = SafeTensors::read_metadata(&bytes).unwrap();
    let config = metadata.metadata().as_ref().unwrap()["config"].clone();
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let tensors = st
        .iter()
        .map(|(n, v)| {
            let raw = (v.dtype(), v.shape().to_vec(), v.data().to_vec());
            (n.to_string(), raw.0, raw.1, raw.2)
        })
        .collect();
    (tensors, config)
}

/// Writes `tensors` to a temporary safetensors file named after `tag`.
fn write_temp(tag: &str, tensors: &[RawTensor], config: &str) -> PathBuf {
    let views: Vec<(String, TensorView)> = tensors
        .iter()
        .map(|(n, d, s, b)| (n.clone(), TensorView::new(*d, s.clone(), b).unwrap()))
        .collect();
    let metadata = HashMap::from([("config".to_string(), config.to_string())]);
    let path = std::env::temp_dir().join(format!(
        "trajtrack-stage1-{tag}-{}.safetensors",
        std::process::id()
    ));
    safetensors::serialize_to_file(views, Some(metadata), &path).unwrap();
    path
}

/// Loads a temporary file and removes it.
fn load_temp(path: PathBuf) -> Result<Stage1Weights, WeightsError> {
    let file = WeightFile::open(&path).unwrap();
    std::fs::remove_file(&path).unwrap();
    load_stage1(&file)
}

/// A spconv weight [out, 3, 3, 3, in] rewritten in the legacy layout
/// [3, 3, 3, in, out]: legacy[k, i, o] = krsc[o, k, i].
fn to_legacy(t: &mut RawTensor) {
    let (out, inp) = (t.2[0], t.2[4]);
    let v: Vec<[u8; 4]> = t.3.chunks_exact(4).map(|c| c.try_into().unwrap()).collect();
    let mut legacy = Vec::with_capacity(t.3.len());
    for k in 0..27 {
        for i in 0..inp {
            for o in 0..out {
                legacy.extend(v[(o * 27 + k) * inp + i]);
            }
        }
    }
    t.2 = vec![3, 3, 3, inp, out];
    t.3 = legacy;
}

fn is_spconv(t: &RawTensor) -> bool {
    t.2.len() == 5
}

/// Every folded sparse layer's packed weights and bias, in order.
fn sparse_layers(w: &Stage1Weights) -> Vec<(&[f32], &[f32])> {
    let bb = &w.backbone;
    let mut layers = vec![&bb.conv_input];
    for stage in &bb.stages {
        layers.extend(&stage.down);
        for blk in &stage.blocks {
            layers.extend([&blk.conv1, &blk.conv2]);
        }
    }
    layers
        .into_iter()
        .map(|l| (l.w.as_slice(), l.b.as_slice()))
        .collect()
}

#[test]
fn legacy_spconv_layout_is_converted_at_load() {
    // The fixture rewritten with every spconv weight in the legacy layout
    // must load to bit-identical folded weights and the same BEV output.
    let (w, io) = fixture();
    let (weights, _) = fixture_paths();
    let (mut tensors, config) = raw_tensors(&weights);
    tensors
        .iter_mut()
        .filter(|t| is_spconv(t))
        .for_each(to_legacy);
    let legacy = load_temp(write_temp("legacy", &tensors, &config)).unwrap();
    assert_eq!(sparse_layers(&legacy), sparse_layers(&w));
    assert_close(
        "legacy-layout sparse backbone vs spconv",
        &backbone_bev(&legacy, &io),
        &io_reference(&io, "bev", &[2, w.config.bev_in_channels(), 16, 16]),
        1e-4,
    );

    // A wrong shape is still reported by name, in the file's layout.
    let name = "backbone.backbone.conv2.0.0.weight";
    let t = tensors.iter_mut().find(|t| t.0 == name).unwrap();
    t.2.swap(3, 4);
    let expected = vec![3, 3, 3, t.2[4], t.2[3]];
    let found = t.2.clone();
    let err = load_temp(write_temp("legacy-bad", &tensors, &config)).unwrap_err();
    let WeightsError::Tensors { report, .. } = &err else {
        panic!("expected a tensor report, got {err}");
    };
    let m = &report.mismatched;
    assert_eq!(m.len(), 1, "{err}");
    assert_eq!(
        (m[0].name.as_str(), &m[0].expected, &m[0].found),
        (name, &expected, &found)
    );
    assert!(err.to_string().contains(name), "{err}");
}

#[test]
fn one_file_holds_one_spconv_layout() {
    // conv_input in KRSC but conv2's entry conv in the legacy layout.
    let (weights, _) = fixture_paths();
    let (mut tensors, config) = raw_tensors(&weights);
    let name = "backbone.backbone.conv2.0.0.weight";
    to_legacy(tensors.iter_mut().find(|t| t.0 == name).unwrap());
    let err = load_temp(write_temp("mixed", &tensors, &config)).unwrap_err();
    let WeightsError::MixedLayouts { first, second, .. } = &err else {
        panic!("expected mixed layouts, got {err}");
    };
    assert_eq!(first, "backbone.backbone.conv_input.0.weight");
    assert_eq!(second, name);
}

#[test]
fn square_three_channel_spconv_weights_follow_the_files_layout() {
    // With in = out = 3 both layouts have the shape [3, 3, 3, 3, 3]; such a
    // tensor follows the layout the other spconv weights (at least
    // conv_input, 4 → c0) tell. Random weights for a 3-wide backbone,
    // written once in KRSC and once in the legacy layout, must fold alike.
    let mut cfg = Stage1Config::preset("lite-car").unwrap();
    cfg.backbone_channels = [3; 5];
    let mut rng = common::rng("square spconv weights");
    let tensors: Vec<RawTensor> = stage1_tensors(&cfg)
        .iter()
        .map(|s| {
            let v: Vec<f32> = if s.name.ends_with("running_var") {
                (0..s.numel()).map(|_| rng.random_range(0.5..1.5)).collect()
            } else {
                common::uniform(&mut rng, s.numel())
            };
            let bytes = v.iter().flat_map(|x| x.to_le_bytes()).collect();
            (s.name.clone(), Dtype::F32, s.shape.clone(), bytes)
        })
        .collect();
    let config = serde_json::json!({ CONFIG_SECTION: cfg }).to_string();
    let krsc = load_temp(write_temp("square-krsc", &tensors, &config)).unwrap();
    let mut legacy_tensors = tensors.clone();
    legacy_tensors
        .iter_mut()
        .filter(|t| is_spconv(t))
        .for_each(to_legacy);
    let square = "backbone.backbone.conv1.0.conv1.weight";
    let square = legacy_tensors.iter().find(|t| t.0 == square).unwrap();
    assert_eq!(square.2, [3, 3, 3, 3, 3], "a square block conv");
    let legacy = load_temp(write_temp("square-legacy", &legacy_tensors, &config)).unwrap();
    assert_eq!(sparse_layers(&legacy), sparse_layers(&krsc));
}
