//! Building folded Stage 1 layers from official-name tensors.

use super::backbone::{BackboneWeights, Block, SparseLayer, Stage};
use super::config::{BN_EPS, FUSER_STRIDES, Stage1Config};
use super::dense::{DenseTailWeights, FoldedConv, FoldedLinear};
use super::fold::{BatchNorm, fold_batch_norm};
use super::names::{BACKBONE, FUSER, HEAD, stage1_selection, stage1_tensors};
use crate::model::weights::{TensorSpec, WeightFile, WeightsError};
use crate::ops::sparse::TAPS;
use crate::ops::sparse_conv::{SparseConvShape, pack_weights};

/// Member of the weights file's `config` metadata that holds the Stage 1 config.
pub const CONFIG_SECTION: &str = "stage1";

/// Reads the four BN tensors under prefix `p`.
fn batch_norm<E>(
    p: &str,
    get: &mut impl FnMut(&str) -> Result<Vec<f32>, E>,
) -> Result<BatchNorm, E> {
    Ok(BatchNorm {
        weight: get(&format!("{p}.weight"))?,
        bias: get(&format!("{p}.bias"))?,
        running_mean: get(&format!("{p}.running_mean"))?,
        running_var: get(&format!("{p}.running_var"))?,
    })
}

/// A linear layer `w_name` (+ optional `bias_name`) folded with the BN under `bn`.
fn linear_bn<E>(
    w_name: &str,
    bias_name: Option<&str>,
    bn: &str,
    (inp, out): (usize, usize),
    get: &mut impl FnMut(&str) -> Result<Vec<f32>, E>,
) -> Result<FoldedLinear, E> {
    let w = get(w_name)?;
    let bias = bias_name.map(&mut *get).transpose()?;
    let (w, b) = fold_batch_norm(&w, bias.as_deref(), &batch_norm(bn, get)?, BN_EPS);
    Ok(FoldedLinear {
        inp,
        out,
        w,
        b,
        relu: true,
    })
}

/// The dense tail's folded weights (conv_out, fuser, head) for `cfg`.
///
/// `get(name)` returns the f32 data of an official-name tensor whose shape
/// the caller has already checked against [`super::names::stage1_tensors`].
pub fn dense_tail_weights<E>(
    cfg: &Stage1Config,
    mut get: impl FnMut(&str) -> Result<Vec<f32>, E>,
) -> Result<DenseTailWeights, E> {
    let get = &mut get;
    let mut conv = |name: &str,
                    bn: &str,
                    cin: usize,
                    cout: usize,
                    ksize: usize,
                    stride: usize|
     -> Result<FoldedConv, E> {
        let (w, b) = fold_batch_norm(&get(name)?, None, &batch_norm(bn, get)?, BN_EPS);
        Ok(FoldedConv {
            cin,
            cout,
            ksize,
            stride,
            w,
            b,
        })
    };
    let conv_out = conv(
        &format!("{BACKBONE}conv_out.conv.weight"),
        &format!("{BACKBONE}conv_out.bn"),
        cfg.bev_in_channels(),
        cfg.bev_channels,
        1,
        1,
    )?;
    let mut fuser = Vec::with_capacity(9);
    let mut cin = 2 * cfg.bev_channels;
    for (i, (&cout, &stride)) in cfg.fuser_channels.iter().zip(&FUSER_STRIDES).enumerate() {
        fuser.push(conv(
            &format!("{FUSER}{i}.conv.weight"),
            &format!("{FUSER}{i}.bn"),
            cin,
            cout,
            3,
            stride,
        )?);
        cin = cout;
    }
    let feat = cfg.feature_width();
    let wlh_mlp = if cfg.box_aware {
        let first = linear_bn(
            &format!("{HEAD}wlh_mlp.0.weight"),
            Some(&format!("{HEAD}wlh_mlp.0.bias")),
            &format!("{HEAD}wlh_mlp.1"),
            (3, cfg.wlh_hidden),
            get,
        )?;
        let second = FoldedLinear {
            inp: cfg.wlh_hidden,
            out: feat,
            w: get(&format!("{HEAD}wlh_mlp.3.weight"))?,
            b: get(&format!("{HEAD}wlh_mlp.3.bias"))?,
            relu: false,
        };
        Some([first, second])
    } else {
        None
    };
    let [h0, h1, h2] = cfg.head_widths;
    let last = FoldedLinear {
        inp: h2,
        out: 6,
        w: get(&format!("{HEAD}regression_head.9.weight"))?,
        b: get(&format!("{HEAD}regression_head.9.bias"))?,
        relu: false,
    };
    let mut hidden = |idx: usize, dims| {
        let w = format!("{HEAD}regression_head.{idx}.weight");
        linear_bn(
            &w,
            None,
            &format!("{HEAD}regression_head.{}", idx + 1),
            dims,
            get,
        )
    };
    let head = [
        hidden(0, (feat, h0))?,
        hidden(3, (h0, h1))?,
        hidden(6, (h1, h2))?,
        last,
    ];
    Ok(DenseTailWeights {
        conv_out,
        fuser,
        wlh_mlp,
        head,
    })
}

