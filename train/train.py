"""Trains TrajTrack (Stage 1 + IMM) on a nuScenes-format directory and
exports the weights as one safetensors file per category.

    python train/train.py --data /work/data/sim-train --category car \\
        --stage1-preset lite-car --imm lite --max-minutes 60 \\
        --checkpoint runs/car.pt --export assets/lite-car.safetensors

- The models are the reference definitions of `trajtrack_ref` (one each).
- Loss: RLE (Stage 1) + mse + one-to-one KL (clip 2) + best-of-K (IMM), λ = 1.
- AdamW, lr 1e-3, weight decay 1e-5 (none on biases and norms), global
  gradient-norm clip 35, constant LR (docs/imm.md §8.4).
- `--resume` continues from `--checkpoint` (model, optimizer, step, RNG).
- `torchrun --nproc_per_node N train/train.py ...` trains with
  DistributedDataParallel (each rank samples its own shard of the indices).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist
from safetensors.torch import save_file
from torch import nn

sys.path.insert(0, str(Path(__file__).resolve().parent))
from trajtrack_ref.data import TrainSampler, load_dataset, pool_datasets  # noqa: E402
from trajtrack_ref.imm import IMM, IMM_SCOPE, ImmConfig  # noqa: E402
from trajtrack_ref.losses import RLELoss, total_loss  # noqa: E402
from trajtrack_ref.stage1 import Stage1, preset, voxelize  # noqa: E402

#: The lite IMM: a quarter of the released width (256 → 64), same depth,
#: history, horizon and sample count (see README: cost on lavapipe).
IMM_PRESETS = {
    "lite": dict(variant="trajformer", history_len=4, horizon=12, model_dim=64, ff_dim=128, num_heads=4, nz=32,
                 encoder_layers=2, decoder_layers=2, future_encoder_layers=2, out_mlp_dims=[128, 64],
                 pe_len=200, num_samples=5, seed=0, alignment={"current_future_index": 3}),
    "released": {},
}
LOSS_KEYS = ["regression_loss", "mse_loss", "kld_loss", "sample_loss", "total"]


class TrajTrackTrain(nn.Module):
    """Stage 1, its RLE criterion and the IMM, trained jointly."""

    def __init__(self, stage1_cfg, imm_cfg):
        super().__init__()
        self.stage1 = Stage1(stage1_cfg)
        self.criterion = RLELoss(3)
        self.imm = IMM(imm_cfg)

    def forward(self, batch, imm_weight: float = 1.0, imm_batch: int | None = None):
        """Losses of one batch; the IMM sees the first `imm_batch` items only
        (its targets are GT trajectories, so a subset is an unbiased sample)."""
        _, _, out = self.stage1.forward_voxels(batch["voxel_features"], batch["voxel_coords"],
                                               batch["batch_size"], batch["wlh"])
        losses = {"regression_loss": self.criterion(out[:, :3], out[:, 3:6], batch["box_label"])}
        n = len(batch["heading"]) if imm_batch is None else imm_batch
        if n > 0:
            losses.update(self.imm.losses(batch["history"][:n], batch["heading"][:n], batch["future"][:n],
                                          batch["future_mask"][:n], sample_k=self.imm.cfg.num_samples))
        else:  # Stage 1 alone (the IMM is trained on trajectories by train_imm.py)
            zero = out.new_zeros(())
            losses.update({k: zero for k in ("mse_loss", "kld_loss", "sample_loss")})
        losses["total"] = total_loss(losses, imm_weight)
        return losses


def voxel_batch(pairs, cfg, device) -> dict:
    """Voxelises (prev, this) point pairs as batch items 2i = prev, 2i+1 = this."""
    feats, coords = [], []
    for i, pair in enumerate(pairs):
        for j, pts in enumerate(pair):
            f, c = voxelize(pts, cfg)
            if len(f) == 0:  # every point fell outside the grid: the centre sentinel
                f, c = voxelize(np.zeros((1, 4), np.float32), cfg)
            feats.append(f)
            coords.append(np.concatenate([np.full((len(c), 1), 2 * i + j, np.int32), c], 1))
    return {
        "voxel_features": torch.from_numpy(np.concatenate(feats)).to(device),
        "voxel_coords": torch.from_numpy(np.concatenate(coords)).to(device),
        "batch_size": 2 * len(pairs),
    }


def collate(samples, cfg, device):
    """`voxel_batch` of the samples' point pairs, and the rest stacked."""
    stack = lambda k: torch.from_numpy(np.stack([s[k] for s in samples])).to(device)
    return {
        **voxel_batch([(s["prev_points"], s["this_points"]) for s in samples], cfg, device),
        "wlh": stack("wlh"), "box_label": stack("box_label"), "history": stack("history"),
        "future": stack("future"), "future_mask": stack("future_mask"),
        "heading": torch.tensor([float(s["heading"]) for s in samples], device=device),
    }


