"""Writes the IMM golden fixtures under tests/fixtures/imm/.

For each variant (trajformer, mlp), and each in the heading frame
(`trajformer_heading`, `mlp_heading`: `ImmConfig.frame = "heading_residual"`;
the shipped KITTI IMM is the latter), it writes
- `<variant>_small.safetensors`: small-width weights under the official
  `imm.*` names (future encoder included, as in a real checkpoint), with the
  `imm` config in the `config` metadata;
- `<variant>_small_io.safetensors`: inputs (`history_m` [B,H,2] metres,
  `heading` [B]), injected `eps` [B,K,nz], and the outputs in metres
  [B,K,T,2]: `expected_f32` (the model in float32, as released),
  `expected_f64` (the same f32 weights and f32-rounded inputs evaluated in
  float64) and `expected_mean_f64` (z = μ, K = 1).

Weights are random with unit-scale activations (not the released init,
whose N(0, 0.01²) head would give near-zero trajectories).

Run: python train/make_imm_fixtures.py [out_dir]
"""

import json
import math
import sys
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import save_file

sys.path.insert(0, str(Path(__file__).resolve().parent))
from trajtrack_ref.imm import IMM, METRES_PER_IMM_UNIT, ImmConfig  # noqa: E402

SMALL = dict(
    history_len=4, horizon=12, model_dim=16, ff_dim=24, num_heads=4, nz=6,
    encoder_layers=2, decoder_layers=2, future_encoder_layers=2,
    out_mlp_dims=[20, 12], pe_len=16, num_samples=3, seed=7,
    alignment={"current_future_index": 3},
)

#: (file name, variant, frame) of each fixture.
FIXTURES = (("trajformer", "trajformer", "released"), ("mlp", "mlp", "released"),
            ("trajformer_heading", "trajformer", "heading_residual"), ("mlp_heading", "mlp", "heading_residual"))


def randomize(model: torch.nn.Module, gen: torch.Generator) -> None:
    """Unit-scale random weights: Linear W ~ N(0, 1/fan_in), biases and
    LayerNorm affine perturbed; the `pe` buffers stay as computed."""
    with torch.no_grad():
        for name, p in model.named_parameters():
            if ".norm" in name:
                base = 1.0 if name.endswith("weight") else 0.0
                p.copy_(base + 0.2 * torch.randn(p.shape, generator=gen))
            elif name.endswith("weight"):
                p.copy_(torch.randn(p.shape, generator=gen) / math.sqrt(p.shape[1]))
            else:
                p.copy_(0.2 * torch.randn(p.shape, generator=gen))


def targets() -> tuple[np.ndarray, np.ndarray]:
    """Three targets in global metres: straight, near-stationary, turning."""
    t = np.arange(4, dtype=np.float64)[:, None]
    straight = np.array([412.31, -187.93]) + t * np.array([2.13, 1.27])
    still = np.array([-55.27, 903.41]) + np.array([[0.0, 0.0], [0.04, -0.02], [0.03, 0.05], [0.07, 0.01]])
    ang = 0.25 * t[:, 0]
    turning = np.stack([130.5 + 6.0 * np.sin(ang), 77.25 + 6.0 * (1 - np.cos(ang))], axis=-1)
    history = np.stack([straight, still, turning])
    heading = np.array([math.atan2(1.27, 2.13), -2.61, 0.5])
    return history, heading


def main(out_dir: Path) -> None:
    out_dir.mkdir(parents=True, exist_ok=True)
    for name, variant, frame in FIXTURES:
        cfg = ImmConfig(variant=variant, frame=frame, **SMALL)
        gen = torch.Generator().manual_seed(20261213 + len(name))
        model = IMM(cfg)
        randomize(model, gen)
        model.eval()
        weights = {k: v.detach().float().contiguous() for k, v in model.inference_state_dict().items()}
        save_file(weights, str(out_dir / f"{name}_small.safetensors"),
                  metadata={"config": json.dumps({"imm": cfg.to_json_dict()})})

        history, heading = targets()
        pre32 = torch.from_numpy((history / METRES_PER_IMM_UNIT).astype(np.float32))
        head32 = torch.from_numpy(heading.astype(np.float32))
        eps = torch.randn((history.shape[0], cfg.num_samples, cfg.nz), generator=gen, dtype=torch.float64)
        with torch.no_grad():
            out32 = model.infer(pre32, head32, eps=eps.float()) * METRES_PER_IMM_UNIT
            model64 = IMM(cfg).double()
            model64.load_state_dict({k: v.double() for k, v in model.state_dict().items()})
            model64.eval()
            out64 = model64.infer(pre32.double(), head32.double(), eps=eps) * METRES_PER_IMM_UNIT
            mean64 = model64.infer(pre32.double(), head32.double(), use_mean=True, sample_num=1)
            mean64 = mean64 * METRES_PER_IMM_UNIT
        io = {
            "history_m": torch.from_numpy(history),
            "heading": torch.from_numpy(heading),
            "eps": eps,
            "expected_f32": out32.contiguous(),
            "expected_f64": out64.contiguous(),
            "expected_mean_f64": mean64.contiguous(),
        }
        save_file(io, str(out_dir / f"{name}_small_io.safetensors"))
        origin = torch.from_numpy(pre32[:, -1].double().numpy() * METRES_PER_IMM_UNIT)[:, None, None]
        reach = (out64 - origin).abs().max().item()
        samples = (out64 - out64[:, :1]).abs().max().item()
        steps = (out64[:, :, 1:] - out64[:, :, :-1]).abs().max().item()
        print(f"{name}: {len(weights)} tensors, max offset {reach:.3f} m, "
              f"max sample spread {samples:.3f} m, max step {steps:.3f} m, "
              f"f32 vs f64 max diff {(out32.double() - out64).abs().max().item():.2e} m")


if __name__ == "__main__":
    root = Path(__file__).resolve().parent.parent
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else root / "tests/fixtures/imm")
