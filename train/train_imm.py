"""Trains the IMM (TrajFormer CVAE) on its own, on box trajectories, and
writes it into a Stage 1 weight file.

    trajtrack simulate --preset nuscenes --scenes 400 --seed 1001 --trajectories-only --out nus.jsonl
    python train/train_imm.py --trajectories nus.jsonl --category car --alignment 0 \\
        --max-minutes 20 --checkpoint runs/imm-car.pt --into runs/lite-car.safetensors \\
        --export assets/lite-car.safetensors
    python train/train_imm.py --evaluate heldout.jsonl --category car --weights assets/lite-car.safetensors

The IMM sees only past box centres, so it needs no point cloud: the
windows are cut from `--trajectories-only` JSON lines (the simulator's
motion models at the preset's key-frame rate). Each annotated frame t ≥ 1
of a trajectory gives one window (`trajectory_window`, the tracker's
history rule). `--alignment` is `current_future_index`: 3 is the released
alignment (from frame 7 on, the history ends at t − 4), 0 ends the history
at t − 1 so that the first future step is frame t (the online default).

Losses and optimiser are `train.py`'s (mse + one-to-one KL clipped at 2 +
best-of-K; AdamW 1e-3), plus by default the prior-mean loss
(`--mean-weight`, `IMM.prior_mean_loss`): b_global is the prior-mean
decode, which the released losses never train directly; `--at-t-weight`
weighs its step that targets frame t more. `--resume` continues from `--checkpoint`.
`--cvae-weight 0` trains the prior-mean loss alone (a deterministic
regression, several times faster per step), `--warmup-steps` ramps the
learning rate from 0 and `--dropout` sets the training dropout; the shipped
KITTI IMM was trained that way, then resumed with `--cvae-weight 1`
(train/README.md).
`--evaluate` prints, per file, the prior-mean ADE/FDE over the 12 steps,
best-of-K ADE/FDE, constant velocity's, and the error at the step that
targets frame t (what b_global is made of), in metres.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch
from safetensors import safe_open
from safetensors.torch import load_file, save_file

sys.path.insert(0, str(Path(__file__).resolve().parent))
from train import IMM_PRESETS, param_groups  # noqa: E402
from trajtrack_ref.data import Box, trajectory_window  # noqa: E402
from trajtrack_ref.imm import FRAMES, IMM, IMM_SCOPE, METRES_PER_IMM_UNIT, TF_DROPOUT, ImmConfig  # noqa: E402

KEYS = ("history", "future", "future_mask", "heading", "future_index")


def read_trajectories(paths, category: str):
    """Box lists of `category` from `--trajectories-only` JSON lines, split
    where the annotated frames are not consecutive."""
    out = []
    for path in paths:
        with open(path) as f:
            for line in f:
                rec = json.loads(line)
                if rec["category"].lower() != category:
                    continue
                run = []
                for k, (frame, b) in enumerate(zip(rec["frames"], rec["boxes"])):
                    if k and frame != rec["frames"][k - 1] + 1:
                        out.append(run)
                        run = []
                    run.append(Box(np.asarray(b[:3], np.float64), np.asarray(b[3:6], np.float64), float(b[6])))
                out.append(run)
    return [r for r in out if len(r) >= 2]


def windows(trajectories, cfg: ImmConfig, cfi: int) -> dict:
    """Every frame t ≥ 1 of every trajectory, stacked."""
    rows = [trajectory_window(boxes, t, cfg.history_len, cfg.horizon, cfi)
            for boxes in trajectories for t in range(1, len(boxes))]
    return {k: np.stack([np.asarray(r[k]) for r in rows]) for k in KEYS}


#: Default learning rate per network frame. The released recipe's 1e-3
#: trains the released frame. In `heading_residual`, whose targets are small
#: offsets from constant velocity, AdamW at 1e-3 drives every ReLU unit of
#: the decoder's `out_mlp` negative within about 25 steps (batch 64, car
#: windows): the head then passes no gradient, and the IMM stays exactly at
#: constant velocity however long it trains. At 1e-4 a quarter of the units
#: stay live, but the prior mean needs 5,000 steps or more to leave constant
#: velocity. The shipped KITTI IMM used 1e-3 with `--warmup-steps 200`
#: instead (assets/README.md, 2026-12-24).
LEARNING_RATES = {"released": 1e-3, "heading_residual": 1e-4}


class HeadMonitor:
    """The share of live (positive) outputs of the decoder's `out_mlp` in its
    latest forward pass: 0 means the head is dead and the decoder's output a
    constant."""

    def __init__(self, imm: IMM):
        self.live = float("nan")
        if imm.decoder.out_mlp is not None:
            imm.decoder.out_mlp.register_forward_hook(self._record)

    def _record(self, _module, _inputs, output):
        self.live = float((output > 0).float().mean())


def warmed_up_rate(lr: float, step: int, warmup_steps: int) -> float:
    """The learning rate of step `step` (from 0): `lr`, ramped linearly over
    the first `warmup_steps` steps."""
    return lr if warmup_steps <= 0 else lr * min(1.0, (step + 1) / warmup_steps)


def set_dropout(imm: IMM, p: float) -> None:
    """Every dropout of `imm` (transformer blocks, positional encodings) at `p`."""
    for module in imm.modules():
        if isinstance(module, torch.nn.Dropout):
            module.p = p


def imm_config(cfi: int, frame: str = "released", variant: str = "trajformer",
               history_len: int | None = None) -> ImmConfig:
    """The lite IMM with this alignment, frame, network and history length
    (None: the preset's 4 boxes)."""
    preset = dict(IMM_PRESETS["lite"])
    preset["alignment"] = {"current_future_index": cfi}
    preset["frame"] = frame
    preset["variant"] = variant
    if history_len is not None:
        preset["history_len"] = history_len
    return ImmConfig(**preset)


def tensors(w: dict, idx) -> tuple:
    t = lambda k: torch.from_numpy(w[k][idx])
    return t("history"), t("heading").float(), t("future"), t("future_mask")


@torch.no_grad()
def evaluate(imm: IMM, w: dict, batch: int = 2048, seed: int = 0) -> dict:
    """Metres: the ADE/FDE over the masked future steps of the prior mean, the
    best of K samples, their average (`kmean`, the `mean` global rule) and
    constant velocity, and each one's error at the step targeting frame t."""
    imm.eval()
    torch.manual_seed(seed)
    n = len(w["heading"])
    names = ("mean", "best", "kmean", "cv")
    sums = {f"{name}_{k}": 0.0 for name in names for k in ("ade", "fde", "t")}
    counts = {"ade": 0.0, "fde": 0.0, "t": 0.0}  # valid steps, last steps, valid frame-t steps
    for s in range(0, n, batch):
        idx = np.arange(s, min(s + batch, n))
        hist, heading, fut, mask = tensors(w, idx)
        rows = torch.arange(len(idx))
        fi = torch.from_numpy(w["future_index"][idx]).long()
        mean = imm.infer(hist, heading, sample_num=1, use_mean=True)[:, 0]        # [B, T, 2]
        samples = imm.infer(hist, heading, sample_num=imm.cfg.num_samples)      # [B, K, T, 2]
        v = hist[:, -1] - hist[:, -2]
        cv = hist[:, -1:] + v[:, None] * torch.arange(1, fut.shape[1] + 1)[None, :, None]
        last = (mask.cumsum(1) == mask.sum(1, keepdim=True)) & (mask > 0)       # last valid step
        err = lambda p: (p - fut).norm(dim=-1) * METRES_PER_IMM_UNIT            # [B, T]
        e_k = ((samples - fut[:, None]).norm(dim=-1) * METRES_PER_IMM_UNIT)     # [B, K, T]
        ade_k = (e_k * mask[:, None]).sum(-1) / mask.sum(-1, keepdim=True).clamp_min(1)
        e_best = e_k[rows, ade_k.argmin(1)]
        valid_t = mask[rows, fi] > 0
        for name, e in zip(names, (err(mean), e_best, err(samples.mean(1)), err(cv))):
            sums[f"{name}_ade"] += float((e * mask).sum())
            sums[f"{name}_fde"] += float((e * last).sum())
            sums[f"{name}_t"] += float((e[rows, fi] * valid_t).sum())
        counts["ade"] += float(mask.sum())
        counts["fde"] += float(last.sum())
        counts["t"] += float(valid_t.sum())
    out = {"windows": n}
    for name in names:
        out[f"{name}_ade_m"] = round(sums[f"{name}_ade"] / counts["ade"], 4)
        out[f"{name}_fde_m"] = round(sums[f"{name}_fde"] / counts["fde"], 4)
        out[f"{name}_err_at_t_m"] = round(sums[f"{name}_t"] / counts["t"], 4)
    out["mean_ade_vs_cv"] = round(out["mean_ade_m"] / out["cv_ade_m"] - 1, 4)
    return out


def load_imm(path: Path) -> IMM:
    with safe_open(str(path), "pt") as f:
        cfg = json.loads(f.metadata()["config"])["imm"]
    imm = IMM(ImmConfig(**cfg))
    state = {k[len(IMM_SCOPE):]: v for k, v in load_file(str(path)).items() if k.startswith(IMM_SCOPE)}
    imm.load_state_dict(state, strict=True)
    return imm


def write_into(imm: IMM, into: Path, out: Path, record: dict) -> None:
    """`into`'s tensors with the IMM's replaced, its config's `imm` section
    replaced, and `record` added as the metadata `imm_training`."""
    state = {k: v for k, v in load_file(str(into)).items() if not k.startswith(IMM_SCOPE)}
    state.update({k: v.detach().float().contiguous() for k, v in imm.inference_state_dict().items()})
    with safe_open(str(into), "pt") as f:
        meta = dict(f.metadata())
    config = json.loads(meta["config"])
    config["imm"] = imm.cfg.to_json_dict()
    meta["config"] = json.dumps(config)
    meta["imm_training"] = json.dumps(record)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".tmp")
    save_file(state, str(tmp), metadata=meta)
    tmp.replace(out)


