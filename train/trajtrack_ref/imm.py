"""PyTorch reference of the TrajTrack Implicit Motion Model (IMM).

One model definition for both the golden-fixture generator and the trainer.
It follows docs/imm.md (the released FiBonaCci225/TrajTrack
`imm.py`, `agentformer_lib.py`, `mlp_ablition.py`):

- module and parameter names match the released state dict, so
  ``state_dict()`` prefixed with ``imm.`` gives the official tensor names;
- attention is plain multi-head attention with no mask anywhere, so the
  autoregressive decoder's self-attention is bidirectional (docs/imm.md §3.1, §6);
- ``variant="mlp"`` builds the paper's MLP ablation (docs/imm.md §10).

Tensors are batch-major: [B, T, 2] inputs, [B, T, K, d] decoder activations,
[B, K, T, 2] trajectory output.
"""

from __future__ import annotations

import copy
import math
from dataclasses import asdict, dataclass, field

import torch
import torch.nn.functional as F
from torch import nn

#: Dropout of every transformer block in training (identity at eval).
TF_DROPOUT = 0.1
#: Metres per IMM unit (the released code divides by 10).
METRES_PER_IMM_UNIT = 10.0
#: Name prefix of the IMM inside the TrajTrack state dict.
IMM_SCOPE = "imm."


@dataclass
class ImmConfig:
    """The `imm` section of a weight file's JSON config (mirrors the Rust
    `trajtrack::model::imm::ImmConfig`)."""

    variant: str = "trajformer"
    history_len: int = 4
    horizon: int = 12
    model_dim: int = 256
    ff_dim: int = 512
    num_heads: int = 8
    nz: int = 32
    encoder_layers: int = 2
    decoder_layers: int = 2
    future_encoder_layers: int = 2
    out_mlp_dims: list = field(default_factory=lambda: [512, 256])
    pe_len: int = 200
    num_samples: int = 5
    seed: int = 0
    alignment: dict = field(default_factory=lambda: {"current_future_index": 3})
    #: The coordinates the network works in (docs/imm.md §2.1): "released"
    #: (global axes, positions relative to the newest history centre) or
    #: "heading_residual" (the newest heading's axes, and the decoder's
    #: outputs are offsets from constant velocity).
    frame: str = "released"

    def to_json_dict(self) -> dict:
        return asdict(self)

    @property
    def decoder_input_dim(self) -> int:
        return 2 + self.nz + 2


def initialize_weights(modules):
    """Released `initialize_weights`: Linear weights N(0, 0.01²), bias 0."""
    for m in modules:
        if isinstance(m, nn.Linear):
            nn.init.normal_(m.weight, 0, 0.01)
            if m.bias is not None:
                nn.init.constant_(m.bias, 0)


class MultiHeadAttention(nn.Module):
    """Released `MultiHeadAttention`: separate q/k/v/out projections, SDPA
    with default arguments (no mask, no dropout). 3-D [B, L, d] inputs attend
    over L; 4-D [B, L, K, d] inputs attend over L for every (b, k)."""

    def __init__(self, embed_dim: int, num_heads: int):
        super().__init__()
        assert embed_dim % num_heads == 0
        self.embed_dim = embed_dim
        self.num_heads = num_heads
        self.head_dim = embed_dim // num_heads
        self.query_proj = nn.Linear(embed_dim, embed_dim)
        self.key_proj = nn.Linear(embed_dim, embed_dim)
        self.value_proj = nn.Linear(embed_dim, embed_dim)
        self.out_proj = nn.Linear(embed_dim, embed_dim)

    def forward(self, query, key, value):
        b, lq, lk = query.size(0), query.size(1), key.size(1)
        h, dh = self.num_heads, self.head_dim
        q, k, v = self.query_proj(query), self.key_proj(key), self.value_proj(value)
        if q.dim() == 3:
            q = q.view(b, lq, h, dh).transpose(1, 2)
            k = k.view(b, lk, h, dh).transpose(1, 2)
            v = v.view(b, lk, h, dh).transpose(1, 2)
            out = F.scaled_dot_product_attention(q, k, v)
            out = out.transpose(1, 2).reshape(b, lq, self.embed_dim)
        else:
            ns = q.size(2)
            q = q.view(b, lq, ns, h, dh).permute(0, 2, 3, 1, 4)
            k = k.view(b, lk, ns, h, dh).permute(0, 2, 3, 1, 4)
            v = v.view(b, lk, ns, h, dh).permute(0, 2, 3, 1, 4)
            out = F.scaled_dot_product_attention(q, k, v)
            out = out.permute(0, 3, 1, 2, 4).reshape(b, lq, ns, self.embed_dim)
        return self.out_proj(out)


