"""Writes tests/fixtures/convert/<preset>.txt: what convert_checkpoint.py
writes for a synthetic official checkpoint of each category preset.

For every official preset (`OFFICIAL_PRESETS`), `official_state` and
`mmengine_checkpoint` build an mmengine-style checkpoint whose `state_dict`
holds the full official key set (docs/stage1.md §8, docs/imm.md §9): Stage 1, the RLE flow of
the training loss (`head.criterion.*`) and the IMM at the released widths
(`imm.*`), random values of the right shapes and dtypes, under a `module.`
prefix. It is saved with `torch.save`, converted with
`convert_checkpoint.main`, and the output is listed (`listing`): the config
metadata, then one line per tensor, `DTYPE NAME [SHAPE]`, sorted by name.

The full-width outputs are too large to commit (about 160 MB each), so the
listings stand in for them: tests/model/checkpoint_conversion.rs checks each
listing against the Rust side's own names and shapes and loads a file
written from it with `TrajTrackModel::load`; train/tests/test_checkpoint_fixtures.py
converts again and checks that the output still matches the listing.

Run (torch + spconv 2.3.8 CPU):
    python train/make_checkpoint_fixtures.py [out_dir]
"""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

import torch
from safetensors import safe_open

sys.path.insert(0, str(Path(__file__).resolve().parent))
import convert_checkpoint  # noqa: E402
from trajtrack_ref.imm import IMM, IMM_SCOPE, ImmConfig  # noqa: E402
from trajtrack_ref.losses import RLELoss  # noqa: E402
from trajtrack_ref.stage1 import Stage1, preset  # noqa: E402

OFFICIAL_PRESETS = (
    "nuscenes-car",
    "nuscenes-pedestrian",
    "nuscenes-truck",
    "nuscenes-trailer",
    "nuscenes-bus",
    "kitti-car",
)
FIXTURES = Path(__file__).resolve().parents[1] / "tests" / "fixtures" / "convert"


def official_state(stage1_name: str, with_imm: bool = True, seed: int = 1) -> dict:
    """Random tensors under the official names of the preset, the RLE flow
    included (and the IMM at the released widths when `with_imm`)."""
    gen = torch.Generator().manual_seed(seed)
    state = {}
    for k, v in Stage1(preset(stage1_name)).state_dict().items():
        state[k] = torch.randint(0, 100, (), dtype=torch.int64) if v.dtype == torch.int64 else \
            torch.randn(v.shape, generator=gen)
    for k, v in RLELoss().state_dict().items():
        state[convert_checkpoint.CRITERION_PREFIX + k] = v.clone()
    if with_imm:
        for k, v in IMM(ImmConfig()).state_dict().items():
            state[IMM_SCOPE + k] = torch.randn(v.shape, generator=gen)
    return state


def mmengine_checkpoint(state: dict) -> dict:
    """`state` as an mmengine-style checkpoint, `module.` prefixed as under DDP."""
    return {"meta": {"epoch": 40}, "state_dict": {"module." + k: v for k, v in state.items()}}


def listing(converted: Path, stage1_name: str) -> str:
    """The converted file's config metadata and tensors (dtype, name, shape), one per line."""
    lines = [
        "# convert_checkpoint.py output for a synthetic official checkpoint, preset "
        f"{stage1_name} (train/make_checkpoint_fixtures.py)",
    ]
    with safe_open(str(converted), "pt") as f:
        lines.append("config " + json.dumps(json.loads(f.metadata()["config"]), sort_keys=True))
        for name in sorted(f.keys()):
            t = f.get_slice(name)
            shape = ",".join(str(n) for n in t.get_shape())
            lines.append(f"{t.get_dtype()} {name} [{shape}]")
    return "\n".join(lines) + "\n"


def convert_synthetic(stage1_name: str, work: Path) -> str:
    """Saves the synthetic checkpoint of the preset, converts it, and lists the output."""
    ckpt, out = work / f"{stage1_name}.pth", work / f"{stage1_name}.safetensors"
    torch.save(mmengine_checkpoint(official_state(stage1_name)), ckpt)
    if convert_checkpoint.main([str(ckpt), str(out), "--preset", stage1_name]) != 0:
        raise RuntimeError(f"converting the synthetic {stage1_name} checkpoint failed")
    text = listing(out, stage1_name)
    ckpt.unlink()
    out.unlink()
    return text


def main(out_dir: Path) -> None:
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as work:
        for name in OFFICIAL_PRESETS:
            text = convert_synthetic(name, Path(work))
            (out_dir / f"{name}.txt").write_text(text)
            print(f"wrote {out_dir / name}.txt: {text.count(chr(10)) - 2} tensors")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else FIXTURES)