/// Stage 1 as loaded from a weights file: its config and folded weights.
#[derive(Clone, Debug)]
pub struct Stage1Weights {
    /// The config stored with the weights.
    pub config: Stage1Config,
    /// The sparse backbone.
    pub backbone: BackboneWeights,
    /// conv_out, the fuser and the head.
    pub dense: DenseTailWeights,
}

/// How a file stores its spconv (3×3×3) conv weights.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SpconvLayout {
    /// spconv 2.x KRSC [out, 3, 3, 3, in] (`ALL_WEIGHT_IS_KRSC`), the loaded layout.
    Krsc,
    /// The legacy spconv 1.x layout [3, 3, 3, in, out] (docs/stage1.md §8.2), converted at load.
    Legacy,
}

impl SpconvLayout {
    fn name(self) -> &'static str {
        match self {
            SpconvLayout::Krsc => "KRSC [out, 3, 3, 3, in]",
            SpconvLayout::Legacy => "legacy [3, 3, 3, in, out]",
        }
    }

    /// The shape in this layout of a spconv weight whose KRSC shape is `krsc`.
    fn shape(self, krsc: &[usize]) -> Vec<usize> {
        match (self, krsc) {
            (SpconvLayout::Legacy, &[out, kd, kh, kw, inp]) => vec![kd, kh, kw, inp, out],
            _ => krsc.to_vec(),
        }
    }
}

/// Whether `spec` is a spconv weight (the only 5-d Stage 1 tensors).
fn is_spconv(spec: &TensorSpec) -> bool {
    spec.shape.len() == 5
}

/// The spconv layout of `file`, a property of the whole file.
///
/// Each spconv weight whose stored shape fits exactly one of the two
/// layouts tells the layout. When both fit (in = out = 3, the only case
/// where `[out,3,3,3,in]` = `[3,3,3,in,out]`) or neither does (a wrong shape,
/// reported later by the check), the tensor tells nothing. The file is
/// legacy if any tensor tells legacy, otherwise KRSC; conv_input (4 input
/// channels) always tells. Tensors telling both layouts are an error.
pub fn spconv_layout(
    file: &WeightFile,
    specs: &[TensorSpec],
) -> Result<SpconvLayout, WeightsError> {
    let mut told: [Option<&str>; 2] = [None, None];
    for spec in specs.iter().filter(|s| is_spconv(s)) {
        let Some(found) = file.shape(&spec.name) else {
            continue;
        };
        let fits = |l: SpconvLayout| found == l.shape(&spec.shape).as_slice();
        match (fits(SpconvLayout::Krsc), fits(SpconvLayout::Legacy)) {
            (true, false) => told[0] = told[0].or(Some(&spec.name)),
            (false, true) => told[1] = told[1].or(Some(&spec.name)),
            _ => {}
        }
    }
    match told {
        [Some(krsc), Some(legacy)] => Err(WeightsError::MixedLayouts {
            path: file.path().to_path_buf(),
            first: krsc.to_string(),
            first_layout: SpconvLayout::Krsc.name().to_string(),
            second: legacy.to_string(),
            second_layout: SpconvLayout::Legacy.name().to_string(),
        }),
        [_, Some(_)] => Ok(SpconvLayout::Legacy),
        _ => Ok(SpconvLayout::Krsc),
    }
}

/// KRSC [out, 27, in] values from legacy [27, in, out] ones.
fn krsc_from_legacy(legacy: &[f32], (inp, out): (usize, usize)) -> Vec<f32> {
    let mut krsc = vec![0.0; legacy.len()];
    for k in 0..TAPS {
        for i in 0..inp {
            for o in 0..out {
                krsc[(o * TAPS + k) * inp + i] = legacy[(k * inp + i) * out + o];
            }
        }
    }
    krsc
}

