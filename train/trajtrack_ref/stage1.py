"""PyTorch + spconv reference of TrajTrack Stage 1 (P2P-voxel), following
docs/stage1.md. Module paths reproduce the official
state_dict names (`backbone.backbone.*`, `fuse.conv.*`, `head.*`).

The same definition serves the golden fixtures and the trainer.
spconv 2.3.8 CPU pitfalls (docs/stage1.md §10) are handled here: the sparse layers run
with one torch thread, and block-conv biases are added to the active rows
after the conv instead of inside it.
"""

from __future__ import annotations

from dataclasses import dataclass, field, asdict
from typing import List, Optional

import numpy as np
import torch
from torch import nn
import spconv.pytorch as spconv

BN_EPS = 1e-3


def _patch_cpu_backward() -> None:
    """spconv 2.3.8's CPU backward asks for the current CUDA stream (unused
    on the CPU path), which fails on machines without a CUDA driver. Return
    stream 0 there; with CUDA present nothing changes."""
    import spconv.pytorch.ops as ops

    if torch.cuda.is_available() or getattr(ops, "_trajtrack_patched", False):
        return
    ops.get_current_stream = lambda: 0
    ops._trajtrack_patched = True


_patch_cpu_backward()
BN_MOMENTUM = 0.01
FUSER_STRIDES = [1, 1, 1, 2, 1, 1, 2, 1, 1]


@dataclass
class Stage1Config:
    """Mirror of the Rust `Stage1Config` (same field names, same JSON)."""
    name: str = "lite-car"
    point_cloud_range: List[float] = field(default_factory=lambda: [-4.8, -4.8, -1.5, 4.8, 4.8, 1.5])
    voxel_size: List[float] = field(default_factory=lambda: [0.075, 0.075, 0.15])
    grid_size: List[int] = field(default_factory=lambda: [21, 128, 128])
    backbone_channels: List[int] = field(default_factory=lambda: [8, 8, 16, 32, 32])
    bev_channels: int = 64
    fuser_channels: List[int] = field(default_factory=lambda: [64, 64, 64, 128, 128, 128, 256, 256, 256])
    head_widths: List[int] = field(default_factory=lambda: [128, 64, 32])
    wlh_hidden: int = 32
    box_aware: bool = True
    use_rot: bool = False

    def to_json_dict(self) -> dict:
        return asdict(self)

    def stage_depth(self) -> int:
        d = self.grid_size[0]
        for _ in range(3):
            d = (d + 2 - 3) // 2 + 1
        return d


CAR_RANGE = [-4.8, -4.8, -1.5, 4.8, 4.8, 1.5]
PED_RANGE = [-1.92, -1.92, -1.5, 1.92, 1.92, 1.5]
BIG_RANGE = [-9.6, -9.6, -3.0, 9.6, 9.6, 3.0]


def preset(name: str) -> Stage1Config:
    """The Rust `Stage1Config::preset`: `nuscenes-{car,pedestrian,truck,
    trailer,bus}`, `kitti-car`, or `lite-<category>` / `lite-kitti-car`
    (narrower, same names)."""
    if name.startswith("lite-"):
        rest = name[len("lite-"):]
        cfg = preset(rest if rest.startswith("kitti-") else "nuscenes-" + rest)
        cfg.name = name
        cfg.backbone_channels = [8, 8, 16, 32, 32]
        cfg.bev_channels = 64
        cfg.fuser_channels = [64, 64, 64, 128, 128, 128, 256, 256, 256]
        cfg.head_widths = [128, 64, 32]
        cfg.wlh_hidden = 32
        return cfg
    table = {
        "nuscenes-car": (CAR_RANGE, [0.075, 0.075, 0.15], True),
        "nuscenes-pedestrian": (PED_RANGE, [0.03, 0.03, 0.15], False),
        "nuscenes-truck": (BIG_RANGE, [0.15, 0.15, 0.3], True),
        "nuscenes-trailer": (BIG_RANGE, [0.15, 0.15, 0.3], True),
        "nuscenes-bus": (BIG_RANGE, [0.15, 0.15, 0.3], True),
        "kitti-car": (CAR_RANGE, [0.075, 0.075, 0.15], True),
    }
    if name not in table:
        raise ValueError(f"unknown Stage 1 preset {name!r}")
    rng, voxel, box_aware = table[name]
    return Stage1Config(
        name=name, point_cloud_range=list(rng), voxel_size=list(voxel), grid_size=[21, 128, 128],
        backbone_channels=[16, 16, 32, 64, 128], bev_channels=128,
        fuser_channels=[256, 256, 256, 512, 512, 512, 1024, 1024, 1024], head_widths=[512, 256, 128],
        wlh_hidden=128, box_aware=box_aware, use_rot=False)


def bn1d(c: int) -> nn.BatchNorm1d:
    return nn.BatchNorm1d(c, eps=BN_EPS, momentum=BN_MOMENTUM)


