"""Latency of one IMM inference call of the PyTorch reference on this CPU:
K = 5 samples, one target, full widths (the released configuration), both
variants, float32, eval mode, torch.no_grad. Side by side with
`cargo bench --bench imm`.

Run: python train/bench_imm.py [threads]
"""

import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from trajtrack_ref.imm import IMM, ImmConfig  # noqa: E402


def main(threads: int) -> None:
    torch.set_num_threads(threads)
    pre = torch.tensor([[[41.23, -18.79], [41.44, -18.66], [41.66, -18.54], [41.87, -18.41]]])
    heading = torch.tensor([0.54])
    for variant in ("trajformer", "mlp"):
        torch.manual_seed(0)
        model = IMM(ImmConfig(variant=variant)).eval()
        with torch.no_grad():
            for _ in range(3):
                model.infer(pre, heading, sample_num=5)
            times = []
            for _ in range(20):
                t0 = time.perf_counter()
                model.infer(pre, heading, sample_num=5)
                times.append(time.perf_counter() - t0)
        times.sort()
        print(f"{variant}: median {times[len(times) // 2] * 1e3:.2f} ms, "
              f"min {times[0] * 1e3:.2f} ms over 20 calls ({threads} threads, torch {torch.__version__})")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 2)