class TrajFormerEncoderLayer(nn.Module):
    """Post-norm encoder layer with ReLU feed-forward (docs/imm.md §3.2)."""

    def __init__(self, d_model, nhead, dim_feedforward, dropout=TF_DROPOUT):
        super().__init__()
        self.self_attn = MultiHeadAttention(d_model, nhead)
        self.linear1 = nn.Linear(d_model, dim_feedforward)
        self.dropout = nn.Dropout(dropout)
        self.linear2 = nn.Linear(dim_feedforward, d_model)
        self.norm1 = nn.LayerNorm(d_model)
        self.norm2 = nn.LayerNorm(d_model)
        self.dropout1 = nn.Dropout(dropout)
        self.dropout2 = nn.Dropout(dropout)

    def forward(self, src):
        src = self.norm1(src + self.dropout1(self.self_attn(src, src, src)))
        ff = self.linear2(self.dropout(F.relu(self.linear1(src))))
        return self.norm2(src + self.dropout2(ff))


class TrajFormerDecoderLayer(nn.Module):
    """Post-norm decoder layer: unmasked self-attention, cross-attention,
    ReLU feed-forward (docs/imm.md §3.3)."""

    def __init__(self, d_model, nhead, dim_feedforward, dropout=TF_DROPOUT):
        super().__init__()
        self.self_attn = MultiHeadAttention(d_model, nhead)
        self.multihead_attn = MultiHeadAttention(d_model, nhead)
        self.linear1 = nn.Linear(d_model, dim_feedforward)
        self.dropout = nn.Dropout(dropout)
        self.linear2 = nn.Linear(dim_feedforward, d_model)
        self.norm1 = nn.LayerNorm(d_model)
        self.norm2 = nn.LayerNorm(d_model)
        self.norm3 = nn.LayerNorm(d_model)
        self.dropout1 = nn.Dropout(dropout)
        self.dropout2 = nn.Dropout(dropout)
        self.dropout3 = nn.Dropout(dropout)

    def forward(self, tgt, memory):
        tgt = self.norm1(tgt + self.dropout1(self.self_attn(tgt, tgt, tgt)))
        tgt = self.norm2(tgt + self.dropout2(self.multihead_attn(tgt, memory, memory)))
        ff = self.linear2(self.dropout(F.relu(self.linear1(tgt))))
        return self.norm3(tgt + self.dropout3(ff))


class TrajFormerEncoder(nn.Module):
    """`num_layers` deep copies of one layer (identical initial weights)."""

    def __init__(self, layer, num_layers):
        super().__init__()
        self.layers = nn.ModuleList([copy.deepcopy(layer) for _ in range(num_layers)])

    def forward(self, src):
        for layer in self.layers:
            src = layer(src)
        return src


class TrajFormerDecoder(nn.Module):
    """`num_layers` deep copies of one decoder layer."""

    def __init__(self, layer, num_layers):
        super().__init__()
        self.layers = nn.ModuleList([copy.deepcopy(layer) for _ in range(num_layers)])

    def forward(self, tgt, memory):
        for layer in self.layers:
            tgt = layer(tgt, memory)
        return tgt