def bn2d(c: int) -> nn.BatchNorm2d:
    return nn.BatchNorm2d(c, eps=BN_EPS, momentum=BN_MOMENTUM)


def conv_with_row_bias(conv: spconv.SparseModule, x: spconv.SparseConvTensor) -> spconv.SparseConvTensor:
    """Applies a spconv conv and adds its bias to the active rows afterwards."""
    bias = conv.bias
    if bias is None:
        return conv(x)
    conv.bias = None
    try:
        out = conv(x)
    finally:
        conv.bias = bias
    return out.replace_feature(out.features + bias)


class SparseBasicBlock(spconv.SparseModule):
    """SubM(k3, bias) → BN → ReLU → SubM(k3, bias) → BN, + identity → ReLU."""

    def __init__(self, c: int, indice_key: str):
        super().__init__()
        self.conv1 = spconv.SubMConv3d(c, c, 3, padding=1, bias=True, indice_key=indice_key)
        self.bn1 = bn1d(c)
        self.conv2 = spconv.SubMConv3d(c, c, 3, padding=1, bias=True, indice_key=indice_key)
        self.bn2 = bn1d(c)

    def forward(self, x: spconv.SparseConvTensor) -> spconv.SparseConvTensor:
        identity = x.features
        out = conv_with_row_bias(self.conv1, x)
        out = out.replace_feature(torch.relu(self.bn1(out.features)))
        out = conv_with_row_bias(self.conv2, out)
        out = out.replace_feature(torch.relu(self.bn2(out.features) + identity))
        return out


class VoxelResBackBone8x(nn.Module):
    """The sparse ResNet (docs/stage1.md §4) plus conv_out to BEV (docs/stage1.md §4.5)."""

    def __init__(self, cfg: Stage1Config):
        super().__init__()
        c0, c1, c2, c3, c4 = cfg.backbone_channels
        self.sparse_shape = list(cfg.grid_size)
        self.conv_input = spconv.SparseSequential(
            spconv.SubMConv3d(4, c0, 3, padding=1, bias=False, indice_key="subm1"), bn1d(c0), nn.ReLU())
        self.conv1 = spconv.SparseSequential(SparseBasicBlock(c1, "res1"), SparseBasicBlock(c1, "res1"))

        def down(cin, cout, key):
            return spconv.SparseSequential(
                spconv.SparseConv3d(cin, cout, 3, stride=2, padding=1, bias=False, indice_key=key),
                bn1d(cout), nn.ReLU())

        self.conv2 = spconv.SparseSequential(down(c1, c2, "spconv2"), SparseBasicBlock(c2, "res2"), SparseBasicBlock(c2, "res2"))
        self.conv3 = spconv.SparseSequential(down(c2, c3, "spconv3"), SparseBasicBlock(c3, "res3"), SparseBasicBlock(c3, "res3"))
        self.conv4 = spconv.SparseSequential(down(c3, c4, "spconv4"), SparseBasicBlock(c4, "res4"), SparseBasicBlock(c4, "res4"))
        self.conv_out = ConvModule(c4 * cfg.stage_depth(), cfg.bev_channels, 1)

    def sparse_bev(self, features: torch.Tensor, coords: torch.Tensor, batch_size: int) -> torch.Tensor:
        """The last sparse stage scattered to dense BEV (N, C·D, H, W), channel c·D + d."""
        x = spconv.SparseConvTensor(features, coords.int(), self.sparse_shape, batch_size)
        x = self.conv4(self.conv3(self.conv2(self.conv1(self.conv_input(x)))))
        dense = x.dense()  # (N, C, D, H, W)
        n, c, d, h, w = dense.shape
        return dense.view(n, c * d, h, w)

    def forward(self, features: torch.Tensor, coords: torch.Tensor, batch_size: int) -> torch.Tensor:
        return self.conv_out(self.sparse_bev(features, coords, batch_size))


