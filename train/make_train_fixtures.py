"""Writes the training-export golden fixtures under tests/fixtures/train/.

A tiny Stage 1 + tiny IMM (`TrajTrackTrain`, the trainer's model) takes a
few optimizer steps on synthetic car pairs, gets unit-scale random weights and
BN statistics (so that every layer changes the outputs), and is exported with
`train.export` exactly as the trainer exports `assets/*.safetensors`:

- `tiny_export.safetensors`: Stage 1 tensors unprefixed, IMM under `imm.`,
  config metadata {"stage1", "imm"};
- `tiny_export_io.safetensors`: one Stage 1 step (crops in the reference box
  frame, `wlh`, `output` [1, 6]) and the IMM with injected ε (`history_m`,
  `heading`, `eps`, `expected_f64` [B, K, T, 2] metres, float64 evaluation of
  the exported float32 weights).

Run (torch + spconv 2.3.8 CPU): python train/make_train_fixtures.py [out_dir]
"""

import sys
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import save_file

sys.path.insert(0, str(Path(__file__).resolve().parent))
from make_imm_fixtures import randomize as randomize_imm  # noqa: E402
from make_stage1_fixtures import car_scan, randomize as randomize_stage1  # noqa: E402
from train import TrajTrackTrain, collate, export  # noqa: E402
from trajtrack_ref.imm import IMM, METRES_PER_IMM_UNIT, ImmConfig  # noqa: E402
from trajtrack_ref.stage1 import Stage1Config, crop_in_range  # noqa: E402

torch.set_num_threads(1)

TINY_STAGE1 = dict(name="tiny-car", backbone_channels=[4, 4, 8, 8, 8], bev_channels=8,
                   fuser_channels=[8, 8, 8, 16, 16, 16, 16, 16, 16], head_widths=[16, 8, 8], wlh_hidden=8)
TINY_IMM = dict(history_len=4, horizon=12, model_dim=16, ff_dim=24, num_heads=4, nz=6, encoder_layers=2,
                decoder_layers=2, future_encoder_layers=2, out_mlp_dims=[20, 12], pe_len=16, num_samples=3,
                seed=7, alignment={"current_future_index": 3})


def synthetic_sample(rng: np.random.Generator, cfg: Stage1Config) -> dict:
    """A car moving by (dx, dy) between two frames, and a straight trajectory."""
    ref_c, yaw = np.array([20.0, 5.0, 0.8]), 0.4
    move = rng.uniform(-1.0, 1.0, 2)
    c, s = np.cos(yaw), np.sin(yaw)
    this_c = ref_c + np.array([c * move[0] - s * move[1], s * move[0] + c * move[1], 0.0])
    prev = crop_in_range(car_scan(rng, ref_c, yaw, 300), ref_c, yaw, cfg.point_cloud_range)
    this = crop_in_range(car_scan(rng, this_c, yaw, 300), ref_c, yaw, cfg.point_cloud_range)
    start, vel = rng.uniform(-50, 50, 2), rng.uniform(-1, 1, 2)
    t = np.arange(16)[:, None]
    track = (start + vel * t) / METRES_PER_IMM_UNIT
    return {"prev_points": prev, "this_points": this, "wlh": np.array([1.9, 4.5, 1.6], np.float32),
            "box_label": np.array([move[0], move[1], 0.0], np.float32),
            "history": track[:4].astype(np.float32), "future": track[4:].astype(np.float32),
            "future_mask": np.ones(12, np.float32), "heading": np.float32(np.arctan2(vel[1], vel[0]))}


def main(out_dir: Path) -> None:
    out_dir.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(3)
    rng = np.random.default_rng(4)
    s1cfg = Stage1Config(**TINY_STAGE1)
    model = TrajTrackTrain(s1cfg, ImmConfig(**TINY_IMM))
    optim = torch.optim.AdamW(model.parameters(), lr=1e-3)
    model.train()
    for _ in range(5):
        losses = model(collate([synthetic_sample(rng, s1cfg) for _ in range(4)], s1cfg, torch.device("cpu")))
        optim.zero_grad()
        losses["total"].backward()
        optim.step()
    # A few steps leave the outputs near the head's bias; unit-scale random
    # weights and BN statistics (as the other golden fixtures) make every
    # layer matter for the comparison. The export path is the trainer's.
    gen = torch.Generator().manual_seed(12)
    randomize_stage1(model.stage1, gen)
    randomize_imm(model.imm, gen)
    model.eval()
    export(model, out_dir / "tiny_export.safetensors")

    sample = synthetic_sample(rng, s1cfg)
    batch = collate([sample], s1cfg, torch.device("cpu"))
    gen = torch.Generator().manual_seed(9)
    history_m = torch.from_numpy(np.stack([synthetic_sample(rng, s1cfg)["history"] for _ in range(2)])).double()
    history_m = history_m * METRES_PER_IMM_UNIT
    heading = torch.tensor([0.3, -2.0], dtype=torch.float64)
    k = model.imm.cfg.num_samples
    eps = torch.randn((2, k, model.imm.cfg.nz), generator=gen, dtype=torch.float64)
    with torch.no_grad():
        _, _, out = model.stage1.forward_voxels(batch["voxel_features"], batch["voxel_coords"], 2, batch["wlh"])
        imm64 = IMM(model.imm.cfg).double()
        imm64.load_state_dict({k_: v.double() for k_, v in model.imm.state_dict().items()})
        imm64.eval()
        pre = (history_m / METRES_PER_IMM_UNIT).float().double()
        expected = imm64.infer(pre, heading, eps=eps) * METRES_PER_IMM_UNIT
    io = {
        "points_prev": torch.from_numpy(sample["prev_points"]), "points_this": torch.from_numpy(sample["this_points"]),
        "point_counts": torch.tensor([len(sample["prev_points"]), len(sample["this_points"])], dtype=torch.float32),
        "wlh": torch.from_numpy(sample["wlh"][None]), "output": out.contiguous(),
        "history_m": history_m.contiguous(), "heading": heading, "eps": eps, "expected_f64": expected.contiguous(),
    }
    save_file(io, str(out_dir / "tiny_export_io.safetensors"))
    print(f"Stage 1 output {out.numpy().round(4)}, IMM reach {expected.abs().max().item():.2f} m")


if __name__ == "__main__":
    root = Path(__file__).resolve().parent.parent
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else root / "tests/fixtures/train")
