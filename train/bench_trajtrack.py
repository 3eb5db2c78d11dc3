"""End-to-end timing of the PyTorch reference of TrajTrack (Stage 1 from
trajtrack_ref/stage1.py + IMM from trajtrack_ref/imm.py) in the configurations
of `trajtrack bench`, printing the same JSON schema with --json, so that

    trajtrack bench --json > rust.json; python train/bench_trajtrack.py --json > torch.json

gives the side-by-side ratio on one machine.

Configurations: lite = `lite-car` Stage 1 + IMM d 64 / ff 128 / 4 heads;
full = `nuscenes-car` Stage 1 + the released IMM. Random weights (eval mode,
BN with its default statistics), float32, torch.no_grad.

Inputs: for each target, two crops (previous and current frame) already in
the reference box's frame, from an analytic 32-beam ring LiDAR (the HDL-32E
elevations, 1/3° azimuth steps, as in docs/stage1.md §9) 7-20 m from
a 4.6 × 1.9 × 1.7 m car on a ground plane; the car moves up to 3 m between
the frames. The Rust bench cuts its crops from simulated sweeps instead; both
print their mean crop points. The crop itself is not timed here (the inputs
start in the box frame); everything after it is: voxelisation (on the
device, in torch), Stage 1, the IMM (one sample from the prior mean, the
Rust tracker's default `prior-mean` rule) and the copy of the results to
the host.

GFLOP/s uses the same model MAC counts as `trajtrack bench`: Stage 1 on the
reference car scene (docs/stage1.md §9) plus the IMM's literal schedule
(docs/imm.md §11).

spconv 2.3.8 on the CPU is wrong with more than one torch thread (see
trajtrack_ref/stage1.py), so on the CPU the sparse layers run with one
thread and everything else with --threads.

Run: python train/bench_trajtrack.py [--config lite|full|all] [--batch 1,8,64]
     [--frames N] [--warmup N] [--device cpu|cuda] [--threads N] [--json]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from trajtrack_ref.imm import IMM, ImmConfig  # noqa: E402
from trajtrack_ref.stage1 import FUSER_STRIDES, Stage1, Stage1Config  # noqa: E402

CAR_RANGE = [-4.8, -4.8, -1.5, 4.8, 4.8, 1.5]
CAR_SIZE = (4.6, 1.9, 1.7)  # l (x), w (y), h (z)


def full_stage1() -> Stage1Config:
    return Stage1Config(
        name="nuscenes-car", backbone_channels=[16, 16, 32, 64, 128], bev_channels=128,
        fuser_channels=[256, 256, 256, 512, 512, 512, 1024, 1024, 1024],
        head_widths=[512, 256, 128], wlh_hidden=128)


def lite_imm() -> ImmConfig:
    return ImmConfig(model_dim=64, ff_dim=128, num_heads=4, out_mlp_dims=[128, 64])


def stage_shapes(cfg: Stage1Config):
    shapes = [list(cfg.grid_size)]
    for _ in range(3):
        shapes.append([(n + 2 - 3) // 2 + 1 for n in shapes[-1]])
    return shapes


def stage1_macs(cfg: Stage1Config) -> float:
    """`Stage1Config::macs_reference_scene` of the Rust crate."""
    c0, c1, c2, c3, c4 = cfg.backbone_channels
    sparse = [(5996, 4, c0), (4 * 5996, c1, c1), (4342, c1, c2), (4 * 13584, c2, c2),
              (3612, c2, c3), (4 * 5746, c3, c3), (2452, c3, c4), (4 * 5930, c4, c4)]
    d4, _, w = stage_shapes(cfg)[3]
    per_frame = sum(r * a * b for r, a, b in sparse) + w * w * c4 * d4 * cfg.bev_channels
    fuser, cin, side = 0.0, 2 * cfg.bev_channels, w
    for cout, stride in zip(cfg.fuser_channels, FUSER_STRIDES):
        side = (side - 1) // stride + 1
        fuser += side * side * cin * cout * 9
        cin = cout
    return 2.0 * per_frame + fuser


def imm_macs(c: ImmConfig, samples: int) -> float:
    """`imm_macs` of src/cli/bench.rs: the literal schedule of docs/imm.md §11."""
    d, ff, tp, tf = c.model_dim, c.ff_dim, c.history_len, c.horizon
    le, ld, k = c.encoder_layers, c.decoder_layers, samples
    encoder = tp * 6 * d + tp * 2 * d * d + le * (tp * (4 * d * d + 2 * d * ff) + 2 * tp * tp * d)
    prior = k * d * 2 * c.nz
    head, width = 0, d
    for m in c.out_mlp_dims:
        head += width * m
        width = m
    head += width * 2
    per_token = c.decoder_input_dim * d + 2 * d * d + ld * (6 * d * d + 2 * d * ff) + head
    sum_l = tf * (tf + 1) / 2
    sum_l2 = tf * (tf + 1) * (2 * tf + 1) / 6
    cross_kv = tf * ld * 2 * tp * d * d
    attention = ld * (2 * d * sum_l2 + 2 * tp * d * sum_l)
    return encoder + prior + k * (sum_l * per_token + cross_kv + attention)


def ring_crop(rng: np.random.Generator, center: np.ndarray, sensor: np.ndarray) -> np.ndarray:
    """Points of a ring LiDAR at `sensor` hitting a car centred at `center`
    (yaw 0) or the ground, in the box frame of a reference box at the
    origin, strictly inside the car range; (x, y, z, intensity)."""
    elev = np.radians(np.linspace(-30.67, 10.67, 32))
    azim = np.radians(np.arange(0.0, 360.0, 1.0 / 3.0))
    el, az = np.meshgrid(elev, azim, indexing="ij")
    d = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], -1).reshape(-1, 3)
    ground_z = center[2] - CAR_SIZE[2] / 2
    with np.errstate(divide="ignore", invalid="ignore"):
        t_ground = np.where(d[:, 2] < 0, (ground_z - sensor[2]) / d[:, 2], np.inf)
        half = np.array(CAR_SIZE) / 2
        t1 = (center - half - sensor) / d
        t2 = (center + half - sensor) / d
        t_near = np.nanmax(np.minimum(t1, t2), axis=1)
        t_far = np.nanmin(np.maximum(t1, t2), axis=1)
    t_box = np.where((t_near <= t_far) & (t_far > 0), np.maximum(t_near, 0), np.inf)
    t = np.minimum(t_ground, t_box)
    ok = np.isfinite(t) & (t < 70.0)
    p = sensor + d[ok] * t[ok, None]
    p += rng.normal(0, 0.01, p.shape)
    lo, hi = np.array(CAR_RANGE[:3]), np.array(CAR_RANGE[3:])
    p = p[np.all((p > lo) & (p < hi), axis=1)]
    keep = rng.random(len(p)) > 0.1  # dropout
    p = p[keep]
    inten = rng.uniform(0, 255, (len(p), 1))
    out = np.concatenate([p, inten], 1).astype(np.float32)
    return out if len(out) else np.zeros((1, 4), np.float32)


def make_inputs(targets: int, seed: int):
    """Per target: (prev crop, this crop, history [4, 2] in IMM units, heading)."""
    rng = np.random.default_rng(seed)
    items = []
    for _ in range(targets):
        dist, bearing = rng.uniform(7, 20), rng.uniform(-math.pi, math.pi)
        sensor = np.array([dist * math.cos(bearing), dist * math.sin(bearing), 1.84 - 0.85])
        move = rng.uniform(0, 3)
        prev = ring_crop(rng, np.zeros(3), sensor)
        this = ring_crop(rng, np.array([move, 0.0, 0.0]), sensor)
        origin = rng.uniform(30, 200, 2)
        hist = origin + np.outer(np.arange(4), [move, 0.0])
        items.append((prev, this, hist / 10.0, rng.uniform(-math.pi, math.pi)))
    return items


def voxelize_batch(points: list[torch.Tensor], cfg: Stage1Config, device):
    """Dynamic voxelisation + per-voxel mean of every item, on the device:
    features [M, 4], coords [M, 4] (item, z, y, x)."""
    lo = torch.tensor(cfg.point_cloud_range[:3], device=device)
    vs = torch.tensor(cfg.voxel_size, device=device)
    dz, dy, dx = cfg.grid_size
    counts = torch.tensor([len(p) for p in points], device=device)
    pts = torch.cat(points)
    item = torch.repeat_interleave(torch.arange(len(points), device=device), counts)
    idx = torch.floor((pts[:, :3] - lo) / vs).long()
    ok = (idx >= 0).all(1) & (idx[:, 0] < dx) & (idx[:, 1] < dy) & (idx[:, 2] < dz)
    pts, idx, item = pts[ok], idx[ok], item[ok]
    key = ((item * dz + idx[:, 2]) * dy + idx[:, 1]) * dx + idx[:, 0]
    uniq, inverse = torch.unique(key, return_inverse=True)
    sums = torch.zeros((len(uniq), 4), device=device).index_add_(0, inverse, pts)
    n = torch.zeros(len(uniq), device=device).index_add_(0, inverse, torch.ones(len(pts), device=device))
    x = uniq % dx
    y = (uniq // dx) % dy
    z = (uniq // (dx * dy)) % dz
    b = uniq // (dx * dy * dz)
    return sums / n[:, None], torch.stack([b, z, y, x], 1).int()


class Timer:
    """Wall time per named segment, synchronising the device at each mark."""

    def __init__(self, device):
        self.device = device
        self.t = time.perf_counter()
        self.parts: dict[str, float] = {}

    def mark(self, name: str):
        if self.device.type == "cuda":
            torch.cuda.synchronize()
        now = time.perf_counter()
        self.parts[name] = self.parts.get(name, 0.0) + (now - self.t) * 1e3
        self.t = now


def frame(stage1, imm, cfg, items, device, threads):
    """One end-to-end step of every target; returns per-segment ms."""
    timer = Timer(device)
    pts = []
    for prev, this, _, _ in items:
        pts += [torch.from_numpy(prev).to(device), torch.from_numpy(this).to(device)]
    wlh = torch.tensor([[CAR_SIZE[1], CAR_SIZE[0], CAR_SIZE[2]]] * len(items), device=device)
    hist = torch.tensor(np.stack([h for _, _, h, _ in items]), dtype=torch.float32, device=device)
    heading = torch.tensor([h for _, _, _, h in items], dtype=torch.float32, device=device)
    feats, coords = voxelize_batch(pts, cfg, device)
    timer.mark("voxelize")
    bb = stage1.backbone.backbone
    if device.type == "cpu":
        torch.set_num_threads(1)
    bev = bb.sparse_bev(feats, coords, 2 * len(items))
    if device.type == "cpu":
        torch.set_num_threads(threads)
    timer.mark("sparse")
    bev = bb.conv_out(bev)
    timer.mark("to_bev+conv_out")
    fused = stage1.fuse(bev)
    timer.mark("fuser")
    out = stage1.head(fused, wlh).cpu()
    timer.mark("head")
    traj = imm.infer(hist, heading, sample_num=1, use_mean=True).cpu()
    timer.mark("imm")
    assert torch.isfinite(out).all() and torch.isfinite(traj).all()
    return timer.parts


def rss_bytes() -> int:
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 0


def measure(name, s1cfg, immcfg, batch, frames, warmup, device, threads, seed):
    torch.manual_seed(seed)
    stage1 = Stage1(s1cfg).to(device).eval()
    imm = IMM(immcfg).to(device).eval()
    items = make_inputs(batch, seed)
    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats()
    with torch.no_grad():
        for _ in range(warmup):
            frame(stage1, imm, s1cfg, items, device, threads)
        lat, passes = [], {}
        for _ in range(frames):
            t0 = time.perf_counter()
            parts = frame(stage1, imm, s1cfg, items, device, threads)
            lat.append((time.perf_counter() - t0) * 1e3)
            for k, v in parts.items():
                passes[k] = passes.get(k, 0.0) + v / frames
    total = sum(lat)
    lat.sort()

    def q(p):
        return lat[max(1, min(len(lat), math.ceil(p * len(lat)))) - 1]

    fps = 1e3 * frames / total
    gflop = 2.0 * (stage1_macs(s1cfg) + imm_macs(immcfg, 1)) * batch / 1e9
    return {
        "name": name, "stage1": s1cfg.name,
        "imm": f"trajformer d{immcfg.model_dim} ff{immcfg.ff_dim} h{immcfg.num_heads} "
               f"l{immcfg.encoder_layers}+{immcfg.decoder_layers}",
        "weights": f"random:torch-init:seed{seed}", "batch": batch, "frames": frames,
        "warmup": warmup, "imm_samples": 1,
        "latency_ms": {"median": q(0.5), "p99": q(0.99), "mean": total / frames},
        "fps": fps, "target_fps": fps * batch,
        "passes_ms": passes, "gflop_per_frame": gflop, "gflops": gflop * fps,
        "gpu_bytes": torch.cuda.max_memory_allocated() if device.type == "cuda" else 0,
        "rss_bytes": rss_bytes(),
        "mean_crop_points": float(np.mean([len(it[1]) for it in items])),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", choices=["lite", "full", "all"], default="all")
    ap.add_argument("--batch", default=None,
                    help="default: 1,8,64 on CUDA; on the CPU lite 1,8 and full 1 (as trajtrack bench on lavapipe)")
    ap.add_argument("--frames", type=int, default=None, help="default: 50 on CUDA, 3 on the CPU")
    ap.add_argument("--warmup", type=int, default=None, help="default: 5 on CUDA, 1 on the CPU")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--threads", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    device = torch.device(args.device)
    torch.set_num_threads(args.threads)
    cuda = device.type == "cuda"
    given = [int(b) for b in args.batch.split(",") if b] if args.batch is not None else None
    if given is not None and (not given or min(given) < 1):
        ap.error("--batch needs positive target counts")
    warmup = args.warmup if args.warmup is not None else (5 if cuda else 1)
    configs = []
    if args.config in ("lite", "all"):
        configs.append(("lite", Stage1Config(), lite_imm()))
    if args.config in ("full", "all"):
        configs.append(("full", full_stage1(), ImmConfig()))
    results = []
    for name, s1, im in configs:
        frames = args.frames or (50 if cuda else 3)
        batches = given or ([1, 8, 64] if cuda else ([1] if name == "full" else [1, 8]))
        for b in batches:
            print(f"timing torch {name} batch {b}: {warmup} + {frames} frames", file=sys.stderr)
            results.append(measure(name, s1, im, b, frames, warmup, device, args.threads, args.seed))
    adapter = (torch.cuda.get_device_name(device) if device.type == "cuda"
               else f"{platform.processor() or platform.machine()} CPU, {args.threads} threads")
    report = {
        "adapter": f"torch {torch.__version__} on {adapter}",
        "timestamps": False,
        "scene": "analytic 32-beam ring LiDAR crops of a car 7-20 m away (see the script's docstring)",
        "configs": results,
    }
    if args.json:
        print(json.dumps(report, indent=2))
        return
    print(f"adapter: {report['adapter']}")
    print(f"{'model':<5} {'batch':>5} {'frames':>6} {'median ms':>10} {'p99 ms':>10} {'frames/s':>9} "
          f"{'target-fr/s':>12} {'GFLOP/s':>8} {'RSS MB':>8}")
    for c in results:
        print(f"{c['name']:<5} {c['batch']:>5} {c['frames']:>6} {c['latency_ms']['median']:>10.2f} "
              f"{c['latency_ms']['p99']:>10.2f} {c['fps']:>9.2f} {c['target_fps']:>12.2f} "
              f"{c['gflops']:>8.2f} {c['rss_bytes'] / 1e6:>8.1f}")
    print("time per frame and segment (synchronised wall clock), ms:")
    for c in results:
        parts = ", ".join(f"{k} {v:.2f}" for k, v in c["passes_ms"].items())
        print(f"  {c['name']} batch {c['batch']}: {parts}")


if __name__ == "__main__":
    main()