class OnlineBatches:
    """Batches cut, augmented and voxelised from the sampler as they are drawn.

    `weights` (one per sampler index, `TrainSampler.draw_weights`) makes the
    draw non-uniform; without it every index of the shard is equally likely,
    the released stream of samples."""

    def __init__(self, sampler: TrainSampler, cfg, batch_size: int, world: int = 1, rank: int = 0,
                 weights: np.ndarray | None = None):
        self.sampler, self.cfg, self.batch_size = sampler, cfg, batch_size
        self.world, self.rank = world, rank
        # Each rank draws from its own shard of the sampler's indices: r, r + world, ...
        self.shard_len = len(sampler) // world
        shard = None if weights is None else weights[rank::world][:self.shard_len]
        self.shard_p = None if shard is None else shard / shard.sum()

    def draw(self) -> np.ndarray:
        """The sampler indices of the next batch."""
        rng, n = self.sampler.rng, self.shard_len
        draw = rng.integers(n, size=self.batch_size) if self.shard_p is None else \
            rng.choice(n, size=self.batch_size, p=self.shard_p)
        return draw * self.world + self.rank

    def next(self, device):
        return collate([self.sampler[int(i)] for i in self.draw()], self.cfg, device)


def param_groups(model, weight_decay):
    """Weight decay on weight matrices only (none on biases and norms)."""
    decay, no_decay = [], []
    for name, p in model.named_parameters():
        if not p.requires_grad:
            continue
        is_norm = ".bn" in name or ".norm" in name or p.ndim == 1
        (no_decay if is_norm or name.endswith("bias") else decay).append(p)
    return [{"params": decay, "weight_decay": weight_decay}, {"params": no_decay, "weight_decay": 0.0}]


def export_state(model: TrajTrackTrain) -> tuple[dict, dict]:
    """Official names: Stage 1 unprefixed (BN statistics included), the IMM
    under `imm.` (future encoder included); the RLE flow is dropped. Returns
    (tensors, metadata)."""
    state = {k: v.detach().cpu().contiguous() for k, v in model.stage1.state_dict().items()}
    for k, v in model.imm.inference_state_dict().items():
        state[k] = v.detach().float().cpu().contiguous()
    config = {"stage1": model.stage1.cfg.to_json_dict(), "imm": model.imm.cfg.to_json_dict()}
    return state, {"config": json.dumps(config)}


def load_weights(model: TrajTrackTrain, path: Path) -> None:
    """Initialises Stage 1 and the IMM from a shipped safetensors file
    (official names, as `export` writes them); the RLE flow keeps its init."""
    from safetensors.torch import load_file

    state = load_file(str(path))
    model.stage1.load_state_dict({k: v for k, v in state.items() if not k.startswith(IMM_SCOPE)}, strict=True)
    model.imm.load_state_dict({k[len(IMM_SCOPE):]: v for k, v in state.items() if k.startswith(IMM_SCOPE)},
                              strict=True)


@torch.no_grad()
def recalibrate_bn(stage1: nn.Module, batches) -> int:
    """Replaces every BatchNorm's running statistics by their plain average
    over `batches` (collated training batches) under the final weights.

    With the released momentum (0.01) and a constant learning rate the
    running statistics trail the weights; the trailing mean shifted the
    exported model's offsets (the z sink: −0.05 m per frame for cars,
    −0.15 m for pedestrians on ground-truth pairs, near zero with batch
    statistics). Returns the number of batches used."""
    norms = [m for m in stage1.modules() if isinstance(m, nn.modules.batchnorm._BatchNorm)]
    saved = [(m.momentum, m.training) for m in norms]
    for m in norms:
        m.reset_running_stats()
        m.momentum = None  # cumulative moving average
    was_training = stage1.training
    stage1.train()
    n = 0
    for batch in batches:
        stage1.forward_voxels(batch["voxel_features"], batch["voxel_coords"], batch["batch_size"], batch["wlh"])
        n += 1
    for m, (momentum, _) in zip(norms, saved):
        m.momentum = momentum
    stage1.train(was_training)
    return n


