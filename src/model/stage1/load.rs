//! Building folded Stage 1 layers from official-name tensors.

use super::config::{BN_EPS, FUSER_STRIDES, Stage1Config};
use super::dense::{DenseTailWeights, FoldedConv, FoldedLinear};
use super::fold::{BatchNorm, fold_batch_norm};
use super::names::{BACKBONE, FUSER, HEAD, stage1_selection, stage1_tensors};
use crate::model::weights::{WeightFile, WeightsError};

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

/// Reads the Stage 1 config (metadata `config` → `stage1`), checks every
/// Stage 1 tensor of `file` at once and returns the folded dense tail.
pub fn load_dense_tail(
    file: &WeightFile,
) -> Result<(Stage1Config, DenseTailWeights), WeightsError> {
    let cfg: Stage1Config = file.config_section(CONFIG_SECTION)?;
    let set = file.check(&stage1_tensors(&cfg), &stage1_selection())?;
    let weights = dense_tail_weights(&cfg, |name| set.get(name).map(|t| t.to_f32()))?;
    Ok((cfg, weights))
}
