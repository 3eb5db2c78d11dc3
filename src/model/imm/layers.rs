//! IMM building blocks (docs/imm.md §3) in f64: parameters under their official
//! names and the CPU reference forward of each block.
//!
//! Activations are row-major `[rows, width]` slices. Every block is loaded
//! through a [`ParamSource`], so the weight-name table and the loader are the
//! same code and cannot drift apart; the linear layers are
//! [`crate::model::nn::Linear`], the attention [`crate::model::nn::Attention`]
//! and the norms [`crate::model::nn::LayerNorm`], all in f64.

use crate::model::nn::{Attention, LayerNorm, Linear, ParamSource};
use crate::model::weights::WeightsError;

/// Random unit-scale parameters, for timing and tests: matrices
/// U(±√(3/fan_in)), LayerNorm weights 1 ± 0.2, other vectors U(±0.2), and
/// the sinusoidal `pe` buffers as the released code computes them.
pub(crate) struct RandomSource<'r, R: rand::Rng> {
    pub rng: &'r mut R,
    /// Matrix entries rounded to the half-exact grid ([`HALF_EXACT_STEP`]).
    pub half_exact: bool,
}

/// The grid of half-exact matrix entries: k · 2⁻³, |k| ≤ 2
/// ([`HALF_EXACT_MAX_K`]). A sum of d products of two such entries is a
/// multiple of 2⁻⁶ below 4d · 2⁻⁶, which has at most 11 significant bits,
/// so it is exact in f16, for d ≤ 512.
const HALF_EXACT_STEP: f64 = 0.125;

/// The largest |k| of the half-exact grid.
const HALF_EXACT_MAX_K: f64 = 2.0;

impl<R: rand::Rng> ParamSource<f64> for RandomSource<'_, R> {
    type Error = WeightsError;

    fn take(&mut self, name: &str, shape: &[usize]) -> Result<Vec<f64>, WeightsError> {
        let n: usize = shape.iter().product();
        let rng = &mut *self.rng;
        let half_exact = self.half_exact;
        Ok(if name.ends_with(".pe") {
            let d = shape[shape.len() - 1];
            (0..n)
                .map(|i| {
                    let (t, c) = ((i / d) as f64, i % d);
                    let w = (-((c - c % 2) as f64) * 10000f64.ln() / d as f64).exp();
                    if c % 2 == 0 {
                        (t * w).sin()
                    } else {
                        (t * w).cos()
                    }
                })
                .collect()
        } else if shape.len() == 2 {
            let bound = (3.0 / shape[1] as f64).sqrt();
            let entry = |v: f64| {
                if half_exact {
                    let k = (v / HALF_EXACT_STEP).round();
                    k.clamp(-HALF_EXACT_MAX_K, HALF_EXACT_MAX_K) * HALF_EXACT_STEP
                } else {
                    v
                }
            };
            (0..n)
                .map(|_| entry(rng.random_range(-bound..bound)))
                .collect()
        } else if name.contains(".norm") && name.ends_with(".weight") {
            (0..n).map(|_| 1.0 + rng.random_range(-0.2..0.2)).collect()
        } else {
            (0..n).map(|_| rng.random_range(-0.2..0.2)).collect()
        })
    }
}

/// Row-wise x + y.
fn add(x: &[f64], y: &[f64]) -> Vec<f64> {
    x.iter().zip(y).map(|(a, b)| a + b).collect()
}

/// Mean over the rows of `x` (`[rows, width]`).
pub(crate) fn mean_rows(x: &[f64], width: usize) -> Vec<f64> {
    let rows = x.len() / width;
    let mut mean = vec![0.0; width];
    for row in x.chunks_exact(width) {
        mean.iter_mut().zip(row).for_each(|(m, v)| *m += v);
    }
    mean.iter_mut().for_each(|m| *m /= rows as f64);
    mean
}

/// The ReLU feed-forward block linear2(ReLU(linear1(x))).
#[derive(Clone)]
pub(crate) struct FeedForward {
    pub(crate) linear1: Linear<f64>,
    pub(crate) linear2: Linear<f64>,
}

impl FeedForward {
    fn load(
        src: &mut impl ParamSource<f64, Error = WeightsError>,
        prefix: &str,
        d: usize,
        ff: usize,
    ) -> Result<Self, WeightsError> {
        Ok(Self {
            linear1: Linear::load(src, &format!("{prefix}.linear1"), (d, ff), true)?,
            linear2: Linear::load(src, &format!("{prefix}.linear2"), (ff, d), false)?,
        })
    }

    fn apply(&self, x: &[f64]) -> Vec<f64> {
        self.linear2.apply(&self.linear1.apply(x))
    }
}

