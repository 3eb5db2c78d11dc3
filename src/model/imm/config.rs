//! IMM configuration, stored as the `imm` section of the weight file's config.

use serde::{Deserialize, Serialize};

/// Which IMM architecture the weights belong to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ImmVariant {
    /// The released TrajFormer CVAE (docs/imm.md §4–§6).
    Trajformer,
    /// The paper's MLP ablation (docs/imm.md §10): no transformer runs.
    Mlp,
}

/// The coordinates the network works in (docs/imm.md §2.1).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ImmFrame {
    /// The released model's: global axes, positions relative to the newest
    /// history centre, and the decoder's outputs are those positions.
    #[default]
    Released,
    /// The newest heading's axes (the heading input is then 0), and the
    /// decoder's outputs are offsets from constant velocity: an untrained
    /// decoder that outputs 0 predicts constant velocity.
    HeadingResidual,
}

/// How the history window lines up with the predicted future.
///
/// The newest history box is `current_future_index + 1` frames before the
/// current frame once the track is long enough, so future index
/// `current_future_index` lands on the current frame. The released test-time
/// rule (docs/imm.md §7.1) has `current_future_index = 3`. The released
/// trainer instead ends the history 3 frames before the frame whose heading
/// it uses (docs/deviations.md §4); a model trained with another window
/// stores its own value here.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HistoryAlignment {
    /// Future index that is the current frame in steady state.
    pub current_future_index: usize,
}

/// Which frames feed the IMM for one frame of a track, and which future
/// index of the prediction is that frame.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct HistoryWindow {
    /// Track frame indices of the history boxes, oldest first; indices before
    /// the track start are replaced by frame 0 (front padding).
    pub frames: Vec<usize>,
    /// Future index of the prediction that targets the current frame.
    pub future_index: usize,
}

impl HistoryWindow {
    /// How many distinct outputs the history holds: fewer than its length
    /// while it is front-padded, 1 at frame 1 (no motion seen yet).
    pub fn distinct_outputs(&self) -> usize {
        1 + self.frames.windows(2).filter(|w| w[0] != w[1]).count()
    }
}

/// Hyper-parameters of the IMM (docs/imm.md §1), as stored in the weight file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImmConfig {
    /// Architecture.
    pub variant: ImmVariant,
    /// Number of past boxes (4).
    pub history_len: usize,
    /// Number of predicted future steps (12).
    pub horizon: usize,
    /// Transformer width d (256).
    pub model_dim: usize,
    /// Feed-forward width (512).
    pub ff_dim: usize,
    /// Attention heads (8).
    pub num_heads: usize,
    /// Latent size nz (32).
    pub nz: usize,
    /// Past-encoder layers (2).
    pub encoder_layers: usize,
    /// Trajectory-decoder layers (2).
    pub decoder_layers: usize,
    /// Future-encoder layers (2); training only, inference ignores them.
    pub future_encoder_layers: usize,
    /// Hidden widths of the decoder's out_mlp ([512, 256]).
    pub out_mlp_dims: Vec<usize>,
    /// Rows of the positional-encoding buffers (200).
    pub pe_len: usize,
    /// Number of trajectory samples K drawn when sampling (5).
    pub num_samples: usize,
    /// Seed of the latent sampler; each target uses its own stream.
    pub seed: u64,
    /// History / future alignment.
    pub alignment: HistoryAlignment,
    /// The network's coordinates; files without the field are
    /// [`ImmFrame::Released`].
    #[serde(default)]
    pub frame: ImmFrame,
}

/// A configuration that cannot describe a working IMM.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ImmConfigError {
    /// A size that must be positive is zero.
    #[error("IMM config: `{field}` must be positive")]
    Zero {
        /// Field name.
        field: &'static str,
    },
    /// The model width is not a multiple of the head count.
    #[error("IMM config: model_dim {model_dim} is not divisible by num_heads {num_heads}")]
    Heads {
        /// Model width.
        model_dim: usize,
        /// Head count.
        num_heads: usize,
    },
    /// The model width is odd, so the sin/cos encoding cannot fill it.
    #[error("IMM config: model_dim {0} must be even")]
    OddWidth(usize),
    /// Velocities need at least two history boxes.
    #[error("IMM config: history_len {0} must be at least 2")]
    ShortHistory(usize),
    /// The positional encoding has fewer rows than a sequence needs.
    #[error("IMM config: pe_len {pe_len} is shorter than the longest sequence {needed}")]
    ShortEncoding {
        /// Rows available.
        pe_len: usize,
        /// Rows needed.
        needed: usize,
    },
    /// The current frame must be inside the horizon.
    #[error("IMM config: current_future_index {index} is outside the horizon {horizon}")]
    Alignment {
        /// Configured index.
        index: usize,
        /// Horizon.
        horizon: usize,
    },
}

impl ImmConfig {
    /// The released TrajTrack configuration at full widths (docs/imm.md §1).
    pub fn released() -> Self {
        Self {
            variant: ImmVariant::Trajformer,
            history_len: 4,
            horizon: 12,
            model_dim: 256,
            ff_dim: 512,
            num_heads: 8,
            nz: 32,
            encoder_layers: 2,
            decoder_layers: 2,
            future_encoder_layers: 2,
            out_mlp_dims: vec![512, 256],
            pe_len: 200,
            num_samples: 5,
            seed: 0,
            alignment: HistoryAlignment {
                current_future_index: 3,
            },
            frame: ImmFrame::Released,
        }
    }