/// Reads the Stage 1 config (metadata `config` → `stage1`), checks every
/// Stage 1 tensor of `file` at once and folds batch-norm into all layers.
///
/// spconv weights are accepted in KRSC and in the legacy transposed layout
/// (see [`spconv_layout`]); a wrong shape is reported in the file's layout.
pub fn load_stage1(file: &WeightFile) -> Result<Stage1Weights, WeightsError> {
    let config: Stage1Config = file.config_section(CONFIG_SECTION)?;
    let mut specs = stage1_tensors(&config);
    let layout = spconv_layout(file, &specs)?;
    let mut legacy = Vec::new();
    for spec in specs.iter_mut().filter(|s| is_spconv(s)) {
        if layout == SpconvLayout::Legacy {
            legacy.push((spec.name.clone(), (spec.shape[4], spec.shape[0])));
        }
        spec.shape = layout.shape(&spec.shape);
    }
    let set = file.check(&specs, &stage1_selection())?;
    let get = |name: &str| {
        let values = set.get(name)?.to_f32();
        Ok(match legacy.iter().find(|(n, _)| n == name) {
            Some(&(_, dims)) => krsc_from_legacy(&values, dims),
            None => values,
        })
    };
    let backbone = backbone_weights(&config, get)?;
    let dense = dense_tail_weights(&config, get)?;
    Ok(Stage1Weights {
        config,
        backbone,
        dense,
    })
}

/// A spconv layer `w_name` (KRSC [cout, 3, 3, 3, cin]) with optional bias,
/// folded with the BN under `bn` and packed for the sparse conv kernel.
fn sparse_layer<E>(
    w_name: &str,
    bias_name: Option<&str>,
    bn: &str,
    (cin, cout): (usize, usize),
    get: &mut impl FnMut(&str) -> Result<Vec<f32>, E>,
) -> Result<SparseLayer, E> {
    let w = get(w_name)?;
    let bias = bias_name.map(&mut *get).transpose()?;
    let (w, b) = fold_batch_norm(&w, bias.as_deref(), &batch_norm(bn, get)?, BN_EPS);
    let shape = SparseConvShape {
        cin,
        cout,
        relu: false,
    };
    // The caller checked the KRSC shape, so the sizes agree.
    let w = pack_weights(&shape, &w).unwrap_or_default();
    Ok(SparseLayer { cin, cout, w, b })
}

/// SparseBasicBlock `i` of `stage` (width `ch`): conv{1,2} with bias and bn{1,2}.
fn block<E>(
    stage: &str,
    i: usize,
    ch: usize,
    get: &mut impl FnMut(&str) -> Result<Vec<f32>, E>,
) -> Result<Block, E> {
    let p = format!("{BACKBONE}{stage}.{i}");
    let mut conv = |j: usize| {
        let (w, b, bn) = (
            format!("{p}.conv{j}.weight"),
            format!("{p}.conv{j}.bias"),
            format!("{p}.bn{j}"),
        );
        sparse_layer(&w, Some(&b), &bn, (ch, ch), get)
    };
    Ok(Block {
        conv1: conv(1)?,
        conv2: conv(2)?,
    })
}

/// Stage `stage` (conv2..conv4): its stride-2 entry conv cin → ch and blocks 1, 2.
fn strided_stage<E>(
    stage: &str,
    (cin, ch): (usize, usize),
    get: &mut impl FnMut(&str) -> Result<Vec<f32>, E>,
) -> Result<Stage, E> {
    let w = format!("{BACKBONE}{stage}.0.0.weight");
    let down = sparse_layer(&w, None, &format!("{BACKBONE}{stage}.0.1"), (cin, ch), get)?;
    Ok(Stage {
        down: Some(down),
        blocks: [block(stage, 1, ch, get)?, block(stage, 2, ch, get)?],
    })
}

/// The sparse backbone's folded, packed weights for `cfg` (see [`dense_tail_weights`] for `get`).
pub fn backbone_weights<E>(
    cfg: &Stage1Config,
    mut get: impl FnMut(&str) -> Result<Vec<f32>, E>,
) -> Result<BackboneWeights, E> {
    let get = &mut get;
    let c = cfg.backbone_channels;
    let w = format!("{BACKBONE}conv_input.0.weight");
    let conv_input = sparse_layer(&w, None, &format!("{BACKBONE}conv_input.1"), (4, c[0]), get)?;
    let first = Stage {
        down: None,
        blocks: [block("conv1", 0, c[1], get)?, block("conv1", 1, c[1], get)?],
    };
    let stages = [
        first,
        strided_stage("conv2", (c[1], c[2]), get)?,
        strided_stage("conv3", (c[2], c[3]), get)?,
        strided_stage("conv4", (c[3], c[4]), get)?,
    ];
    Ok(BackboneWeights { conv_input, stages })
}