def save_checkpoint(path: Path, imm: IMM, optim, state: dict, run_s: float) -> None:
    """Model, optimizer and counters (`elapsed_s` including this run's
    `run_s` so far), written atomically."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    torch.save({"model": imm.state_dict(), "optimizer": optim.state_dict(),
                "state": {**state, "elapsed_s": state["elapsed_s"] + run_s}}, tmp)
    tmp.replace(path)


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--trajectories", nargs="+", type=Path, help="training JSON lines")
    p.add_argument("--evaluate", nargs="+", type=Path, help="held-out JSON lines to evaluate")
    p.add_argument("--category", default="car")
    p.add_argument("--alignment", type=int, default=0, help="current_future_index (0: online t−1, 3: released)")
    p.add_argument("--frame", default="released", choices=FRAMES,
                   help="the network's coordinates for a new IMM (docs/imm.md §2.1)")
    p.add_argument("--variant", default="trajformer", choices=("trajformer", "mlp"),
                   help="the network of a new IMM: the TrajFormer, or the paper's MLP ablation (docs/imm.md §10)")
    p.add_argument("--history-len", type=int, default=None,
                   help="past boxes a new IMM reads (default: the lite preset's 4; the tracker reads the "
                        "length from the file's config)")
    p.add_argument("--weights", type=Path, help="evaluate this file's IMM (else the trained one)")
    p.add_argument("--batch-size", type=int, default=256)
    p.add_argument("--lr", type=float, default=None,
                   help="learning rate (default: the frame's, LEARNING_RATES: the released 1e-3, and 1e-4 "
                        "for heading_residual, where 1e-3 kills every unit of the decoder's out_mlp)")
    p.add_argument("--warmup-steps", type=int, default=0,
                   help="raise the learning rate linearly from 0 over this many steps (0: none)")
    p.add_argument("--dropout", type=float, default=None,
                   help="dropout of the transformer blocks and positional encodings in training "
                        "(default: the released 0.1); inference has none either way")
    p.add_argument("--max-minutes", type=float, default=10.0)
    p.add_argument("--max-steps", type=int, default=None)
    p.add_argument("--checkpoint", type=Path)
    p.add_argument("--checkpoint-minutes", type=float, default=5.0,
                   help="also write --checkpoint this often during the run")
    p.add_argument("--resume", action="store_true")
    p.add_argument("--into", type=Path, help="Stage 1 weight file the IMM is written into")
    p.add_argument("--export", type=Path, help="output file (default: --into)")
    p.add_argument("--mean-weight", type=float, default=1.0,
                   help="weight of the prior-mean loss (0: the released losses only)")
    p.add_argument("--cvae-weight", type=float, default=1.0,
                   help="weight of the released losses (mse + KL + best-of-K; 0: the prior-mean loss "
                        "alone, a deterministic regression that skips them and runs several times faster)")
    p.add_argument("--mean-norm", default="squared", choices=("squared", "euclidean"),
                   help="the prior-mean loss's error: squared, or the Euclidean distance the ADE measures")
    p.add_argument("--distance-delta", type=float, default=0.05,
                   help="δ of the smoothed distance √(d² + δ²) − δ, IMM units (0.05: 0.5 m)")
    p.add_argument("--at-t-weight", type=float, default=0.0,
                   help="extra weight, in the prior-mean loss, of the step that targets frame t "
                        "(what b_global is made of; 0: every step alike)")
    p.add_argument("--history-noise", type=float, default=0.0,
                   help="σ in metres of Gaussian noise added to each history centre in training (the "
                        "tracker's own boxes are not ground truth); the targets stay exact")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--log-every", type=int, default=50)
    p.add_argument("--max-windows", type=int, default=None,
                   help="evaluate this many windows per file (a fixed draw, seed 0)")
    args = p.parse_args(argv)
    if args.cvae_weight <= 0 and args.mean_weight <= 0:
        p.error("--cvae-weight and --mean-weight are both 0: nothing to train")
    if args.dropout is not None and not 0.0 <= args.dropout < 1.0:
        p.error(f"--dropout {args.dropout}: a probability in [0, 1) is needed")
    if args.history_len is not None and args.history_len < 2:
        p.error(f"--history-len {args.history_len}: at least 2 boxes are needed (a velocity)")
    if args.history_len is not None and args.weights:
        p.error("--history-len is for a new IMM; --weights brings its own config")
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    result = {}
    imm = (load_imm(args.weights) if args.weights
           else IMM(imm_config(args.alignment, args.frame, args.variant, args.history_len)))
    if args.trajectories:
        tr = read_trajectories(args.trajectories, args.category)
        w = windows(tr, imm.cfg, imm.cfg.alignment["current_future_index"])
        n = len(w["heading"])
        print(f"{args.category}: {len(tr)} trajectories, {n} windows, alignment "
              f"{imm.cfg.alignment['current_future_index']}", flush=True)
        lr = args.lr if args.lr is not None else LEARNING_RATES[imm.cfg.frame]
        optim = torch.optim.AdamW(param_groups(imm, 1e-5), lr=lr)
        if args.dropout is not None:
            set_dropout(imm, args.dropout)
        head = HeadMonitor(imm)
        state = {"step": 0, "samples": 0, "elapsed_s": 0.0}
        if args.resume and args.checkpoint and args.checkpoint.exists():
            ck = torch.load(args.checkpoint, weights_only=False)
            imm.load_state_dict(ck["model"])
            optim.load_state_dict(ck["optimizer"])
            state = ck["state"]
            print(f"resumed {args.checkpoint} at step {state['step']}", flush=True)
        rng = np.random.default_rng(args.seed + state["step"])
        step_weights = torch.ones(imm.cfg.horizon)
        step_weights[imm.cfg.alignment["current_future_index"]] += args.at_t_weight
        start = time.time()
        saved = start
        sums, count = {}, 0
        imm.train()
        while args.max_steps is None or state["step"] < args.max_steps:
            if time.time() - start > 60 * args.max_minutes:
                break
            idx = rng.integers(n, size=args.batch_size)
            hist, heading, fut, mask = tensors(w, idx)
            if args.history_noise > 0:
                hist = hist + torch.randn(hist.shape) * (args.history_noise / METRES_PER_IMM_UNIT)
            losses, total = {}, torch.zeros(())
            if args.cvae_weight > 0:
                losses = imm.losses(hist, heading, fut, mask, sample_k=imm.cfg.num_samples)
                total = args.cvae_weight * (losses["mse_loss"] + losses["kld_loss"] + losses["sample_loss"])
            if args.mean_weight > 0:
                losses["mean_loss"] = imm.prior_mean_loss(hist, heading, fut, mask, step_weights,
                                                           args.mean_norm, args.distance_delta)
                total = total + args.mean_weight * losses["mean_loss"]
            optim.zero_grad(set_to_none=True)
            total.backward()
            torch.nn.utils.clip_grad_norm_(imm.parameters(), 35.0)
            for group in optim.param_groups:
                group["lr"] = warmed_up_rate(lr, state["step"], args.warmup_steps)
            optim.step()
            state["step"] += 1
            state["samples"] += args.batch_size
            for k, v in losses.items():
                sums[k] = sums.get(k, 0.0) + float(v.detach())
            sums["head_live"] = sums.get("head_live", 0.0) + head.live
            count += 1
            if args.checkpoint and time.time() - saved > 60 * args.checkpoint_minutes:
                save_checkpoint(args.checkpoint, imm, optim, state, time.time() - start)
                saved = time.time()
            if state["step"] % args.log_every == 0:
                el = state["elapsed_s"] + time.time() - start
                print(f"step {state['step']} {el / 60:5.1f} min | "
                      + " ".join(f"{k} {v / count:.4f}" for k, v in sums.items()), flush=True)
                sums, count = {}, 0
        if args.checkpoint:
            save_checkpoint(args.checkpoint, imm, optim, state, time.time() - start)
        state["elapsed_s"] += time.time() - start
        result["training"] = {"category": args.category, "files": [str(x) for x in args.trajectories],
                              "trajectories": len(tr), "windows": n, "batch_size": args.batch_size,
                              "mean_weight": args.mean_weight, "cvae_weight": args.cvae_weight,
                              "mean_norm": args.mean_norm,
                              "distance_delta": args.distance_delta,
                              "history_noise_m": args.history_noise,
                              "at_t_weight": args.at_t_weight, "frame": imm.cfg.frame, "variant": imm.cfg.variant,
                              "history_len": imm.cfg.history_len,
                              "lr": lr, "warmup_steps": args.warmup_steps,
                              "dropout": args.dropout if args.dropout is not None else TF_DROPOUT,
                              "head_live": head.live,
                              **state}
        print(json.dumps(result["training"]), flush=True)
        if args.into:
            out = args.export or args.into
            write_into(imm, args.into, out, result["training"])
            print(f"wrote the IMM into {out}", flush=True)
    if args.into and not args.trajectories:
        # Copy a shipped file's IMM (`--weights`), config and training record
        # into a Stage 1 file, e.g. after Stage 1 trained alone from it.
        if not args.weights:
            raise SystemExit("--into needs --trajectories (train) or --weights (copy)")
        with safe_open(str(args.weights), "pt") as f:
            record = json.loads(f.metadata().get("imm_training", "{}"))
        out = args.export or args.into
        write_into(imm, args.into, out, record)
        print(f"wrote the IMM of {args.weights} into {out}", flush=True)
    for path in args.evaluate or []:
        tr = read_trajectories([path], args.category)
        w = windows(tr, imm.cfg, imm.cfg.alignment["current_future_index"])
        if args.max_windows is not None and args.max_windows < len(w["heading"]):
            keep = np.sort(np.random.default_rng(0).permutation(len(w["heading"]))[:args.max_windows])
            w = {k: v[keep] for k, v in w.items()}
        r = evaluate(imm, w)
        r.update({"file": str(path), "category": args.category,
                  "alignment": imm.cfg.alignment["current_future_index"]})
        print(json.dumps(r), flush=True)
        result.setdefault("evaluation", []).append(r)
    return result


if __name__ == "__main__":
    main()
