"""Training losses of TrajTrack.

- Stage 1: the RLE loss (Residual Log-likelihood Estimation, the mmpose
  `RLELoss` with `residual=True`, `q_dis='laplace'`, `size_average=True`) over
  the head's (dx, dy, dz) and sigma logits, with a 3-D RealNVP flow whose
  tensors are the checkpoint's `head.criterion.flow_model.*` (docs/stage1.md
  §8.1: loc [3], cov [3,3], mask [9,3], s/t.{0..8}.{0,2,4}). Training only; the
  exporter drops them.
- IMM: MSE reconstruction, KL(posterior ‖ prior) clipped below at 2.0 and the
  best-of-K variety loss (docs/imm.md §8.3), with the **one-to-one** KL
  (each posterior against its own prior), not the released all-pairs broadcast.
- Joint objective: Stage 1 + λ·IMM, λ = 1 as in the released code (docs/imm.md §8.3).
"""

from __future__ import annotations

import math

import torch
from torch import nn

#: Lower clip of the batch KL (released `min_clip`).
KLD_MIN_CLIP = 2.0


class RealNVP(nn.Module):
    """RealNVP flow over D = 3 dims, 9 affine couplings (mask [9, 3])."""

    def __init__(self, dims: int = 3, hidden: int = 64):
        super().__init__()
        self.register_buffer("loc", torch.zeros(dims))
        self.register_buffer("cov", torch.eye(dims))
        # Each coupling keeps one coordinate and transforms the other two;
        # the kept coordinate cycles x, y, z three times.
        self.register_buffer("mask", torch.eye(dims).repeat(3, 1))
        self.s = nn.ModuleList([self._net(dims, hidden, True) for _ in range(len(self.mask))])
        self.t = nn.ModuleList([self._net(dims, hidden, False) for _ in range(len(self.mask))])
        for m in self.modules():
            if isinstance(m, nn.Linear):
                nn.init.xavier_uniform_(m.weight, gain=0.01)

    @staticmethod
    def _net(dims, hidden, tanh):
        layers = [nn.Linear(dims, hidden), nn.LeakyReLU(), nn.Linear(hidden, hidden), nn.LeakyReLU(),
                  nn.Linear(hidden, dims)]
        return nn.Sequential(*(layers + [nn.Tanh()] if tanh else layers))

    def backward_p(self, x):
        """x → z through the inverse couplings, with log|det ∂z/∂x|."""
        log_det, z = x.new_zeros(x.shape[0]), x
        for i in reversed(range(len(self.t))):
            m = self.mask[i]
            z_ = m * z
            s = self.s[i](z_) * (1 - m)
            t = self.t[i](z_) * (1 - m)
            z = (1 - m) * (z - t) * torch.exp(-s) + z_
            log_det = log_det - s.sum(dim=1)
        return z, log_det

    def log_prob(self, x):
        z, log_det = self.backward_p(x)
        d = x.shape[1]
        diff = z - self.loc
        maha = (diff @ torch.linalg.inv(self.cov) * diff).sum(dim=1)
        log_norm = 0.5 * (d * math.log(2 * math.pi) + torch.logdet(self.cov))
        return -0.5 * maha - log_norm + log_det


class RLELoss(nn.Module):
    """RLE with a Laplace residual: Σ over batch and dims of
    log σ − log φ(ē) + log(2σ) + |ē|, ē = (pred − target)/σ, divided by B.
    σ = sigmoid(logits). As in mmpose, log φ (one value per sample) is
    broadcast over the D dims."""

    def __init__(self, dims: int = 3):
        super().__init__()
        self.flow_model = RealNVP(dims)

    def forward(self, pred, sigma_logits, target):
        sigma = sigma_logits.sigmoid()
        error = (pred - target) / (sigma + 1e-9)
        log_phi = self.flow_model.log_prob(error).unsqueeze(1)
        nf_loss = torch.log(sigma) - log_phi
        loss_q = torch.log(sigma * 2) + torch.abs(error)
        return (nf_loss + loss_q).sum() / pred.shape[0]