class PositionalAgentEncoding(nn.Module):
    """Concatenated sinusoidal time encoding + Linear(2d→d) (docs/imm.md §3.4)."""

    def __init__(self, d_model, max_t_len=200, dropout=TF_DROPOUT):
        super().__init__()
        self.dropout = nn.Dropout(p=dropout)
        self.fc = nn.Linear(2 * d_model, d_model)
        pe = torch.zeros(max_t_len, d_model)
        position = torch.arange(0, max_t_len, dtype=torch.float).unsqueeze(1)
        div_term = torch.exp(torch.arange(0, d_model, 2).float() * (-math.log(10000.0) / d_model))
        pe[:, 0::2] = torch.sin(position * div_term)
        pe[:, 1::2] = torch.cos(position * div_term)
        self.register_buffer("pe", pe.unsqueeze(0).transpose(0, 1))  # [T, 1, d]

    def forward(self, x):
        num_t = x.shape[1]
        pe = self.pe[:num_t].transpose(0, 1)  # [1, T, d]
        if x.ndim == 4:
            pe = pe.unsqueeze(-2).expand(x.size(0), -1, x.size(2), -1)
        else:
            pe = pe.expand(x.size(0), -1, -1)
        return self.dropout(self.fc(torch.cat([x, pe.to(x.dtype)], dim=-1)))


class MLP(nn.Module):
    """Linear + ReLU for every hidden width, the last included (docs/imm.md §3.5)."""

    def __init__(self, input_dim, hidden_dims):
        super().__init__()
        self.out_dim = hidden_dims[-1]
        self.affine_layers = nn.ModuleList()
        last = input_dim
        for width in hidden_dims:
            self.affine_layers.append(nn.Linear(last, width))
            last = width
        initialize_weights(self.affine_layers.modules())

    def forward(self, x):
        for affine in self.affine_layers:
            x = torch.relu(affine(x))
        return x


class Normal:
    """Diagonal Gaussian from params [..., 2·nz] = (μ, logvar)."""

    def __init__(self, params):
        self.mu, self.logvar = torch.chunk(params, 2, dim=-1)
        self.sigma = torch.exp(0.5 * self.logvar)

    def sample_with(self, eps):
        return self.mu + eps * self.sigma

    def rsample(self):
        return self.sample_with(torch.randn_like(self.sigma))

    def kl(self, p):
        """Elementwise KL(self ‖ p) with the released 1e-8 guards."""
        term1 = (self.mu - p.mu) / (p.sigma + 1e-8)
        term2 = self.sigma / (p.sigma + 1e-8)
        return 0.5 * (term1 * term1 + term2 * term2) - 0.5 - torch.log(term2)


FRAMES = ("released", "heading_residual")


class ModelFrame:
    """The map between global IMM units and the network's coordinates
    (`ImmConfig.frame`, docs/imm.md §2.1). For "heading_residual", with o the
    newest history centre, R the rotation by −ψ and v = R(p_{H−1} − p_{H−2}):
    history p ↦ R(p − o), future step j (from 0) f_j ↦ R(f_j − o) − (j+1)·v,
    heading ↦ 0; `back` inverts it on [B, K, T, 2] outputs. "released" is
    the identity. `IMM` checks the frame's name."""

    def __init__(self, frame: str, pre_motion, heading):
        self.identity = frame == "released"
        if self.identity:
            return
        self.origin = pre_motion[:, -1:]
        c, s = torch.cos(heading).to(pre_motion.dtype), torch.sin(heading).to(pre_motion.dtype)
        self.rot = torch.stack([torch.stack([c, s], -1), torch.stack([-s, c], -1)], 1)  # [B, 2, 2]
        self.history = self.rotate(pre_motion - self.origin)
        self.velocity = self.history[:, -1] - self.history[:, -2]  # [B, 2]

    def rotate(self, x, inverse=False):
        """R·x (or Rᵀ·x) for x [B, ..., 2]."""
        r = self.rot.transpose(1, 2) if inverse else self.rot
        shape = x.shape
        return torch.einsum("bij,bnj->bni", r, x.reshape(shape[0], -1, 2)).reshape(shape)

    def constant_velocity(self, horizon: int):
        """(j+1)·v for j < horizon: [B, T, 2]."""
        steps = torch.arange(1, horizon + 1, dtype=self.velocity.dtype)
        return self.velocity[:, None] * steps[None, :, None]

    def inputs(self, pre_motion, heading, fut_motion=None):
        """The network's (history, heading, future)."""
        if self.identity:
            return pre_motion, heading, fut_motion
        fut = None
        if fut_motion is not None:
            fut = self.rotate(fut_motion - self.origin) - self.constant_velocity(fut_motion.shape[1])
        return self.history, torch.zeros_like(heading), fut

    def back(self, motion):
        """Global IMM units of the network's [B, K, T, 2] output."""
        if self.identity:
            return motion
        cv = self.constant_velocity(motion.shape[2])[:, None]
        return self.rotate(motion + cv, inverse=True) + self.origin[:, None]


