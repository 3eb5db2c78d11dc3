"""Writes tests/fixtures/train/pair_input.safetensors: the Stage 1 input that
the trainer builds for the first pair (frames 0 → 1) of the first car
tracklets of a small simulated nuScenes-preset set, with the crop range of
the tiny Stage 1 test weights (tests/fixtures/stage1/tiny_car.safetensors),
so that `tests/model/train_inference_input.rs` can check that the tracker, given
the same pair, builds the same input.

The trainer's input is `TrainSampler.try_sample` for candidate 0 (reference
box = the previous frame's ground truth, no perturbation) with the flip
augmentation off: the previous frame's points cut around the reference box,
the current frame's points cut around the same box (both in its frame), and
the box size `wlh`. At frame 1 the tracker's reference is the first box,
which is that same ground truth, so both sides must give the same points.

Tensors, per kept tracklet i (in the reader's order):
- `prev.<i>`, `this.<i>`: [N, 4] float32 (x, y, z, intensity), box frame;
- `wlh.<i>`: [3] float32.
Metadata `config` (JSON, as the weight files), member `pairs`: `simulate`
(the command's arguments), `tokens` (the tracklets' instance tokens, index
i) and `cloud_points` (the raw point counts of each tracklet's frames 0 and
1, which tell a changed simulator from a changed crop).

Run (numpy and safetensors):
  cargo run --release -- simulate <SIMULATE args below> --out /tmp/pairs
  python train/make_input_fixture.py /tmp/pairs tests/fixtures/train/pair_input.safetensors
"""

import json
import sys
from pathlib import Path

import numpy as np
from safetensors import safe_open
from safetensors.numpy import save_file

sys.path.insert(0, str(Path(__file__).resolve().parent))
from trajtrack_ref.data import TrainSampler, load_dataset  # noqa: E402

WEIGHTS = Path(__file__).resolve().parent.parent / "tests/fixtures/stage1/tiny_car.safetensors"

# The arguments of `trajtrack simulate` that made the fixture's data set; the
# Rust test runs the same command.
SIMULATE = ["--scenes", "2", "--val-scenes", "1", "--frames", "3", "--seed", "14"]
# Pairs kept (the first ones with enough points), to keep the fixture small.
MAX_PAIRS = 6


def main(root: Path, out: Path) -> None:
    tracklets, store = load_dataset(root, "car", "val")
    with safe_open(str(WEIGHTS), "np") as f:
        point_range = json.loads(f.metadata()["config"])["stage1"]["point_cloud_range"]
    sampler = TrainSampler(tracklets, store, point_range, num_candidates=1, flip=False)
    tensors, tokens, counts = {}, [], []
    for k, tr in enumerate(sampler.tracklets):
        if len(tr.boxes) < 2 or len(tokens) == MAX_PAIRS:
            continue
        index = (int(sampler.starts[k]) + 1) * sampler.num_candidates
        sample = sampler.try_sample(index)
        if sample is None:  # too few points in the current crop: the sampler skips the pair
            continue
        i = len(tokens)
        tensors[f"prev.{i}"] = np.ascontiguousarray(sample["prev_points"], np.float32)
        tensors[f"this.{i}"] = np.ascontiguousarray(sample["this_points"], np.float32)
        tensors[f"wlh.{i}"] = np.ascontiguousarray(sample["wlh"], np.float32)
        tokens.append(tr.token)
        counts.append([len(store.get(tr.clouds[0])), len(store.get(tr.clouds[1]))])
    if not tokens:
        raise SystemExit(f"{root}: no car pair with enough points")
    pairs = {"simulate": SIMULATE, "tokens": tokens, "cloud_points": counts}
    save_file(tensors, str(out), metadata={"config": json.dumps({"pairs": pairs})})
    print(f"{out}: {len(tokens)} pairs, {sum(len(v) for k, v in tensors.items() if k.startswith('this'))} "
          f"current-frame points")


if __name__ == "__main__":
    if len(sys.argv) != 3:
        raise SystemExit(__doc__)
    main(Path(sys.argv[1]), Path(sys.argv[2]))
