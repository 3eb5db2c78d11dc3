"""Training throughput of `train.py`: samples/s and where a step's time goes
(a benchmark, not a test).

    python train/bench_train.py --data DIR [DIR ...] --category car --steps 30 [--preload] [--ranks 2]

Runs `--steps` optimizer steps of the trainer's own loop pieces (sampler,
collate, forward, backward, optimizer) and prints the mean milliseconds of
each phase and the samples/s, as one JSON line. `--ranks N` runs N
processes of one thread each, pinned to cores 0..N−1, with
DistributedDataParallel over gloo, as `torchrun --nproc_per_node N
train/train.py` trains: the samples/s are the ranks' together, and the
phases are rank 0's (the gradient all-reduce falls in `backward_ms`).
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import sys
import time
from pathlib import Path

import torch
import torch.distributed as dist
import torch.multiprocessing as mp

sys.path.insert(0, str(Path(__file__).resolve().parent))
import train  # noqa: E402
from trajtrack_ref.data import TrainSampler, load_dataset, pool_datasets  # noqa: E402
from trajtrack_ref.imm import ImmConfig  # noqa: E402
from trajtrack_ref.stage1 import preset  # noqa: E402


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--data", nargs="+", required=True)
    p.add_argument("--category", default="car")
    p.add_argument("--batch-size", type=int, default=16, help="per rank")
    p.add_argument("--imm-batch", type=int, default=0)
    p.add_argument("--steps", type=int, default=30)
    p.add_argument("--warmup", type=int, default=3)
    p.add_argument("--threads", type=int, default=1, help="torch threads per rank")
    p.add_argument("--ranks", type=int, default=1, help="DDP processes (one core each)")
    p.add_argument("--preload", action="store_true",
                   help="read every cloud before timing: the steady state of a long run, whose clouds are all in memory")
    return p.parse_args(argv)


def run(rank: int, args, port: int, results) -> None:
    """One rank's timed loop; rank 0 puts its result in `results`."""
    distributed = args.ranks > 1
    if distributed:
        os.sched_setaffinity(0, {rank % os.cpu_count()})
        os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
        dist.init_process_group("gloo", rank=rank, world_size=args.ranks)
    torch.set_num_threads(args.threads)
    torch.manual_seed(rank)
    s1cfg = preset(f"lite-{args.category}")
    imm_cfg = ImmConfig(**train.IMM_PRESETS["lite"])
    tracklets, store = pool_datasets([load_dataset(d, args.category, "train") for d in args.data])
    sampler = TrainSampler(tracklets, store, s1cfg.point_cloud_range, seed=rank)
    source = train.OnlineBatches(sampler, s1cfg, args.batch_size, args.ranks, rank)
    if args.preload:
        for cloud in {c for t in tracklets for c in t.clouds}:
            store.cell_cloud(cloud)
    model = train.TrajTrackTrain(s1cfg, imm_cfg)
    optim = torch.optim.AdamW(train.param_groups(model, 1e-5), lr=1e-3)
    net = model
    if distributed:
        net = torch.nn.parallel.DistributedDataParallel(model, find_unused_parameters=args.imm_batch == 0)
    model.train()
    phases = {"data_ms": 0.0, "forward_ms": 0.0, "backward_ms": 0.0, "optimizer_ms": 0.0}
    wall = 0.0
    for step in range(args.warmup + args.steps):
        if distributed:
            dist.barrier()
        t0 = time.perf_counter()
        batch = source.next(torch.device("cpu"))
        t1 = time.perf_counter()
        losses = net(batch, 1.0, args.imm_batch)
        t2 = time.perf_counter()
        optim.zero_grad(set_to_none=True)
        losses["total"].backward()
        t3 = time.perf_counter()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 35.0)
        optim.step()
        t4 = time.perf_counter()
        if step >= args.warmup:
            wall += t4 - t0
            for k, dt in zip(phases, (t1 - t0, t2 - t1, t3 - t2, t4 - t3)):
                phases[k] += 1e3 * dt / args.steps
    if distributed:
        dist.destroy_process_group()
    if rank == 0:
        results.put({"category": args.category, "batch": args.batch_size, "ranks": args.ranks,
                     "imm_batch": args.imm_batch, "threads": args.threads, "steps": args.steps,
                     **{k: round(v, 1) for k, v in phases.items()},
                     "samples_per_s": round(args.ranks * args.batch_size * args.steps / wall, 1)})


def main(argv=None) -> dict:
    args = parse_args(argv)
    ctx = mp.get_context("spawn")
    results = ctx.SimpleQueue()
    if args.ranks == 1:
        run(0, args, 0, results)
    else:
        with socket.socket() as s:  # a free port for the rendezvous
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        mp.start_processes(run, args=(args, port, results), nprocs=args.ranks, start_method="spawn")
    out = results.get()
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