def export(model: TrajTrackTrain, path: Path, extra_meta: dict | None = None) -> None:
    state, meta = export_state(model)
    if extra_meta:
        meta.update({k: json.dumps(v) for k, v in extra_meta.items()})
    path.parent.mkdir(parents=True, exist_ok=True)
    save_file(state, str(path), metadata=meta)


def save_checkpoint(path: Path, model, optim, state: dict) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save({"model": model.state_dict(), "optimizer": optim.state_dict(), **state}, tmp)
    os.replace(tmp, path)


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--data", required=True, nargs="+",
                   help="nuScenes dataroots or KITTI tracking roots (holding training/); several are pooled")
    p.add_argument("--split", default="train", help="split of trajtrack-sim.json (all scenes without it)")
    p.add_argument("--category", default="car")
    p.add_argument("--stage1-preset", default=None, help="Stage 1 preset (default lite-<category>)")
    p.add_argument("--imm", default="lite", choices=sorted(IMM_PRESETS))
    p.add_argument("--batch-size", type=int, default=16)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--weight-decay", type=float, default=1e-5)
    p.add_argument("--grad-clip", type=float, default=35.0)
    p.add_argument("--imm-batch", type=int, default=None, help="IMM loss on this many items of each batch")
    p.add_argument("--imm-weight", type=float, default=1.0, help="λ of the joint objective")
    p.add_argument("--max-minutes", type=float, default=None, help="wall-clock budget of this run")
    p.add_argument("--max-steps", type=int, default=None)
    p.add_argument("--epochs", type=float, default=40.0, help="passes over the sampler (released: 40)")
    p.add_argument("--checkpoint", type=Path, default=None)
    p.add_argument("--checkpoint-minutes", type=float, default=5.0)
    p.add_argument("--resume", action="store_true")
    p.add_argument("--init", type=Path, default=None,
                   help="start from this shipped safetensors file (when not resuming a checkpoint)")
    p.add_argument("--bn-batches", type=int, default=64,
                   help="batches that recompute the BatchNorm statistics before export (0: keep the running ones)")
    p.add_argument("--export", type=Path, default=None)
    p.add_argument("--device", default="cpu", choices=["cpu", "cuda"])
    p.add_argument("--threads", type=int, default=1, help="torch threads (spconv CPU needs 1)")
    p.add_argument("--reverse", type=float, default=0.0,
                   help="share of Stage 1 pairs run backwards in time (0: the released sampler)")
    p.add_argument("--moving-weight", type=float, default=1.0,
                   help="draw pairs whose GT centre moved > 0.5 m this many times as often (1: the released uniform draw)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--log-every", type=int, default=10)
    p.add_argument("--log-file", type=Path, default=None, help="append JSON lines of the losses here")
    return p.parse_args(argv)