    /// Checks that the sizes describe a working model.
    pub fn validate(&self) -> Result<(), ImmConfigError> {
        let positive = [
            ("history_len", self.history_len),
            ("horizon", self.horizon),
            ("model_dim", self.model_dim),
            ("ff_dim", self.ff_dim),
            ("num_heads", self.num_heads),
            ("nz", self.nz),
            ("num_samples", self.num_samples),
        ];
        if let Some((field, _)) = positive.iter().find(|(_, v)| *v == 0) {
            return Err(ImmConfigError::Zero { field });
        }
        if self.out_mlp_dims.contains(&0) {
            return Err(ImmConfigError::Zero {
                field: "out_mlp_dims",
            });
        }
        if !self.model_dim.is_multiple_of(self.num_heads) {
            return Err(ImmConfigError::Heads {
                model_dim: self.model_dim,
                num_heads: self.num_heads,
            });
        }
        if !self.model_dim.is_multiple_of(2) {
            return Err(ImmConfigError::OddWidth(self.model_dim));
        }
        if self.history_len < 2 {
            return Err(ImmConfigError::ShortHistory(self.history_len));
        }
        let needed = self.history_len.max(self.horizon);
        if self.pe_len < needed {
            return Err(ImmConfigError::ShortEncoding {
                pe_len: self.pe_len,
                needed,
            });
        }
        if self.alignment.current_future_index >= self.horizon {
            return Err(ImmConfigError::Alignment {
                index: self.alignment.current_future_index,
                horizon: self.horizon,
            });
        }
        Ok(())
    }

    /// The lite widths of the shipped files (d 64, ff 128, 4 heads, head
    /// MLP 128-64; docs/imm.md §1) with the released alignment: the IMM of
    /// `trajtrack bench`'s lite configuration.
    pub fn lite() -> Self {
        Self {
            model_dim: 64,
            ff_dim: 128,
            num_heads: 4,
            out_mlp_dims: vec![128, 64],
            ..Self::released()
        }
    }

    /// Multiply-accumulates of one IMM call for one target with `samples`
    /// trajectory samples, on the literal schedule of docs/imm.md §11
    /// (past encoder once, p_z_net per sample, 12 full decoder passes with
    /// the cross-attention K/V re-projected each pass); `None` for the MLP
    /// variant, which docs/imm.md §11 does not cover.
    pub fn macs(&self, samples: usize) -> Option<f64> {
        if self.variant != ImmVariant::Trajformer {
            return None;
        }
        let (d, ff, tp, tf) = (
            self.model_dim as f64,
            self.ff_dim as f64,
            self.history_len as f64,
            self.horizon as f64,
        );
        let (le, ld, k) = (
            self.encoder_layers as f64,
            self.decoder_layers as f64,
            samples as f64,
        );
        let encoder = tp * 6.0 * d
            + tp * 2.0 * d * d
            + le * (tp * (4.0 * d * d + 2.0 * d * ff) + 2.0 * tp * tp * d);
        let prior = k * d * 2.0 * self.nz as f64;
        let mut head = 0.0;
        let mut width = d;
        for &m in &self.out_mlp_dims {
            head += width * m as f64;
            width = m as f64;
        }
        head += width * 2.0;
        let per_token = self.decoder_input_dim() as f64 * d
            + 2.0 * d * d
            + ld * (6.0 * d * d + 2.0 * d * ff)
            + head;
        let sum_l = tf * (tf + 1.0) / 2.0;
        let sum_l2 = tf * (tf + 1.0) * (2.0 * tf + 1.0) / 6.0;
        let cross_kv = tf * ld * 2.0 * tp * d * d;
        let attention = ld * (2.0 * d * sum_l2 + 2.0 * tp * d * sum_l);
        Some(encoder + prior + k * (sum_l * per_token + cross_kv + attention))
    }

    /// Width of one decoder input token: position (2), z (nz), heading (2).
    pub fn decoder_input_dim(&self) -> usize {
        2 + self.nz + 2
    }

    /// The history window for frame `frame` of a track (released test-time
    /// rule, docs/imm.md §7.1, with H = `history_len` and L = `current_future_index`+1):
    /// the future index is 0 while `frame` < H, then `min(frame − H, L − 1)`;
    /// the newest history box is frame `frame − 1 − future_index`.
    ///
    /// Returns `None` for frame 0, which has no history.
    pub fn window(&self, frame: usize) -> Option<HistoryWindow> {
        if frame == 0 {
            return None;
        }
        let future_index = if frame < self.history_len {
            0
        } else {
            (frame - self.history_len).min(self.alignment.current_future_index)
        };
        let newest = frame - 1 - future_index;
        let frames = (0..self.history_len)
            .map(|i| (newest + i + 1).saturating_sub(self.history_len))
            .collect();
        Some(HistoryWindow {
            frames,
            future_index,
        })
    }
}