class ConvModule(nn.Module):
    """mmcv ConvModule as used here: conv (no bias) → BN → ReLU."""

    def __init__(self, cin: int, cout: int, k: int, stride: int = 1):
        super().__init__()
        self.conv = nn.Conv2d(cin, cout, k, stride=stride, padding=k // 2, bias=False)
        self.bn = bn2d(cout)
        self.activate = nn.ReLU()

    def forward(self, x):
        return self.activate(self.bn(self.conv(x)))


class BEVFuser(nn.Module):
    def __init__(self, cfg: Stage1Config):
        super().__init__()
        layers = []
        cin = 2 * cfg.bev_channels
        for cout, s in zip(cfg.fuser_channels, FUSER_STRIDES):
            layers.append(ConvModule(cin, cout, 3, s))
            cin = cout
        layers += [nn.AdaptiveMaxPool2d(1), nn.Flatten()]
        self.conv = nn.Sequential(*layers)

    def forward(self, bev: torch.Tensor) -> torch.Tensor:
        half = bev.shape[0] // 2
        # Items are ordered [prev_0, this_0, prev_1, this_1, ...].
        prev, this = bev[0::2], bev[1::2]
        assert prev.shape[0] == half
        return self.conv(torch.cat([prev, this], dim=1))


class VoxelHead(nn.Module):
    def __init__(self, cfg: Stage1Config):
        super().__init__()
        h0, h1, h2 = cfg.head_widths
        f = cfg.fuser_channels[-1]
        self.box_aware = cfg.box_aware
        if cfg.box_aware:
            self.wlh_mlp = nn.Sequential(nn.Linear(3, cfg.wlh_hidden), bn1d(cfg.wlh_hidden), nn.ReLU(), nn.Linear(cfg.wlh_hidden, f))
        self.regression_head = nn.Sequential(
            nn.Linear(f, h0, bias=False), bn1d(h0), nn.ReLU(),
            nn.Linear(h0, h1, bias=False), bn1d(h1), nn.ReLU(),
            nn.Linear(h1, h2, bias=False), bn1d(h2), nn.ReLU(),
            nn.Linear(h2, 6))

    def forward(self, feats: torch.Tensor, wlh: torch.Tensor) -> torch.Tensor:
        if self.box_aware:
            feats = feats + self.wlh_mlp(wlh)
        return self.regression_head(feats)


class Backbone(nn.Module):
    """Holds `backbone.backbone` so state_dict names match ResVoxelNet's."""

    def __init__(self, cfg: Stage1Config):
        super().__init__()
        self.backbone = VoxelResBackBone8x(cfg)


class Stage1(nn.Module):
    def __init__(self, cfg: Stage1Config):
        super().__init__()
        self.cfg = cfg
        self.backbone = Backbone(cfg)
        self.fuse = BEVFuser(cfg)
        self.head = VoxelHead(cfg)

    def forward_voxels(self, features, coords, batch_size, wlh):
        """Returns (sparse BEV before conv_out, fused feature, head output)."""
        bb = self.backbone.backbone
        bev = bb.sparse_bev(features, coords, batch_size)
        feats = self.fuse(bb.conv_out(bev))
        return bev, feats, self.head(feats, wlh)


def voxelize(points: np.ndarray, cfg: Stage1Config):
    """Dynamic voxelisation + per-voxel mean (docs/stage1.md §3), one batch item.

    Indices use float32 true division, as mmcv's kernel does. Returns
    (features M×4 float32, coords M×3 int32 (z, y, x)) sorted lexicographically.
    """
    pts = points.astype(np.float32)
    lo = np.array(cfg.point_cloud_range[:3], dtype=np.float32)
    vs = np.array(cfg.voxel_size, dtype=np.float32)
    span = np.array(cfg.point_cloud_range[3:], dtype=np.float32) - lo
    dims = np.round(span / vs).astype(np.int64)  # x, y, z counts
    idx = np.floor((pts[:, :3] - lo) / vs).astype(np.int64)
    ok = np.all((idx >= 0) & (idx < dims), axis=1)
    pts, idx = pts[ok], idx[ok]
    # One integer key per voxel, (z, y, x) lexicographic: np.unique sorts
    # them in that order, as it would the coordinate rows, only faster.
    key = (idx[:, 2] * dims[1] + idx[:, 1]) * dims[0] + idx[:, 0]
    uniq, inverse = np.unique(key, return_inverse=True)
    inverse = inverse.reshape(-1)
    counts = np.bincount(inverse, minlength=len(uniq)).astype(np.float64)
    wide = pts.astype(np.float64)
    sums = np.stack([np.bincount(inverse, weights=wide[:, k], minlength=len(uniq)) for k in range(4)], axis=1)
    feats = (sums / counts[:, None]).astype(np.float32)
    zyx = np.stack([uniq // (dims[1] * dims[0]), uniq // dims[0] % dims[1], uniq % dims[0]], axis=1)
    return feats, zyx.astype(np.int32)


def crop_in_range(points: np.ndarray, center, yaw: float, rng) -> np.ndarray:
    """p' = Rᵀ(p − c) for a yaw-only box, strict range test; empty → zero point."""
    c, s = np.cos(yaw), np.sin(yaw)
    d = points[:, :3] - np.asarray(center, dtype=np.float64)
    local = np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], d[:, 2]], axis=1).astype(np.float32)
    out = np.concatenate([local, points[:, 3:4].astype(np.float32)], axis=1)
    lo, hi = np.array(rng[:3], np.float32), np.array(rng[3:], np.float32)
    keep = np.all((out[:, :3] > lo) & (out[:, :3] < hi), axis=1)
    out = out[keep]
    return out if len(out) else np.zeros((1, 4), np.float32)