def prepare(pre_motion, heading, fut_motion=None):
    """`IMM.set_data` (docs/imm.md §2). `pre_motion` [B, H, 2] and `fut_motion`
    [B, T, 2] in IMM units, `heading` [B] radians."""
    data = {}
    data["pre_motion"] = pre_motion
    data["scene_orig"] = pre_motion[:, -1:]
    data["pre_motion_scene_norm"] = pre_motion - data["scene_orig"]
    data["pre_vel"] = pre_motion[:, 1:] - pre_motion[:, :-1]
    data["heading_vec"] = torch.stack([torch.cos(heading), torch.sin(heading)], dim=-1).to(pre_motion.dtype)
    if fut_motion is not None:
        data["fut_motion"] = fut_motion
        data["fut_motion_scene_norm"] = fut_motion - data["scene_orig"]
        data["fut_vel"] = fut_motion - torch.cat([pre_motion[:, -1:], fut_motion[:, :-1]], dim=1)
    return data


def past_features(data):
    """[s_t, v̄_t, h] with the first velocity duplicated: [B, H, 6]."""
    vel = data["pre_vel"]
    vel = torch.cat([vel[:, :1], vel], dim=1)
    hv = data["heading_vec"].unsqueeze(1).expand(-1, vel.shape[1], -1)
    return torch.cat([data["pre_motion_scene_norm"], vel, hv], dim=-1)


def future_features(data):
    """[s'_j, v'_j, h] for the future encoder: [B, T, 6]."""
    hv = data["heading_vec"].unsqueeze(1).expand(-1, data["fut_vel"].shape[1], -1)
    return torch.cat([data["fut_motion_scene_norm"], data["fut_vel"], hv], dim=-1)


class PastModules(nn.Module):
    """input_fc, a transformer encoder, positional encoding: the modules of
    both variants' past encoders (registration order as released)."""

    def __init__(self, cfg: ImmConfig):
        super().__init__()
        d = cfg.model_dim
        self.input_fc = nn.Linear(6, d)
        layer = TrajFormerEncoderLayer(d, cfg.num_heads, cfg.ff_dim)
        self.tf_encoder = TrajFormerEncoder(layer, cfg.encoder_layers)
        self.pos_encoder = PositionalAgentEncoding(d, cfg.pe_len)

    def embed(self, data):
        return self.pos_encoder(self.input_fc(past_features(data)))


class PastEncoder(PastModules):
    """docs/imm.md §4: C = encoder(P), c̄ = time mean of C."""

    def forward(self, data):
        data["context_enc"] = self.tf_encoder(self.embed(data))
        data["agent_context"] = data["context_enc"].mean(dim=1)


class MlpContextEncoder(PastModules):
    """Ablation `ContextEncoder` (docs/imm.md §10): c̄ = time mean of the
    positional-encoded input; `tf_encoder` is built but never run."""

    def forward(self, data):
        data["agent_context"] = self.embed(data).mean(dim=1)