def gaussian_kl(mu_q, logvar_q, mu_p, logvar_p):
    """Elementwise KL(q ‖ p) of diagonal Gaussians, the released formula
    (with its 1e-8 guards on σ_p)."""
    sq, sp = torch.exp(0.5 * logvar_q), torch.exp(0.5 * logvar_p)
    term1 = (mu_q - mu_p) / (sp + 1e-8)
    term2 = sq / (sp + 1e-8)
    return 0.5 * (term1 * term1 + term2 * term2) - 0.5 - torch.log(term2)


def step_mask(fut_motion, fut_mask, step_weights=None):
    """`fut_mask` [B,T] in `fut_motion`'s dtype, each step scaled by
    `step_weights` [T] (None: all 1)."""
    mask = fut_mask.to(fut_motion.dtype)
    return mask if step_weights is None else mask * step_weights.to(mask)


def masked_squared_error(fut_motion, fut_mask, motion, step_weights=None):
    """Squared error of `motion` [B,T,2] against `fut_motion` over the valid
    steps of `fut_mask` [B,T], summed over steps and axes, averaged over B
    (the released `mse` loss); `step_weights` [T] scales each step's error
    (None: all 1)."""
    mask = step_mask(fut_motion, fut_mask, step_weights)
    return ((fut_motion - motion).pow(2) * mask.unsqueeze(-1)).sum() / fut_motion.shape[0]


def masked_distance(fut_motion, fut_mask, motion, step_weights=None, delta=0.0):
    """Smoothed Euclidean distance √(d² + δ²) − δ of `motion` [B,T,2] from
    `fut_motion` over the valid steps of `fut_mask` [B,T], summed over steps,
    averaged over B: the ADE's own measure, which a few far-off windows do
    not dominate as they do the squared error. `step_weights` [T] as in
    `masked_squared_error`. δ (`delta`, in the inputs' units) rounds the
    kink at 0: with δ = 0, a model whose windows mostly sit at zero error
    (parked cars under constant velocity) gets a gradient of full size from
    each of them, and does not move off it (docs/imm.md §8)."""
    mask = step_mask(fut_motion, fut_mask, step_weights)
    d2 = max(delta * delta, 1e-12)  # keeps the gradient at 0 finite
    dist = ((fut_motion - motion).pow(2).sum(-1) + d2).sqrt() - math.sqrt(d2)
    return (dist * mask).sum() / fut_motion.shape[0]


def imm_losses(fut_motion, fut_mask, train_motion, infer_motion, q, p):
    """IMM losses (docs/imm.md §8.3, weights 1) with the one-to-one KL (docs/deviations.md §3).

    fut_motion [B,T,2], fut_mask [B,T], train_motion [B,T,2] (decoded from
    the posterior sample), infer_motion [B,K,T,2] (K prior samples); q and p
    are `Normal`s with μ [B, nz] (p may be [B,1,nz]: it is flattened so every
    posterior is compared with its own prior only).
    """
    b = fut_motion.shape[0]
    mask = fut_mask.to(fut_motion.dtype).unsqueeze(-1)
    mse = masked_squared_error(fut_motion, fut_mask, train_motion)
    kl = gaussian_kl(q.mu.reshape(b, -1), q.logvar.reshape(b, -1), p.mu.reshape(b, -1), p.logvar.reshape(b, -1))
    kld = (kl.sum() / b).clamp_min(KLD_MIN_CLIP)
    diff = (infer_motion - fut_motion.unsqueeze(1)) * mask.unsqueeze(1)
    sample = diff.pow(2).sum(dim=(-1, -2)).min(dim=1)[0].mean()
    return {"mse_loss": mse, "kld_loss": kld, "sample_loss": sample}


def total_loss(losses: dict, imm_weight: float = 1.0):
    """Joint objective: regression (RLE) + λ·(mse + kld + sample)."""
    imm = losses["mse_loss"] + losses["kld_loss"] + losses["sample_loss"]
    return losses["regression_loss"] + imm_weight * imm
