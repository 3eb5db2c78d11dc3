"""Writes Stage 1 golden fixtures: `<stem>.safetensors` and `<stem>_io.safetensors`
(stem = the preset name with `_` for `-`).

- `<stem>.safetensors`: random weights under the official names (BN
  statistics included), with the Stage 1 config as JSON under the metadata
  key `config`, member `stage1`.
- `<stem>_io.safetensors`: two crops of a synthetic car (prev, this) in
  the reference box frame, `wlh`, the per-frame voxel features/coords, each
  sparse stage's output (`sparse.convK.features` [N, C] and
  `sparse.convK.coords` [N, 4] = (b, z, y, x), int64, K = 1..4), the BEV map
  [2, C·D, 16, 16], the fused feature [1, F] and the head output [1, 6].
- `<stem>_dense.safetensors`: the same weights on a current crop of more
  than 8,192 points (a close car in a 64-beam sweep holds 14,000 to
  15,000), all of them voxelized as the released model does:
  `points_prev`, `points_this`, `point_counts`, `wlh`, the current frame's
  voxel means `voxel_features` [M, 4] at `voxel_coords` [M, 3] = (z, y, x),
  int64, and the head output `output` [1, 6].

Run (torch + spconv 2.3.8 CPU):
  python train/make_stage1_fixtures.py              # tiny-car → tests/fixtures/stage1 (committed)
  python train/make_stage1_fixtures.py --preset nuscenes-car --out DIR   # full width, not committed
"""

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np
import spconv.pytorch as spconv
import torch
from safetensors.torch import save_file

sys.path.insert(0, str(Path(__file__).resolve().parent))
from trajtrack_ref.stage1 import Stage1, Stage1Config, crop_in_range, voxelize  # noqa: E402

torch.set_num_threads(1)  # spconv 2.3.8 CPU scatter-add is wrong with more threads


def randomize(model: torch.nn.Module, gen: torch.Generator) -> None:
    """He-scaled weights and perturbed BN statistics, so every layer matters."""
    with torch.no_grad():
        for mod_name, m in model.named_modules():
            if isinstance(m, (torch.nn.BatchNorm1d, torch.nn.BatchNorm2d)):
                c = m.num_features
                m.weight.copy_(1.0 + 0.2 * torch.randn(c, generator=gen))
                m.bias.copy_(0.1 * torch.randn(c, generator=gen))
                m.running_mean.copy_(0.1 * torch.randn(c, generator=gen))
                m.running_var.copy_(1.0 + 0.3 * torch.rand(c, generator=gen))
            elif isinstance(m, (torch.nn.Linear, torch.nn.Conv2d, spconv.SubMConv3d, spconv.SparseConv3d)):
                w = m.weight
                fan_in = w.numel() // w.shape[0]
                w.copy_(torch.randn(w.shape, generator=gen) * math.sqrt(2.0 / fan_in))
                if getattr(m, "bias", None) is not None:
                    m.bias.copy_(0.1 * torch.randn(m.bias.shape, generator=gen))


def car_scan(rng: np.random.Generator, center, yaw, n: int) -> np.ndarray:
    """Points on the visible faces of a 4.5×1.9×1.6 m car plus some ground."""
    l, w, h = 4.5, 1.9, 1.6
    pts = []
    for _ in range(n):
        face = rng.integers(0, 3)
        if face == 0:  # side at +y
            p = [rng.uniform(-l / 2, l / 2), w / 2, rng.uniform(-h / 2, h / 2)]
        elif face == 1:  # rear at -x
            p = [-l / 2, rng.uniform(-w / 2, w / 2), rng.uniform(-h / 2, h / 2)]
        else:  # ground around the car
            p = [rng.uniform(-4.5, 4.5), rng.uniform(-4.5, 4.5), -h / 2 - 0.05]
        pts.append(p)
    pts = np.asarray(pts) + rng.normal(0, 0.02, (n, 3))
    c, s = math.cos(yaw), math.sin(yaw)
    world = np.stack([c * pts[:, 0] - s * pts[:, 1], s * pts[:, 0] + c * pts[:, 1], pts[:, 2]], 1) + center
    intensity = rng.uniform(0, 255, (n, 1))
    return np.concatenate([world, intensity], 1)


# Car-range presets (the Rust `Stage1Config::preset` widths; range, voxel and
# grid are the car defaults of `Stage1Config`).
PRESETS = {
    "tiny-car": Stage1Config(
        name="tiny-car", backbone_channels=[4, 4, 8, 8, 8], bev_channels=8,
        fuser_channels=[8, 8, 8, 16, 16, 16, 16, 16, 16], head_widths=[16, 8, 8], wlh_hidden=8),
    "lite-car": Stage1Config(name="lite-car"),
    "nuscenes-car": Stage1Config(
        name="nuscenes-car", backbone_channels=[16, 16, 32, 64, 128], bev_channels=128,
        fuser_channels=[256, 256, 256, 512, 512, 512, 1024, 1024, 1024], head_widths=[512, 256, 128],
        wlh_hidden=128),
}


