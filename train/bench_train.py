"""Training throughput of `train.py`: samples/s and where a step's time goes
(a benchmark, not a test).

    python train/bench_train.py --data DIR [DIR ...] --category car --steps 30 [--preload]

Runs `--steps` optimizer steps of the trainer's own loop pieces (sampler,
collate, forward, backward, optimizer) on one thread and prints the mean
milliseconds of each phase and the samples/s, as one JSON line.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
import train  # noqa: E402
from trajtrack_ref.data import TrainSampler, load_dataset, pool_datasets  # noqa: E402
from trajtrack_ref.imm import ImmConfig  # noqa: E402
from trajtrack_ref.stage1 import preset  # noqa: E402


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--data", nargs="+", required=True)
    p.add_argument("--category", default="car")
    p.add_argument("--batch-size", type=int, default=16)
    p.add_argument("--imm-batch", type=int, default=0)
    p.add_argument("--steps", type=int, default=30)
    p.add_argument("--warmup", type=int, default=3)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--preload", action="store_true",
                   help="read every cloud before timing: the steady state of a long run, whose clouds are all in memory")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    s1cfg = preset(f"lite-{args.category}")
    imm_cfg = ImmConfig(**train.IMM_PRESETS["lite"])
    tracklets, store = pool_datasets([load_dataset(d, args.category, "train") for d in args.data])
    sampler = TrainSampler(tracklets, store, s1cfg.point_cloud_range, seed=0)
    source = train.OnlineBatches(sampler, s1cfg, args.batch_size)
    if args.preload:
        for cloud in {c for t in tracklets for c in t.clouds}:
            store.cell_cloud(cloud)
    model = train.TrajTrackTrain(s1cfg, imm_cfg)
    optim = torch.optim.AdamW(train.param_groups(model, 1e-5), lr=1e-3)
    model.train()
    phases = {"data_ms": 0.0, "forward_ms": 0.0, "backward_ms": 0.0, "optimizer_ms": 0.0}
    for step in range(args.warmup + args.steps):
        t0 = time.perf_counter()
        batch = source.next(torch.device("cpu"))
        t1 = time.perf_counter()
        losses = model(batch, 1.0, args.imm_batch)
        t2 = time.perf_counter()
        optim.zero_grad(set_to_none=True)
        losses["total"].backward()
        t3 = time.perf_counter()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 35.0)
        optim.step()
        t4 = time.perf_counter()
        if step >= args.warmup:
            for k, dt in zip(phases, (t1 - t0, t2 - t1, t3 - t2, t4 - t3)):
                phases[k] += 1e3 * dt / args.steps
    total = sum(phases.values())
    out = {"category": args.category, "batch": args.batch_size,
           "imm_batch": args.imm_batch, "threads": args.threads, "steps": args.steps,
           **{k: round(v, 1) for k, v in phases.items()},
           "samples_per_s": round(1e3 * args.batch_size / total, 1)}
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
