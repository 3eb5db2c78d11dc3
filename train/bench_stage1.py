"""One Stage 1 step in the PyTorch + spconv reference, on the inputs of the Rust bench.

`cargo bench --bench stage1` writes `target/stage1-bench/inputs.safetensors`
(two simulated nuScenes frames in the global frame and 8 reference car boxes)
and its medians (`rust.json`). This script runs the same step (crop both
frames into each box, voxelize, backbone, conv_out, fuser, head) for the
lite and the full nuScenes car model at batch 1 and 8, with random weights,
on this CPU, and prints its times next to the Rust ones with the ratio:

  cargo bench --bench stage1 && /work/venv/bin/python train/bench_stage1.py

spconv 2.3.8's CPU path needs one torch thread (docs/stage1.md §10), so the whole
reference runs single-threaded.
"""

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch
from safetensors.numpy import load_file

sys.path.insert(0, str(Path(__file__).resolve().parent))
from make_stage1_fixtures import PRESETS, randomize  # noqa: E402  (sets one torch thread)
from trajtrack_ref.stage1 import Stage1, crop_in_range, voxelize  # noqa: E402

BENCH_DIR = Path(__file__).resolve().parent.parent / "target/stage1-bench"


def step(model: Stage1, prev: np.ndarray, this: np.ndarray, boxes: np.ndarray):
    """Crops, voxelizes and runs the model for every box; returns (output, seconds in the model)."""
    cfg = model.cfg
    feats, coords = [], []
    for t, b in enumerate(boxes):
        for j, cloud in enumerate([prev, this]):
            f, c = voxelize(crop_in_range(cloud, b[:3], b[6], cfg.point_cloud_range), cfg)
            feats.append(f)
            coords.append(np.concatenate([np.full((len(c), 1), 2 * t + j, np.int32), c], 1))
    wlh = torch.from_numpy(boxes[:, 3:6].astype(np.float32))
    start = time.perf_counter()
    with torch.no_grad():
        _, _, out = model.forward_voxels(
            torch.from_numpy(np.concatenate(feats)), torch.from_numpy(np.concatenate(coords)), 2 * len(boxes), wlh)
    return out, time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dir", type=Path, default=BENCH_DIR, help="the Rust bench's output directory")
    parser.add_argument("--repeats", type=int, default=5, help="timed steps per case (after one warm-up)")
    args = parser.parse_args()
    inputs = load_file(str(args.dir / "inputs.safetensors"))
    prev, this, boxes = inputs["points_prev"], inputs["points_this"], inputs["boxes"]
    rust_path = args.dir / "rust.json"
    rust = json.loads(rust_path.read_text()) if rust_path.exists() else {"rows": []}
    rust_ms = {(r["preset"], r["batch"]): r["ms"] for r in rust["rows"]}
    print(f"torch {torch.__version__}, {torch.get_num_threads()} thread; inputs {len(prev)} + {len(this)} points")
    print(f"Rust adapter: {rust.get('adapter', 'no rust.json')}")
    header = f"{'case':<22}{'PyTorch ms':>12}{'(model ms)':>12}{'Rust ms':>10}{'PyTorch/Rust':>14}  load"
    print(header)
    for preset in ["lite-car", "nuscenes-car"]:
        model = Stage1(PRESETS[preset]).eval()
        randomize(model, torch.Generator().manual_seed(3))
        for batch in [1, len(boxes)]:
            b = boxes[:batch]
            step(model, prev, this, b)  # warm-up
            walls, models = [], []
            for _ in range(args.repeats):
                start = time.perf_counter()
                _, model_s = step(model, prev, this, b)
                walls.append(time.perf_counter() - start)
                models.append(model_s)
            wall = statistics.median(walls) * 1e3
            inner = statistics.median(models) * 1e3
            r = rust_ms.get((preset, batch))
            ratio = f"{wall / r:>14.2f}" if r else f"{'-':>14}"
            rs = f"{r:>10.1f}" if r else f"{'-':>10}"
            load = os.getloadavg()[0]
            print(f"{preset + ' batch ' + str(batch):<22}{wall:>12.1f}{inner:>12.1f}{rs}{ratio}  {load:.1f}")


if __name__ == "__main__":
    main()
