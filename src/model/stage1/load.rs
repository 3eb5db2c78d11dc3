//! Building folded Stage 1 layers from official-name tensors.

use super::backbone::{BackboneWeights, Block, Stage};
use super::config::{BN_EPS, FUSER_STRIDES, Stage1Config};
use super::dense::DenseTailWeights;
use super::fold::{BatchNorm, fold_batch_norm};
use super::names::{BACKBONE, FUSER, HEAD, stage1_selection, stage1_tensors};
use crate::model::nn::{Conv2d, Linear, ParamSource, SparseConv3d};
use crate::model::weights::{TensorSet, TensorSpec, WeightFile, WeightsError};
use crate::ops::sparse::TAPS;

/// Member of the weights file's `config` metadata that holds the Stage 1 config.
pub const CONFIG_SECTION: &str = "stage1";

/// Reads the four BN tensors of `c` channels under prefix `p`.
fn batch_norm<S: ParamSource<f32>>(p: &str, c: usize, src: &mut S) -> Result<BatchNorm, S::Error> {
    Ok(BatchNorm {
        weight: src.take(&format!("{p}.weight"), &[c])?,
        bias: src.take(&format!("{p}.bias"), &[c])?,
        running_mean: src.take(&format!("{p}.running_mean"), &[c])?,
        running_var: src.take(&format!("{p}.running_var"), &[c])?,
    })
}

/// A weight of `shape` (output channel first) with an optional bias, folded
/// with the BN under `bn`.
fn folded<S: ParamSource<f32>>(
    w_name: &str,
    bias_name: Option<&str>,
    bn: &str,
    shape: &[usize],
    src: &mut S,
) -> Result<(Vec<f32>, Vec<f32>), S::Error> {
    let c = shape[0];
    let w = src.take(w_name, shape)?;
    let bias = bias_name.map(|n| src.take(n, &[c])).transpose()?;
    Ok(fold_batch_norm(
        &w,
        bias.as_deref(),
        &batch_norm(bn, c, src)?,
        BN_EPS,
    ))
}

/// A linear layer `w_name` (+ optional `bias_name`) folded with the BN under
/// `bn`, then ReLU.
fn linear_bn<S: ParamSource<f32>>(
    w_name: &str,
    bias_name: Option<&str>,
    bn: &str,
    (inp, out): (usize, usize),
    src: &mut S,
) -> Result<Linear, S::Error> {
    let (w, b) = folded(w_name, bias_name, bn, &[out, inp], src)?;
    Ok(Linear {
        inp,
        out,
        w,
        b,
        relu: true,
    })
}

/// Stage 1's tensors of a checked set in f32; spconv weights stored in the
/// legacy layout (name, (in, out)) are converted to KRSC.
struct FileSource<'a> {
    set: &'a TensorSet,
    legacy: Vec<(String, (usize, usize))>,
}

impl ParamSource<f32> for FileSource<'_> {
    type Error = WeightsError;

    fn take(&mut self, name: &str, shape: &[usize]) -> Result<Vec<f32>, WeightsError> {
        let values = ParamSource::<f32>::take(&mut &*self.set, name, shape)?;
        Ok(match self.legacy.iter().find(|(n, _)| n == name) {
            Some(&(_, dims)) => krsc_from_legacy(&values, dims),
            None => values,
        })
    }
}

