//! The IMM network (both variants) assembled from the blocks of
//! [`super::layers`], under the official `imm.*` names (docs/imm.md §9, §10).

use super::config::{ImmConfig, ImmVariant};
use super::layers::{OutputHead, PositionalEncoding, TransformerLayer, mean_rows};
use crate::model::nn::{Linear, ParamSource};
use crate::model::weights::WeightsError;

/// Name prefix of every IMM tensor.
pub const IMM_SCOPE: &str = "imm.";

/// Width of one past-encoder feature row: scene-normalised position,
/// velocity, heading vector (docs/imm.md §2).
pub(crate) const PAST_FEATURES: usize = 6;

/// Loads `n` layers `{prefix}.layers.{i}` of a transformer stack.
fn load_stack(
    src: &mut impl ParamSource<f64, Error = WeightsError>,
    prefix: &str,
    n: usize,
    dims: (usize, usize, usize),
    cross: bool,
) -> Result<Vec<TransformerLayer>, WeightsError> {
    (0..n)
        .map(|i| TransformerLayer::load(src, &format!("{prefix}.layers.{i}"), dims, cross))
        .collect()
}

/// Submodule names of one variant.
pub(crate) struct ModuleNames {
    /// The context (past) encoder.
    pub encoder: &'static str,
    /// The trajectory decoder.
    pub decoder: &'static str,
    /// Prefixes inside `imm.` that inference ignores.
    pub ignored: &'static [&'static str],
}

/// Module names of `variant` inside the `imm.` scope.
pub(crate) fn module_names(variant: ImmVariant) -> ModuleNames {
    match variant {
        ImmVariant::Trajformer => ModuleNames {
            encoder: "imm.past_encoder",
            decoder: "imm.trajectory_decoder",
            ignored: &["imm.future_encoder."],
        },
        // mlp_ablition.py's `AgentFormer` mounted as `imm`: its transformer
        // stacks are built but never run, so their tensors are ignored.
        ImmVariant::Mlp => ModuleNames {
            encoder: "imm.context_encoder",
            decoder: "imm.future_decoder",
            ignored: &[
                "imm.future_encoder.",
                "imm.context_encoder.tf_encoder.",
                "imm.future_decoder.tf_decoder.",
            ],
        },
    }
}

/// What turns the encoded tokens into decoder features.
#[derive(Clone)]
pub(crate) enum Body {
    /// Transformer encoder over the past, transformer decoder over the future.
    Trajformer {
        encoder: Vec<TransformerLayer>,
        decoder: Vec<TransformerLayer>,
    },
    /// `fuse`([P_j, c̄]) per future token; no attention anywhere.
    Mlp { fuse: Linear<f64> },
}

/// The inference path of the IMM.
#[derive(Clone)]
pub(crate) struct ImmNetwork {
    pub(crate) past_input_fc: Linear<f64>,
    pub(crate) past_pos: PositionalEncoding,
    pub(crate) dec_input_fc: Linear<f64>,
    pub(crate) dec_pos: PositionalEncoding,
    pub(crate) head: OutputHead,
    pub(crate) p_z_net: Linear<f64>,
    pub(crate) body: Body,
    d: usize,
}

/// The encoded past of one target.
pub(crate) struct Context {
    /// Context tokens C `[history_len, d]` (empty for the MLP variant).
    pub tokens: Vec<f64>,
    /// Time mean c̄ `[d]`.
    pub mean: Vec<f64>,
}

impl ImmNetwork {
    /// Loads every inference tensor of `config` from `src`, in the
    /// registration order of the released modules.
    pub fn load(
        src: &mut impl ParamSource<f64, Error = WeightsError>,
        config: &ImmConfig,
    ) -> Result<Self, WeightsError> {
        let d = config.model_dim;
        let pe_len = config.pe_len;
        let dims = (d, config.ff_dim, config.num_heads);
        let names = module_names(config.variant);
        let (enc, dec) = (names.encoder, names.decoder);

        let past_input_fc =
            Linear::load(src, &format!("{enc}.input_fc"), (PAST_FEATURES, d), false)?;
        let encoder = match config.variant {
            ImmVariant::Trajformer => load_stack(
                src,
                &format!("{enc}.tf_encoder"),
                config.encoder_layers,
                dims,
                false,
            )?,
            ImmVariant::Mlp => Vec::new(),
        };
        let past_pos = PositionalEncoding::load(src, &format!("{enc}.pos_encoder"), d, pe_len)?;

        let dec_input_fc = Linear::load(
            src,
            &format!("{dec}.input_fc"),
            (config.decoder_input_dim(), d),
            false,
        )?;
        let decoder = match config.variant {
            ImmVariant::Trajformer => load_stack(
                src,
                &format!("{dec}.tf_decoder"),
                config.decoder_layers,
                dims,
                true,
            )?,
            ImmVariant::Mlp => Vec::new(),
        };
        let dec_pos = PositionalEncoding::load(src, &format!("{dec}.pos_encoder"), d, pe_len)?;
        let head = OutputHead::load(src, dec, d, &config.out_mlp_dims, 2)?;
        let p_z_net = Linear::load(src, &format!("{dec}.p_z_net"), (d, 2 * config.nz), false)?;
        let body = match config.variant {
            ImmVariant::Trajformer => Body::Trajformer { encoder, decoder },
            ImmVariant::Mlp => Body::Mlp {
                fuse: Linear::load(src, &format!("{dec}.fuse"), (2 * d, d), false)?,
            },
        };
        Ok(Self {
            past_input_fc,
            past_pos,
            dec_input_fc,
            dec_pos,
            head,
            p_z_net,
            body,
            d,
        })
    }

    /// Encodes the past feature rows `[history_len, 6]` (docs/imm.md §4, §10).
    pub fn encode(&self, features: &[f64]) -> Context {
        let tokens = self.past_pos.apply(&self.past_input_fc.apply(features));
        let tokens = match &self.body {
            Body::Trajformer { encoder, .. } => {
                encoder.iter().fold(tokens, |x, layer| layer.apply(&x, &[]))
            }
            Body::Mlp { .. } => tokens,
        };
        let mean = mean_rows(&tokens, self.d);
        match self.body {
            Body::Trajformer { .. } => Context { tokens, mean },
            Body::Mlp { .. } => Context {
                tokens: Vec::new(),
                mean,
            },
        }
    }

    /// The prior parameters `[2·nz]` = (μ, logvar) from c̄ (docs/imm.md §5).
    pub fn prior(&self, context: &Context) -> Vec<f64> {
        self.p_z_net.apply(&context.mean)
    }

    /// One decoder pass over the input tokens `[L, 2+nz+2]`: the
    /// scene-normalised outputs `[L, 2]` of all L positions.
    pub fn decode_pass(&self, inputs: &[f64], context: &Context) -> Vec<f64> {
        let tokens = self.dec_pos.apply(&self.dec_input_fc.apply(inputs));
        let features = match &self.body {
            Body::Trajformer { decoder, .. } => decoder
                .iter()
                .fold(tokens, |x, layer| layer.apply(&x, &context.tokens)),
            Body::Mlp { fuse } => {
                let cat: Vec<f64> = tokens
                    .chunks_exact(self.d)
                    .flat_map(|row| row.iter().chain(&context.mean).copied())
                    .collect();
                fuse.apply(&cat)
            }
        };
        self.head.apply(&features)
    }
}