class FutureModules(nn.Module):
    """input_fc, a transformer decoder, positional encoding, q_z_net: the
    modules of both variants' (training-only) future encoders."""

    def __init__(self, cfg: ImmConfig):
        super().__init__()
        d = cfg.model_dim
        self.input_fc = nn.Linear(6, d)
        layer = TrajFormerDecoderLayer(d, cfg.num_heads, cfg.ff_dim)
        self.tf_decoder = TrajFormerDecoder(layer, cfg.future_encoder_layers)
        self.pos_encoder = PositionalAgentEncoding(d, cfg.pe_len)
        self.q_z_net = nn.Linear(d, 2 * cfg.nz)
        initialize_weights(self.q_z_net.modules())

    def embed(self, data):
        return self.pos_encoder(self.input_fc(future_features(data)))

    def posterior(self, data, h):
        data["q_z_dist"] = Normal(self.q_z_net(h))
        data["q_z_samp"] = data["q_z_dist"].rsample()


class FutureEncoder(FutureModules):
    """docs/imm.md §8.2: q(z | past, future) from the decoded future's time mean."""

    def forward(self, data):
        self.posterior(data, self.tf_decoder(self.embed(data), data["context_enc"]).mean(dim=1))


class MlpFutureEncoder(FutureModules):
    """Ablation `FutureEncoder`: q(z) from fuse([mean P', c̄])."""

    def __init__(self, cfg: ImmConfig):
        super().__init__(cfg)
        self.fuse = nn.Linear(2 * cfg.model_dim, cfg.model_dim)

    def forward(self, data):
        h = torch.cat([self.embed(data).mean(dim=1), data["agent_context"]], dim=-1)
        self.posterior(data, self.fuse(h))


class DecoderModules(nn.Module):
    """The decoder modules of both variants: input_fc, tf_decoder,
    pos_encoder, out_mlp, out_fc, p_z_net; plus the learned prior."""

    def __init__(self, cfg: ImmConfig):
        super().__init__()
        self.cfg = cfg
        d = cfg.model_dim
        self.input_fc = nn.Linear(cfg.decoder_input_dim, d)
        layer = TrajFormerDecoderLayer(d, cfg.num_heads, cfg.ff_dim)
        self.tf_decoder = TrajFormerDecoder(layer, cfg.decoder_layers)
        self.pos_encoder = PositionalAgentEncoding(d, cfg.pe_len)
        if cfg.out_mlp_dims:
            self.out_mlp = MLP(d, cfg.out_mlp_dims)
            self.out_fc = nn.Linear(self.out_mlp.out_dim, 2)
        else:
            self.out_mlp = None
            self.out_fc = nn.Linear(d, 2)
        initialize_weights(self.out_fc.modules())
        self.p_z_net = nn.Linear(d, 2 * cfg.nz)
        initialize_weights(self.p_z_net.modules())

    def head(self, x):
        return self.out_fc(self.out_mlp(x) if self.out_mlp is not None else x)

    def prior(self, data, sample_num):
        """docs/imm.md §5: p(z) from c̄ repeated K times, [B, K, 2·nz]."""
        h = data["agent_context"].unsqueeze(-2).expand(-1, sample_num, -1)
        return Normal(self.p_z_net(h))

    def body(self, data, tokens, sample_num):
        raise NotImplementedError

    def decode(self, data, z, sample_num):
        """The autoregressive loop of docs/imm.md §6.1. `z` is [B, K, nz]. Returns the
        scene-normalised output of the last pass, [B, T, K, 2]."""
        b = z.shape[0]
        sn_last = data["pre_motion_scene_norm"][:, -1:].unsqueeze(2).expand(-1, -1, sample_num, -1)
        z_in = z.reshape(b, 1, sample_num, z.shape[-1])
        heading = data["heading_vec"].unsqueeze(1).expand(-1, sample_num, -1).unsqueeze(1)
        dec_in = torch.cat([sn_last, z_in, heading], dim=-1)
        seq_out = None
        # Each pass's output enters the next detached, so only the last pass
        # carries a gradient: the earlier ones run without autograd (the same
        # arithmetic and random draws, without recording graphs no backward uses).
        for step in range(self.cfg.horizon):
            last = step == self.cfg.horizon - 1
            with torch.set_grad_enabled(last and torch.is_grad_enabled()):
                tokens = self.pos_encoder(self.input_fc(dec_in))
                seq_out = self.head(self.body(data, tokens, sample_num)) + sn_last
            if not last:
                out_in = seq_out[:, -1:].detach()
                dec_in = torch.cat([dec_in, torch.cat([out_in, z_in, heading], dim=-1)], dim=1)
        return seq_out