/// The dense tail's folded weights (conv_out, fuser, head) for `cfg`, from
/// official-name tensors whose shapes the source has checked against
/// [`super::names::stage1_tensors`].
pub fn dense_tail_weights<S: ParamSource<f32>>(
    cfg: &Stage1Config,
    src: &mut S,
) -> Result<DenseTailWeights, S::Error> {
    let mut conv = |name: &str,
                    bn: &str,
                    cin: usize,
                    cout: usize,
                    ksize: usize,
                    stride: usize|
     -> Result<Conv2d, S::Error> {
        let (w, b) = folded(name, None, bn, &[cout, cin, ksize, ksize], src)?;
        Ok(Conv2d {
            cin,
            cout,
            ksize,
            stride,
            w,
            b,
            relu: true,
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
            src,
        )?;
        let second = Linear::load(
            src,
            &format!("{HEAD}wlh_mlp.3"),
            (cfg.wlh_hidden, feat),
            false,
        )?;
        Some([first, second])
    } else {
        None
    };
    let [h0, h1, h2] = cfg.head_widths;
    let last = Linear::load(src, &format!("{HEAD}regression_head.9"), (h2, 6), false)?;
    let mut hidden = |idx: usize, dims| {
        let w = format!("{HEAD}regression_head.{idx}.weight");
        linear_bn(
            &w,
            None,
            &format!("{HEAD}regression_head.{}", idx + 1),
            dims,
            src,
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
    let mut src = FileSource { set: &set, legacy };
    let backbone = backbone_weights(&config, &mut src)?;
    let dense = dense_tail_weights(&config, &mut src)?;
    Ok(Stage1Weights {
        config,
        backbone,
        dense,
    })
}

/// A spconv layer `w_name` (KRSC [cout, 3, 3, 3, cin]) with optional bias,
/// folded with the BN under `bn`, then ReLU.
fn sparse_layer<S: ParamSource<f32>>(
    w_name: &str,
    bias_name: Option<&str>,
    bn: &str,
    (cin, cout): (usize, usize),
    src: &mut S,
) -> Result<SparseConv3d, S::Error> {
    let (w, b) = folded(w_name, bias_name, bn, &[cout, 3, 3, 3, cin], src)?;
    Ok(SparseConv3d {
        cin,
        cout,
        w,
        b,
        relu: true,
    })
}

/// SparseBasicBlock `i` of `stage` (width `ch`): conv{1,2} with bias and bn{1,2}.
fn block<S: ParamSource<f32>>(
    stage: &str,
    i: usize,
    ch: usize,
    src: &mut S,
) -> Result<Block, S::Error> {
    let p = format!("{BACKBONE}{stage}.{i}");
    let mut conv = |j: usize| {
        let (w, b, bn) = (
            format!("{p}.conv{j}.weight"),
            format!("{p}.conv{j}.bias"),
            format!("{p}.bn{j}"),
        );
        sparse_layer(&w, Some(&b), &bn, (ch, ch), src)
    };
    Ok(Block {
        conv1: conv(1)?,
        conv2: conv(2)?,
    })
}

/// Stage `stage` (conv2..conv4): its stride-2 entry conv cin → ch and blocks 1, 2.
fn strided_stage<S: ParamSource<f32>>(
    stage: &str,
    (cin, ch): (usize, usize),
    src: &mut S,
) -> Result<Stage, S::Error> {
    let w = format!("{BACKBONE}{stage}.0.0.weight");
    let down = sparse_layer(&w, None, &format!("{BACKBONE}{stage}.0.1"), (cin, ch), src)?;
    Ok(Stage {
        down: Some(down),
        blocks: [block(stage, 1, ch, src)?, block(stage, 2, ch, src)?],
    })
}

/// The sparse backbone's folded, packed weights for `cfg` (see
/// [`dense_tail_weights`] for `src`).
pub fn backbone_weights<S: ParamSource<f32>>(
    cfg: &Stage1Config,
    src: &mut S,
) -> Result<BackboneWeights, S::Error> {
    let c = cfg.backbone_channels;
    let w = format!("{BACKBONE}conv_input.0.weight");
    let conv_input = sparse_layer(&w, None, &format!("{BACKBONE}conv_input.1"), (4, c[0]), src)?;
    let first = Stage {
        down: None,
        blocks: [block("conv1", 0, c[1], src)?, block("conv1", 1, c[1], src)?],
    };
    let stages = [
        first,
        strided_stage("conv2", (c[1], c[2]), src)?,
        strided_stage("conv3", (c[2], c[3]), src)?,
        strided_stage("conv4", (c[3], c[4]), src)?,
    ];
    Ok(BackboneWeights { conv_input, stages })
}
