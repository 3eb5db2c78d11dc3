"""Converts an official TrajTrack mmengine checkpoint (.pth) to a trajtrack
weights file (safetensors + config metadata).

    python train/convert_checkpoint.py CKPT.pth --preset nuscenes-car OUT.safetensors

- The state dict is read from `state_dict` (mmengine; a bare state dict is
  accepted too); a `module.` prefix is stripped as mmengine's loader does.
- `head.criterion.*` (the RLE flow, training only) is dropped.
- The key set and every shape are checked against the official names for
  the preset (docs/stage1.md §8.1, docs/imm.md §9); all problems are
  reported together.
- spconv weights in the legacy layout [3, 3, 3, in, out] are permuted to
  KRSC [out, 3, 3, 3, in] (what mmdet3d does on load for module version ≠ 2).
- The config metadata `{"stage1": ..., "imm": ...}` is written; `imm` only
  when the checkpoint has `imm.*` tensors (the released widths).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import torch
from safetensors.torch import save_file

sys.path.insert(0, str(Path(__file__).resolve().parent))
from trajtrack_ref.imm import IMM, IMM_SCOPE, ImmConfig  # noqa: E402
from trajtrack_ref.stage1 import Stage1, preset  # noqa: E402

CRITERION_PREFIX = "head.criterion."


class ConversionError(ValueError):
    """The checkpoint does not match the official names or shapes."""


def load_state_dict(path: Path, unsafe: bool = False) -> dict:
    """The tensors of an mmengine checkpoint, `module.` stripped."""
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=not unsafe)
    except Exception as e:  # torch raises several types for untrusted pickles
        hint = "" if unsafe else " (if you trust the file, retry with --unsafe-load)"
        raise ConversionError(f"{path}: cannot read checkpoint: {e}{hint}") from e
    state = ckpt.get("state_dict", ckpt) if isinstance(ckpt, dict) else None
    if not isinstance(state, dict):
        raise ConversionError(f"{path}: no `state_dict` mapping")
    out = {}
    for k, v in state.items():
        if not isinstance(v, torch.Tensor):
            raise ConversionError(f"{path}: entry {k!r} is not a tensor")
        out[k[len("module."):] if k.startswith("module.") else k] = v
    return out


def expected_tensors(stage1_name: str, with_imm: bool) -> tuple[dict, dict]:
    """(name → shape, config) of the official model for the preset."""
    cfg = preset(stage1_name)
    shapes = {k: tuple(v.shape) for k, v in Stage1(cfg).state_dict().items()}
    config = {"stage1": cfg.to_json_dict()}
    if with_imm:
        imm_cfg = ImmConfig()
        shapes.update({IMM_SCOPE + k: tuple(v.shape) for k, v in IMM(imm_cfg).state_dict().items()})
        config["imm"] = imm_cfg.to_json_dict()
    return shapes, config


def fix_spconv_layout(name: str, tensor: torch.Tensor, expected: tuple) -> torch.Tensor:
    """KRSC [out,3,3,3,in] as is; legacy [3,3,3,in,out] permuted to it."""
    if tuple(tensor.shape) == expected or len(expected) != 5:
        return tensor
    out, kd, kh, kw, cin = expected
    if tuple(tensor.shape) == (kd, kh, kw, cin, out):
        return tensor.permute(4, 0, 1, 2, 3).contiguous()
    return tensor


def convert(state: dict, stage1_name: str) -> tuple[dict, dict]:
    """Checked, layout-fixed tensors and the config metadata."""
    state = {k: v for k, v in state.items() if not k.startswith(CRITERION_PREFIX)}
    with_imm = any(k.startswith(IMM_SCOPE) for k in state)
    shapes, config = expected_tensors(stage1_name, with_imm)
    missing = sorted(set(shapes) - set(state))
    unexpected = sorted(set(state) - set(shapes))
    wrong, out = [], {}
    for name, shape in shapes.items():
        if name not in state:
            continue
        t = fix_spconv_layout(name, state[name], shape)
        if tuple(t.shape) != shape:
            wrong.append(f"{name}: expected {list(shape)}, found {list(state[name].shape)}")
            continue
        if t.is_floating_point():
            t = t.float()
            if not torch.isfinite(t).all():
                wrong.append(f"{name}: non-finite values")
                continue
        elif name.endswith("num_batches_tracked"):
            t = t.long()
        out[name] = t.contiguous()
    if missing or unexpected or wrong:
        lines = [f"checkpoint does not match preset {stage1_name}:"]
        lines += [f"  missing: {n}" for n in missing]
        lines += [f"  unexpected: {n}" for n in unexpected]
        lines += [f"  {w}" for w in wrong]
        raise ConversionError("\n".join(lines))
    return out, {"config": json.dumps(config)}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("checkpoint", type=Path)
    p.add_argument("output", type=Path)
    p.add_argument("--preset", required=True, help="Stage 1 preset, e.g. nuscenes-car, nuscenes-pedestrian")
    p.add_argument("--unsafe-load", action="store_true", help="allow pickled non-tensor objects (trusted files)")
    args = p.parse_args(argv)
    try:
        tensors, meta = convert(load_state_dict(args.checkpoint, args.unsafe_load), args.preset)
    except (ConversionError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    args.output.parent.mkdir(parents=True, exist_ok=True)
    save_file(tensors, str(args.output), metadata=meta)
    print(f"wrote {args.output}: {len(tensors)} tensors")
    return 0


if __name__ == "__main__":
    sys.exit(main())