class TrajectoryDecoder(DecoderModules):
    """docs/imm.md §6.1: every pass runs the unmasked decoder over all tokens."""

    def body(self, data, tokens, sample_num):
        context = data["context_enc"].unsqueeze(2).expand(-1, -1, sample_num, -1)
        return self.tf_decoder(tokens, context)


class MlpFutureDecoder(DecoderModules):
    """Ablation `FutureDecoder`: token j → fuse([P_j, c̄]); `tf_decoder` is
    built but never run."""

    def __init__(self, cfg: ImmConfig):
        super().__init__(cfg)
        self.fuse = nn.Linear(2 * cfg.model_dim, cfg.model_dim)

    def body(self, data, tokens, sample_num):
        ctx = data["agent_context"].unsqueeze(1).unsqueeze(1)
        return self.fuse(torch.cat([tokens, ctx.expand(-1, tokens.shape[1], sample_num, -1)], dim=-1))


class IMM(nn.Module):
    """The IMM. ``variant="trajformer"`` has submodules past_encoder /
    future_encoder / trajectory_decoder; ``"mlp"`` has context_encoder /
    future_encoder / future_decoder, as in the released files."""

    def __init__(self, cfg: ImmConfig):
        super().__init__()
        self.cfg = cfg
        if cfg.variant == "trajformer":
            self.past_encoder = PastEncoder(cfg)
            self.future_encoder = FutureEncoder(cfg)
            self.trajectory_decoder = TrajectoryDecoder(cfg)
        elif cfg.variant == "mlp":
            self.context_encoder = MlpContextEncoder(cfg)
            self.future_encoder = MlpFutureEncoder(cfg)
            self.future_decoder = MlpFutureDecoder(cfg)
        else:
            raise ValueError(f"unknown IMM variant {cfg.variant!r}")
        if cfg.frame not in FRAMES:
            raise ValueError(f"unknown IMM frame {cfg.frame!r}")
        if cfg.frame == "heading_residual":
            # The untrained decoder outputs 0 there: constant velocity.
            nn.init.zeros_(self.decoder.out_fc.weight)
            nn.init.zeros_(self.decoder.out_fc.bias)

    @property
    def encoder(self):
        return self.past_encoder if self.cfg.variant == "trajformer" else self.context_encoder

    @property
    def decoder(self):
        return self.trajectory_decoder if self.cfg.variant == "trajformer" else self.future_decoder

    def infer(self, pre_motion, heading, sample_num=None, eps=None, use_mean=False):
        """Inference (docs/imm.md §5–§6). `pre_motion` [B, H, 2] IMM units,
        `heading` [B]. z = μ + σ·ε with `eps` [B, K, nz] if given, ε = 0 if
        `use_mean`, else `randn`. Returns `infer_dec_motion` [B, K, T, 2]
        (absolute, IMM units)."""
        frame = ModelFrame(self.cfg.frame, pre_motion, heading)
        pre, head, _ = frame.inputs(pre_motion, heading)
        return frame.back(self._infer(pre, head, sample_num, eps, use_mean))

    def _infer(self, pre_motion, heading, sample_num=None, eps=None, use_mean=False):
        """`infer` in the network's coordinates."""
        data = prepare(pre_motion, heading)
        self.encoder(data)
        if eps is not None:
            sample_num = eps.shape[1]
        sample_num = sample_num or self.cfg.num_samples
        prior = self.decoder.prior(data, sample_num)
        if use_mean:
            z = prior.mu
        elif eps is not None:
            z = prior.sample_with(eps.to(prior.mu.dtype))
        else:
            z = prior.rsample()
        seq_out = self.decoder.decode(data, z, sample_num)
        dec_motion = seq_out + data["scene_orig"].unsqueeze(2)
        return dec_motion.transpose(1, 2).contiguous()

    def losses(self, pre_motion, heading, fut_motion, fut_mask, sample_k=5, kl_pairing="one_to_one"):
        """Training losses of docs/imm.md §8.2, §8.3 (weights 1): `mse`, the KL
        clipped below at 2, and best-of-K `sample`. `kl_pairing` is
        "one_to_one" (each posterior with its own prior, the intended
        AgentFormer loss; used by train.py) or "all_pairs" (the released
        broadcast of every posterior against every prior)."""
        from .losses import imm_losses  # losses.py does not import this module

        # In the network's coordinates: a rotation and a shift per step, so
        # every squared error equals the global one.
        frame = ModelFrame(self.cfg.frame, pre_motion, heading)
        pre_motion, heading, fut_motion = frame.inputs(pre_motion, heading, fut_motion)
        data = prepare(pre_motion, heading, fut_motion)
        self.encoder(data)
        self.future_encoder(data)
        b = pre_motion.shape[0]
        data["p_z_dist"] = self.decoder.prior(data, 1)
        seq_train = self.decoder.decode(data, data["q_z_samp"].view(b, 1, -1), 1)
        train_motion = (seq_train + data["scene_orig"].unsqueeze(2)).squeeze(-2)
        infer_motion = self._infer(pre_motion, heading, sample_num=sample_k)
        out = imm_losses(fut_motion, fut_mask, train_motion, infer_motion, data["q_z_dist"], data["p_z_dist"])
        if kl_pairing == "all_pairs":
            # q has μ [B, nz], p has μ [B, 1, nz]: the released KL broadcasts
            # to [B, B, nz], i.e. every posterior against every prior.
            out["kld_loss"] = (data["q_z_dist"].kl(data["p_z_dist"]).sum() / b).clamp_min(2.0)
        elif kl_pairing != "one_to_one":
            raise ValueError(f"unknown kl_pairing {kl_pairing!r}")
        return out

    def prior_mean_loss(self, pre_motion, heading, fut_motion, fut_mask, step_weights=None, norm="squared",
                        delta=0.05):
        """Masked error of the prior-mean trajectory (z = μ of p(z), the
        decode `prior-mean` b_global uses), summed over steps and averaged
        over the batch like `mse_loss`, each step scaled by `step_weights`
        [T] (None: all 1): the squared error (`norm="squared"`) or the
        Euclidean distance (`"euclidean"`, what the ADE measures), smoothed
        by `delta` (IMM units; `losses.masked_distance`). Not in the
        released recipe, which trains only the posterior decode and the best
        of K prior samples; `train_imm.py --mean-weight` adds it
        (docs/deviations.md)."""
        from .losses import masked_distance, masked_squared_error  # losses.py does not import this module

        if norm not in ("squared", "euclidean"):
            raise ValueError(f"unknown prior-mean loss norm {norm!r}")
        frame = ModelFrame(self.cfg.frame, pre_motion, heading)
        pre_motion, heading, fut_motion = frame.inputs(pre_motion, heading, fut_motion)
        mean = self._infer(pre_motion, heading, sample_num=1, use_mean=True)[:, 0]
        if norm == "squared":
            return masked_squared_error(fut_motion, fut_mask, mean, step_weights)
        return masked_distance(fut_motion, fut_mask, mean, step_weights, delta=delta)

    def inference_state_dict(self):
        """The state dict under the official `imm.*` names."""
        return {IMM_SCOPE + k: v for k, v in self.state_dict().items()}
