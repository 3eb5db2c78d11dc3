//! The sparse 3D backbone of Stage 1 on the GPU (docs/stage1.md §3, §4):
//! voxelization of the cropped points, conv_input, four stages of
//! SparseBasicBlocks (stages 2–4 entered by a k3 s2 p1 SparseConv3d) and the
//! scatter of the last stage to the dense BEV map [batch, C·D, H, W].

use super::config::Stage1Config;
use crate::gpu::{GpuError, ProgramBuilder, TensorId};
use crate::ops::sparse::{ActiveSet, SparseGrid, strided_set, subm_table};
use crate::ops::sparse_conv::{SparseConvShape, sparse_conv, to_dense_bev};
use crate::ops::voxelize::{Cropped, VoxelGrid, voxelize};

/// A folded sparse conv: weights packed [27, cin, cout] (see
/// [`crate::ops::sparse_conv::pack_weights`]) and the folded bias.
#[derive(Clone, Debug)]
pub struct SparseLayer {
    /// Input channels.
    pub cin: usize,
    /// Output channels.
    pub cout: usize,
    /// Packed weights [27, cin, cout].
    pub w: Vec<f32>,
    /// Bias `[cout]` (BN folded).
    pub b: Vec<f32>,
}

/// One SparseBasicBlock: conv1 (+BN+ReLU), conv2 (+BN), + identity, ReLU.
#[derive(Clone, Debug)]
pub struct Block {
    /// First submanifold conv.
    pub conv1: SparseLayer,
    /// Second submanifold conv, followed by the residual add.
    pub conv2: SparseLayer,
}

/// One stage: an optional stride-2 entry conv and two blocks.
#[derive(Clone, Debug)]
pub struct Stage {
    /// The SparseConv3d k3 s2 p1 (+BN+ReLU) entering the stage (stages 2–4).
    pub down: Option<SparseLayer>,
    /// Its two SparseBasicBlocks.
    pub blocks: [Block; 2],
}

/// All folded backbone weights.
#[derive(Clone, Debug)]
pub struct BackboneWeights {
    /// conv_input: SubM 4 → c0 (+BN+ReLU).
    pub conv_input: SparseLayer,
    /// conv1 .. conv4.
    pub stages: [Stage; 4],
}

/// Site capacities per stage for `batch` items (two per target): generous
/// for stage 0, and sized for the growth a stride-2 conv causes on surface
/// scenes (docs/stage1.md §4.4); the last stage is bounded by its grid.
pub fn capacities(cfg: &Stage1Config, batch: usize, voxels_per_item: usize) -> [usize; 4] {
    let shapes = cfg.stage_shapes();
    let grid = |s: [usize; 3]| batch * s[0] * s[1] * s[2];
    let v = batch * voxels_per_item;
    [
        v.min(grid(shapes[0])),
        (2 * v).min(grid(shapes[1])),
        v.min(grid(shapes[2])),
        v.min(grid(shapes[3])),
    ]
}

/// Output tensors of [`sparse_backbone`].
#[derive(Clone, Debug)]
pub struct BackboneOutput {
    /// Dense BEV [batch, C·D, H, W], channel c·D + d.
    pub bev: TensorId,
    /// The active set of every stage (its `count` holds the overflow flag).
    pub sets: Vec<ActiveSet>,
    /// Each stage's output features [set cap, C] (conv1 .. conv4), rows in
    /// the order of its set's sorted keys.
    pub features: Vec<TensorId>,
}

#[allow(clippy::too_many_arguments)]
fn conv(
    b: &mut ProgramBuilder,
    name: &str,
    layer: &SparseLayer,
    relu: bool,
    input_cap: usize,
    (set, nbr): (&ActiveSet, TensorId),
    x: TensorId,
    residual: Option<TensorId>,
) -> Result<TensorId, GpuError> {
    let s = SparseConvShape {
        cin: layer.cin,
        cout: layer.cout,
        relu,
    };
    let w = b.constant(format!("{name}.w"), &layer.w);
    let bias = b.constant(format!("{name}.b"), &layer.b);
    let y = b.tensor(format!("{name}.out"), set.cap * layer.cout);
    sparse_conv(b, &s, input_cap, set, nbr, x, w, bias, residual, y)?;
    Ok(y)
}

fn blocks(
    b: &mut ProgramBuilder,
    name: &str,
    stage: &Stage,
    table: (&ActiveSet, TensorId),
    mut x: TensorId,
) -> Result<TensorId, GpuError> {
    let cap = table.0.cap;
    for (i, blk) in stage.blocks.iter().enumerate() {
        let h = conv(
            b,
            &format!("{name}.{i}.conv1"),
            &blk.conv1,
            true,
            cap,
            table,
            x,
            None,
        )?;
        x = conv(
            b,
            &format!("{name}.{i}.conv2"),
            &blk.conv2,
            true,
            cap,
            table,
            h,
            Some(x),
        )?;
    }
    Ok(x)
}

/// Appends the backbone over `cropped` (batch items = targets × 2 frames,
/// item 2t = previous and 2t + 1 = current frame of target t).
pub fn sparse_backbone(
    b: &mut ProgramBuilder,
    cfg: &Stage1Config,
    w: &BackboneWeights,
    cropped: &Cropped,
    caps: [usize; 4],
) -> Result<BackboneOutput, GpuError> {
    let [d, h, wd] = cfg.grid_size;
    let grid = SparseGrid {
        batch: cropped.batch,
        d,
        h,
        w: wd,
    };
    let vg = VoxelGrid::from_range(cfg.point_cloud_range, cfg.voxel_size);
    b.scope(Some("voxelize"));
    let vox = voxelize(b, "voxels", &vg, grid, caps[0], cropped)?;
    let mut set = vox.set;
    let mut nbr = subm_table(b, "stage0", &set)?;
    b.scope(Some("sparse stage 1"));
    let mut x = conv(
        b,
        "conv_input",
        &w.conv_input,
        true,
        set.cap,
        (&set, nbr),
        vox.feat,
        None,
    )?;
    x = blocks(b, "conv1", &w.stages[0], (&set, nbr), x)?;
    let mut sets = vec![set];
    let mut features = vec![x];
    const SCOPES: [&str; 3] = ["sparse stage 2", "sparse stage 3", "sparse stage 4"];
    for (i, stage) in w.stages.iter().enumerate().skip(1) {
        b.scope(Some(SCOPES[i - 1]));
        let name = format!("conv{}", i + 1);
        let (out, down_nbr) = strided_set(b, &format!("{name}.set"), &set, caps[i])?;
        let down = stage.down.as_ref().ok_or_else(|| GpuError::Shape {
            tensor: name.clone(),
            message: "stage without its stride-2 conv".to_string(),
        })?;
        x = conv(
            b,
            &format!("{name}.0"),
            down,
            true,
            set.cap,
            (&out, down_nbr),
            x,
            None,
        )?;
        set = out;
        nbr = subm_table(b, &name, &set)?;
        x = blocks(b, &name, stage, (&set, nbr), x)?;
        sets.push(set);
        features.push(x);
    }
    let c4 = cfg.backbone_channels[4];
    let [ds, hs, ws] = cfg.stage_shapes()[3];
    let bev = b.tensor("bev", cropped.batch * c4 * ds * hs * ws);
    b.scope(Some("to_bev"));
    to_dense_bev(b, &set, c4, x, bev)?;
    b.scope(None);
    Ok(BackboneOutput {
        bev,
        sets,
        features,
    })
}