def main(argv=None) -> dict:
    args = parse_args(argv)
    torch.set_num_threads(args.threads)
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    distributed = "WORLD_SIZE" in os.environ
    if distributed:
        dist.init_process_group("nccl" if args.device == "cuda" else "gloo")
    device = torch.device(args.device)
    if args.device == "cuda":
        local = int(os.environ.get("LOCAL_RANK", "0"))
        torch.cuda.set_device(local)
        device = torch.device("cuda", local)
    torch.manual_seed(args.seed + rank)

    s1cfg = preset(args.stage1_preset or f"lite-{args.category}")
    imm_cfg = ImmConfig(**IMM_PRESETS[args.imm])
    tracklets, store = pool_datasets([load_dataset(root, args.category, args.split) for root in args.data])
    sampler = TrainSampler(tracklets, store, s1cfg.point_cloud_range, history_len=imm_cfg.history_len,
                           horizon=imm_cfg.horizon,
                           current_future_index=imm_cfg.alignment["current_future_index"],
                           reverse=args.reverse, seed=args.seed * 1000 + rank)
    if len(sampler) == 0:
        raise SystemExit(f"no {args.category} tracklets in {args.data} split {args.split}")
    model = TrajTrackTrain(s1cfg, imm_cfg).to(device)
    optim = torch.optim.AdamW(param_groups(model, args.weight_decay), lr=args.lr)
    state = {"step": 0, "samples": 0, "elapsed_s": 0.0, "history": []}
    if args.resume and args.checkpoint and args.checkpoint.exists():
        ck = torch.load(args.checkpoint, map_location=device, weights_only=False)
        model.load_state_dict(ck["model"])
        optim.load_state_dict(ck["optimizer"])
        for group in optim.param_groups:  # --lr applies to the resumed run too
            group["lr"] = args.lr
        state = {k: ck[k] for k in state}
        sampler.rng = np.random.default_rng(ck["sampler_seed"] + state["step"])
        torch.set_rng_state(ck["torch_rng"])
        if rank == 0:
            print(f"resumed {args.checkpoint} at step {state['step']}", flush=True)
    elif args.init:
        load_weights(model, args.init)
        if rank == 0:
            print(f"initialised from {args.init}", flush=True)
    net = model
    if distributed:
        net = nn.parallel.DistributedDataParallel(
            model, device_ids=[device.index] if args.device == "cuda" else None,
            # The ablation builds unused stacks; with --imm-batch 0 the IMM gets no gradient.
            find_unused_parameters=imm_cfg.variant == "mlp" or args.imm_batch == 0)
    if rank == 0:
        n = sum(p.numel() for p in model.stage1.parameters())
        print(f"{args.category}: {len(tracklets)} tracklets, {len(sampler)} sampler items, "
              f"Stage 1 {s1cfg.name} {n:,} params, IMM {args.imm} "
              f"{sum(p.numel() for p in model.imm.parameters()):,} params, world {world}", flush=True)

    total_steps = int(args.epochs * len(sampler) / (args.batch_size * world))
    if args.max_steps is not None:
        total_steps = min(total_steps, args.max_steps)
    weights = sampler.draw_weights(args.moving_weight) if args.moving_weight != 1.0 else None
    batches = OnlineBatches(sampler, s1cfg, args.batch_size, world, rank, weights)
    start = time.time()
    last_ck = last_log = start
    sums = {k: 0.0 for k in LOSS_KEYS}
    count = 0
    model.train()
    while state["step"] < total_steps:
        if args.max_minutes is not None and time.time() - start > 60 * args.max_minutes:
            break
        batch = batches.next(device)
        losses = net(batch, args.imm_weight, args.imm_batch)
        optim.zero_grad(set_to_none=True)
        losses["total"].backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), args.grad_clip)
        optim.step()
        state["step"] += 1
        state["samples"] += args.batch_size * world
        for k in LOSS_KEYS:
            sums[k] += losses[k].item()
        count += 1
        if rank == 0 and (state["step"] % args.log_every == 0 or state["step"] == total_steps):
            el = state["elapsed_s"] + time.time() - start
            avg = {k: sums[k] / count for k in LOSS_KEYS}
            state["history"].append({"step": state["step"], "elapsed_s": round(el, 1), **avg})
            rate = count * args.batch_size * world / max(time.time() - last_log, 1e-9)
            last_log = time.time()
            print(f"step {state['step']}/{total_steps} {el / 60:6.1f} min {rate:5.1f} samples/s | "
                  + " ".join(f"{k.replace('_loss', '')} {v:8.4f}" for k, v in avg.items()), flush=True)
            if args.log_file:
                with open(args.log_file, "a") as f:
                    f.write(json.dumps(state["history"][-1]) + "\n")
            sums = {k: 0.0 for k in LOSS_KEYS}
            count = 0
        if rank == 0 and args.checkpoint and time.time() - last_ck > 60 * args.checkpoint_minutes:
            save_checkpoint(args.checkpoint, model, optim, checkpoint_state(state, start, args, sampler))
            last_ck = time.time()
    if rank == 0:
        final = checkpoint_state(state, start, args, sampler)
        if args.checkpoint:
            save_checkpoint(args.checkpoint, model, optim, final)
        if args.export:
            if args.bn_batches > 0:
                gen = (collate([sampler[int(i)] for i in sampler.rng.integers(len(sampler), size=args.batch_size)],
                               s1cfg, device) for _ in range(args.bn_batches))
                n = recalibrate_bn(model.stage1, gen)
                print(f"BatchNorm statistics recomputed over {n} batches", flush=True)
            model.eval()
            export(model, args.export)
            print(f"exported {args.export} ({args.export.stat().st_size / 1e6:.2f} MB)", flush=True)
    if distributed:
        dist.destroy_process_group()
    return state


def checkpoint_state(state, start, args, sampler) -> dict:
    out = dict(state)
    out["elapsed_s"] = state["elapsed_s"] + time.time() - start
    out["sampler_seed"] = args.seed * 1000
    out["torch_rng"] = torch.get_rng_state()
    out["args"] = vars(args)
    return out


if __name__ == "__main__":
    main()
