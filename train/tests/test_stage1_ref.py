"""Tests of the Stage 1 PyTorch reference: official names and counts, and the
spconv backbone against an independent dense emulation (docs/stage1.md §10 warns that
spconv's CPU scatter-add can be wrong; a fixture must be checked this way)."""

import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from trajtrack_ref.stage1 import SparseBasicBlock, Stage1, Stage1Config, voxelize  # noqa: E402

torch.set_num_threads(1)

FULL_CAR = dict(name="nuscenes-car", backbone_channels=[16, 16, 32, 64, 128], bev_channels=128,
                fuser_channels=[256, 256, 256, 512, 512, 512, 1024, 1024, 1024],
                head_widths=[512, 256, 128], wlh_hidden=128)
TINY = dict(name="tiny-car", backbone_channels=[4, 4, 8, 8, 8], bev_channels=8,
            fuser_channels=[8, 8, 8, 16, 16, 16, 16, 16, 16], head_widths=[16, 8, 8], wlh_hidden=8)


def test_full_car_state_dict_matches_the_official_counts():
    sd = Stage1(Stage1Config(**FULL_CAR)).state_dict()
    assert len(sd) == 225
    learnable = sum(v.numel() for k, v in sd.items()
                    if not k.endswith(("running_mean", "running_var", "num_batches_tracked")))
    assert learnable == 34_789_862
    assert list(sd["backbone.backbone.conv2.0.0.weight"].shape) == [32, 3, 3, 3, 16]
    assert "head.wlh_mlp.3.bias" in sd
    ped = Stage1(Stage1Config(**{**FULL_CAR, "box_aware": False})).state_dict()
    assert len(sd) - len(ped) == 9


def dense_conv(x, mask, weight, bias, stride):
    """Dense emulation of a spconv conv on (1, C, D, H, W): KRSC → OIDHW."""
    w = weight.permute(0, 4, 1, 2, 3)
    y = F.conv3d(x, w, None, stride=stride, padding=1)
    if stride == 1:
        out_mask = mask
    else:
        out_mask = F.conv3d(mask, torch.ones(1, 1, 3, 3, 3), stride=2, padding=1) > 0
        out_mask = out_mask.float()
    if bias is not None:
        y = y + bias.view(1, -1, 1, 1, 1)
    return y * out_mask, out_mask


def bn(m, x):
    return F.batch_norm(x, m.running_mean, m.running_var, m.weight, m.bias, False, 0.0, m.eps)


def dense_backbone(bb, feats, coords, shape):
    d, h, w = shape
    x = torch.zeros(1, 4, d, h, w)
    mask = torch.zeros(1, 1, d, h, w)
    for f, (z, y, xx) in zip(feats, coords):
        x[0, :, z, y, xx] = f
        mask[0, 0, z, y, xx] = 1
    seq = bb.conv_input
    x, mask = dense_conv(x, mask, seq[0].weight, None, 1)
    x = torch.relu(bn(seq[1], x)) * mask

    def block(b: SparseBasicBlock, x, mask):
        out, _ = dense_conv(x, mask, b.conv1.weight, b.conv1.bias, 1)
        out = torch.relu(bn(b.bn1, out)) * mask
        out, _ = dense_conv(out, mask, b.conv2.weight, b.conv2.bias, 1)
        return torch.relu(bn(b.bn2, out) + x) * mask

    for b in bb.conv1:
        x = block(b, x, mask)
    for stage in (bb.conv2, bb.conv3, bb.conv4):
        down = stage[0]
        x, mask = dense_conv(x, mask, down[0].weight, None, 2)
        x = torch.relu(bn(down[1], x)) * mask
        for b in list(stage)[1:]:
            x = block(b, x, mask)
    n, c, dd, hh, ww = x.shape
    return x.view(n, c * dd, hh, ww)


@pytest.mark.parametrize("seed", [0, 1])
def test_sparse_backbone_matches_dense_emulation(seed):
    cfg = Stage1Config(**TINY)
    model = Stage1(cfg).eval()
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for m in model.modules():
            if isinstance(m, torch.nn.BatchNorm1d):
                m.running_mean.copy_(0.1 * torch.randn(m.num_features, generator=gen))
                m.running_var.copy_(1 + 0.2 * torch.rand(m.num_features, generator=gen))
        for name, p in model.backbone.named_parameters():
            p.copy_(0.3 * torch.randn(p.shape, generator=gen))
    rng = np.random.default_rng(seed)
    pts = np.concatenate([rng.uniform(-4.7, 4.7, (600, 3)) * [1, 1, 0.3], rng.uniform(0, 255, (600, 1))], 1)
    feats, coords = voxelize(pts, cfg)
    batch = np.concatenate([np.zeros((len(coords), 1), np.int32), coords], 1)
    with torch.no_grad():
        sparse = model.backbone.backbone.sparse_bev(torch.from_numpy(feats), torch.from_numpy(batch), 1)
        dense = dense_backbone(model.backbone.backbone, torch.from_numpy(feats), coords, cfg.grid_size)
    err = (sparse - dense).norm() / dense.norm()
    assert err < 1e-5, f"relative error {err}"