/// Post-norm transformer layer with ReLU feed-forward: the encoder layer
/// (docs/imm.md §3.2) without cross-attention, the decoder layer (docs/imm.md §3.3) with
/// it. No attention is masked.
#[derive(Clone)]
pub(crate) struct TransformerLayer {
    pub(crate) self_attn: Attention<f64>,
    /// `multihead_attn` over the memory, decoder layers only.
    pub(crate) cross_attn: Option<Attention<f64>>,
    pub(crate) ffn: FeedForward,
    /// norm1 after self-attention, norm2 after cross-attention (decoder),
    /// the last one after the feed-forward block.
    pub(crate) norms: Vec<LayerNorm<f64>>,
}

impl TransformerLayer {
    /// Loads an encoder layer (`cross` false) or a decoder layer.
    pub fn load(
        src: &mut impl ParamSource<f64, Error = WeightsError>,
        prefix: &str,
        (d, ff, heads): (usize, usize, usize),
        cross: bool,
    ) -> Result<Self, WeightsError> {
        let self_attn = Attention::load(src, &format!("{prefix}.self_attn"), d, heads)?;
        let cross_attn = if cross {
            Some(Attention::load(
                src,
                &format!("{prefix}.multihead_attn"),
                d,
                heads,
            )?)
        } else {
            None
        };
        let ffn = FeedForward::load(src, prefix, d, ff)?;
        let norms = (1..=if cross { 3 } else { 2 })
            .map(|i| LayerNorm::load(src, &format!("{prefix}.norm{i}"), d))
            .collect::<Result<_, _>>()?;
        Ok(Self {
            self_attn,
            cross_attn,
            ffn,
            norms,
        })
    }

    /// Applies the layer to `x`; `memory` feeds the cross-attention.
    pub fn apply(&self, x: &[f64], memory: &[f64]) -> Vec<f64> {
        let mut norms = self.norms.iter();
        let mut next_norm = |v: Vec<f64>| match norms.next() {
            Some(norm) => norm.apply(v),
            None => v,
        };
        let mut x = next_norm(add(x, &self.self_attn.apply(x, x)));
        if let Some(cross) = &self.cross_attn {
            x = next_norm(add(&x, &cross.apply(&x, memory)));
        }
        next_norm(add(&x, &self.ffn.apply(&x)))
    }
}

/// Concatenated sinusoidal encoding followed by `fc` (docs/imm.md §3.4). The `pe`
/// buffer is loaded from the file, not recomputed.
#[derive(Clone)]
pub(crate) struct PositionalEncoding {
    pub(crate) pe: Vec<f64>,
    pub(crate) fc: Linear<f64>,
    pub(crate) d: usize,
}

impl PositionalEncoding {
    pub fn load(
        src: &mut impl ParamSource<f64, Error = WeightsError>,
        prefix: &str,
        d: usize,
        pe_len: usize,
    ) -> Result<Self, WeightsError> {
        Ok(Self {
            pe: src.take(&format!("{prefix}.pe"), &[pe_len, 1, d])?,
            fc: Linear::load(src, &format!("{prefix}.fc"), (2 * d, d), false)?,
            d,
        })
    }

    /// Row t of `x` is concatenated with pe[t], then projected by `fc`.
    pub fn apply(&self, x: &[f64]) -> Vec<f64> {
        let d = self.d;
        let cat: Vec<f64> = x
            .chunks_exact(d)
            .zip(self.pe.chunks_exact(d))
            .flat_map(|(row, pe)| row.iter().chain(pe).copied())
            .collect();
        self.fc.apply(&cat)
    }
}

/// `out_mlp` (Linear + ReLU for every hidden width, the last included)
/// followed by `out_fc` (docs/imm.md §3.5).
#[derive(Clone)]
pub(crate) struct OutputHead {
    pub(crate) mlp: Vec<Linear<f64>>,
    pub(crate) out_fc: Linear<f64>,
}

impl OutputHead {
    pub fn load(
        src: &mut impl ParamSource<f64, Error = WeightsError>,
        prefix: &str,
        d: usize,
        hidden: &[usize],
        out: usize,
    ) -> Result<Self, WeightsError> {
        let mut mlp = Vec::with_capacity(hidden.len());
        let mut inp = d;
        for (i, &width) in hidden.iter().enumerate() {
            mlp.push(Linear::load(
                src,
                &format!("{prefix}.out_mlp.affine_layers.{i}"),
                (inp, width),
                true,
            )?);
            inp = width;
        }
        let out_fc = Linear::load(src, &format!("{prefix}.out_fc"), (inp, out), false)?;
        Ok(Self { mlp, out_fc })
    }

    pub fn apply(&self, x: &[f64]) -> Vec<f64> {
        let h = self.mlp.iter().fold(x.to_vec(), |h, layer| layer.apply(&h));
        self.out_fc.apply(&h)
    }
}
