"""Stage 1 error on ground-truth pairs: bias and spread per axis, by motion
bin and by point count (issue: "find why it drifts").

    python train/diagnose.py --data DIR --split val --category car \\
        --weights assets/lite-car.safetensors [--bn-train] [--max-pairs 400]

Each pair is (frame t−1, frame t) of a tracklet with the reference box the
previous ground-truth box (the sampler's candidate 0, no flip): the label is
the current GT centre in the reference box's frame. Prints, per bin, the
number of pairs and the mean (bias) and standard deviation (spread) of
prediction − label on x, y, z, and the same for the zero-motion prediction.
`--bn-train` runs BatchNorm with batch statistics instead of the running
ones (a check for train/inference BN drift).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import load_file

sys.path.insert(0, str(Path(__file__).resolve().parent))
from trajtrack_ref.data import crop_window, load_dataset  # noqa: E402
from trajtrack_ref.stage1 import Stage1, Stage1Config  # noqa: E402
from train import voxel_batch  # noqa: E402

#: Motion bins of the current GT step, metres per frame.
MOTION_BINS = [("parked", 0.0, 0.05), ("slow", 0.05, 1.0), ("fast", 1.0, 1e9)]
#: Point-count bins of the current crop.
POINT_BINS = [("≤ 50 pts", 0, 50), ("51–500 pts", 51, 500), ("> 500 pts", 501, 1 << 30)]


def load_stage1(path: Path) -> Stage1:
    """Stage 1 of a shipped safetensors file (official names, config metadata)."""
    from safetensors import safe_open

    with safe_open(str(path), "pt") as f:
        cfg = json.loads(f.metadata()["config"])["stage1"]
    model = Stage1(Stage1Config(**cfg))
    state = {k: v for k, v in load_file(str(path)).items() if not k.startswith("imm.")}
    model.load_state_dict(state, strict=True)
    return model


def pairs(tracklets, store, rng_box, max_pairs: int, seed: int):
    """(prev crop, this crop, wlh, label, motion, points) for GT pairs."""
    all_pairs = [(tr, t) for tr in tracklets for t in range(1, len(tr.boxes))]
    order = np.random.default_rng(seed).permutation(len(all_pairs))[:max_pairs]
    for i in order:
        tr, t = all_pairs[i]
        ref, cur = tr.boxes[t - 1], tr.boxes[t]
        this_pts = crop_window(store.cell_cloud(tr.clouds[t]), ref.center, ref.yaw, rng_box)
        n = 0 if len(this_pts) == 1 and not this_pts.any() else len(this_pts)
        if n <= 5:
            continue
        prev_pts = crop_window(store.cell_cloud(tr.clouds[t - 1]), ref.center, ref.yaw, rng_box)
        label = ref.to_local(cur.center)
        yield prev_pts, this_pts, ref.wlh.astype(np.float32), label, float(np.linalg.norm(cur.center[:2] - ref.center[:2])), n


@torch.no_grad()
def predict(model: Stage1, batch, bn_train: bool) -> np.ndarray:
    v = voxel_batch([(prev, this) for prev, this, *_rest in batch], model.cfg, torch.device("cpu"))
    model.train(bn_train)
    wlh = torch.from_numpy(np.stack([b[2] for b in batch]))
    _, _, out = model.forward_voxels(v["voxel_features"], v["voxel_coords"], v["batch_size"], wlh)
    return out.numpy()


def report(name: str, err: np.ndarray, zero: np.ndarray) -> dict:
    row = {"bin": name, "pairs": int(len(err))}
    if len(err):
        row.update({"bias": err.mean(0).round(4).tolist(), "spread": err.std(0).round(4).tolist(),
                    "median_xy_m": float(np.median(np.linalg.norm(err[:, :2], axis=1)).round(4)),
                    "zero_median_xy_m": float(np.median(np.linalg.norm(zero[:, :2], axis=1)).round(4))})
    return row


def main(argv=None) -> list:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--data", required=True)
    p.add_argument("--split", default="val")
    p.add_argument("--category", default="car")
    p.add_argument("--weights", type=Path, required=True)
    p.add_argument("--max-pairs", type=int, default=400)
    p.add_argument("--batch", type=int, default=16)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--bn-train", action="store_true")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    model = load_stage1(args.weights)
    tracklets, store = load_dataset(args.data, args.category, args.split)
    rows, batch = [], []
    for item in pairs(tracklets, store, model.cfg.point_cloud_range, args.max_pairs, args.seed):
        batch.append(item)
        if len(batch) == args.batch:
            rows.extend(zip(batch, predict(model, batch, args.bn_train)))
            batch = []
    if batch:
        rows.extend(zip(batch, predict(model, batch, args.bn_train)))
    label = np.array([b[3] for b, _ in rows])
    pred = np.array([o[:3] for _, o in rows])
    motion = np.array([b[4] for b, _ in rows])
    npts = np.array([b[5] for b, _ in rows])
    err, zero = pred - label, -label
    out = [report("all", err, zero)]
    for name, lo, hi in MOTION_BINS:
        m = (motion >= lo) & (motion < hi)
        out.append(report(name, err[m], zero[m]))
    for name, lo, hi in POINT_BINS:
        m = (npts >= lo) & (npts <= hi)
        out.append(report(name, err[m], zero[m]))
    sigma = 1 / (1 + np.exp(-np.array([o[3:6] for _, o in rows])))
    print(f"{args.category} {args.weights.name} bn_train={args.bn_train}: mean sigma {sigma.mean(0).round(3).tolist()}")
    for r in out:
        print(json.dumps(r, ensure_ascii=False))
    return out


if __name__ == "__main__":
    main()