def record_sparse_stages(model: Stage1) -> dict:
    """Forward hooks that keep each sparse stage's output as (features, coords)."""
    kept = {}
    bb = model.backbone.backbone
    for name in ["conv1", "conv2", "conv3", "conv4"]:
        def hook(_module, _inputs, out, name=name):
            kept[f"sparse.{name}.features"] = out.features.contiguous()
            kept[f"sparse.{name}.coords"] = out.indices.long().contiguous()
        getattr(bb, name).register_forward_hook(hook)
    return kept


def forward(model: Stage1, cfg: Stage1Config, prev: np.ndarray, this: np.ndarray, wlh: torch.Tensor):
    """Voxelizes both crops (every point) and runs the network: the voxel
    features and coords (b, z, y, x) of both frames, BEV, fused feature, output."""
    vf, vc = [], []
    for b, pts in enumerate([prev, this]):
        f, c = voxelize(pts, cfg)
        vf.append(f)
        vc.append(np.concatenate([np.full((len(c), 1), b, np.int32), c], 1))
    feats = torch.from_numpy(np.concatenate(vf))
    coords = torch.from_numpy(np.concatenate(vc))
    with torch.no_grad():
        bev, fused, out = model.forward_voxels(feats, coords, 2, wlh)
    return feats, coords, bev, fused, out


def write_dense(model: Stage1, cfg: Stage1Config, out_dir: Path, stem: str) -> None:
    """The `<stem>_dense.safetensors` fixture: a current crop of more than 8,192 points."""
    rng = np.random.default_rng(9)
    ref_center, ref_yaw = np.array([12.0, -3.0, 0.8]), -0.2
    prev = crop_in_range(car_scan(rng, ref_center + [0.1, 0.0, 0.0], -0.2, 600), ref_center, ref_yaw, cfg.point_cloud_range)
    this = crop_in_range(car_scan(rng, ref_center + [0.6, -0.1, 0.0], -0.18, 9400), ref_center, ref_yaw, cfg.point_cloud_range)
    n = len(this)
    assert n > 8192, n
    wlh = torch.tensor([[1.9, 4.5, 1.6]], dtype=torch.float32)
    feats, coords, _, _, out = forward(model, cfg, prev, this, wlh)
    current = (coords[:, 0] == 1).numpy()
    # What the old 8,192-point cap (every (n/8192)-th point) gave, for the record.
    capped = forward(model, cfg, prev, this[np.arange(8192) * n // 8192], wlh)[4]
    io = {
        "points_prev": torch.from_numpy(prev), "points_this": torch.from_numpy(this), "wlh": wlh,
        "point_counts": torch.tensor([len(prev), n], dtype=torch.float32),
        "voxel_features": feats[current].contiguous(), "voxel_coords": coords[current][:, 1:].long().contiguous(),
        "output": out.contiguous(),
    }
    save_file(io, str(out_dir / f"{stem}_dense.safetensors"))
    print(f"dense: prev {len(prev)} pts, this {n} pts, {int(current.sum())} current voxels, "
          f"output {out.numpy().round(4)}; capped at 8,192 points: max |diff| {float((capped - out).abs().max()):.3e}")


def main(preset: str, out_dir: Path) -> None:
    out_dir.mkdir(parents=True, exist_ok=True)
    cfg = PRESETS[preset]
    stem = preset.replace("-", "_")
    gen = torch.Generator().manual_seed(11)
    model = Stage1(cfg).eval()
    randomize(model, gen)
    stages = record_sparse_stages(model)
    rng = np.random.default_rng(5)

    ref_center, ref_yaw = np.array([20.0, 5.0, 0.8]), 0.4
    prev = crop_in_range(car_scan(rng, ref_center + [0.1, 0.0, 0.0], 0.4, 900), ref_center, ref_yaw, cfg.point_cloud_range)
    this = crop_in_range(car_scan(rng, ref_center + [0.9, 0.3, 0.0], 0.42, 800), ref_center, ref_yaw, cfg.point_cloud_range)
    wlh = torch.tensor([[1.9, 4.5, 1.6]], dtype=torch.float32)

    feats, coords, bev, fused, out = forward(model, cfg, prev, this, wlh)

    state = {k: v.contiguous() for k, v in model.state_dict().items()}
    save_file(state, str(out_dir / f"{stem}.safetensors"), metadata={"config": json.dumps({"stage1": cfg.to_json_dict()})})
    io = {
        "points_prev": torch.from_numpy(prev), "points_this": torch.from_numpy(this), "wlh": wlh,
        "point_counts": torch.tensor([len(prev), len(this)], dtype=torch.float32),
        "voxel_features": feats, "voxel_coords": coords,
        "bev": bev.contiguous(), "feature": fused.contiguous(), "output": out.contiguous(),
        **stages,
    }
    save_file(io, str(out_dir / f"{stem}_io.safetensors"))
    print(f"prev {len(prev)} pts, this {len(this)} pts, voxels {len(feats)}, output {out.numpy().round(4)}")
    write_dense(model, cfg, out_dir, stem)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", choices=sorted(PRESETS), default="tiny-car")
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parent.parent / "tests/fixtures/stage1")
    args = parser.parse_args()
    main(args.preset, args.out)
