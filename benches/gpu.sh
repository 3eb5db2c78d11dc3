#!/usr/bin/env bash
# One prepared benchmark for a machine with a real GPU (about 5 minutes):
#   1. builds trajtrack in release;
#   2. runs `trajtrack bench` for full and lite at batch 1 and 64 (one JSON
#      per run, each under its own time limit);
#   3. runs the PyTorch reference (train/bench_trajtrack.py --device cuda)
#      on the same GPU if torch with CUDA is importable;
#   4. runs a steady-state soak (lite, batch 1, $SOAK frames) and prints its
#      host RSS and GPU memory, first / last / max;
#   5. prints one short table (and keeps the JSON in $OUT_DIR).
# Usage: benches/gpu.sh [OUT_DIR]   (env: FRAMES, WARMUP, BATCH, SOAK, PYTHON)
set -uo pipefail
cd "$(dirname "$0")/.."
OUT_DIR=${1:-${OUT:-target/gpu-bench}}
FRAMES=${FRAMES:-100}
WARMUP=${WARMUP:-10}
BATCH=${BATCH:-1,64}
SOAK=${SOAK:-10000}
PYTHON=${PYTHON:-python3}
mkdir -p "$OUT_DIR"
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader 2>/dev/null | sed 's/^/gpu: /'

echo "== build (release)"
if ! timeout 240 cargo build --release --bin trajtrack >"$OUT_DIR/build.log" 2>&1; then
  tail -20 "$OUT_DIR/build.log"; echo "build failed"; exit 1
fi

echo "== trajtrack bench (full, lite; batch $BATCH; $WARMUP + $FRAMES frames; one run each)"
rm -f "$OUT_DIR"/trajtrack-*.json
for config in full lite; do
  for b in ${BATCH//,/ }; do
    timeout 45 ./target/release/trajtrack bench --config "$config" --batch "$b" --frames "$FRAMES" \
      --warmup "$WARMUP" --json >"$OUT_DIR/trajtrack-$config-$b.json" 2>"$OUT_DIR/trajtrack-$config-$b.log" \
      || { tail -3 "$OUT_DIR/trajtrack-$config-$b.log"; echo "trajtrack bench $config batch $b failed or timed out"; \
           rm -f "$OUT_DIR/trajtrack-$config-$b.json"; }
  done
done

if "$PYTHON" -c 'import torch, spconv, sys; sys.exit(0 if torch.cuda.is_available() else 1)' 2>/dev/null; then
  echo "== PyTorch reference (cuda)"
  timeout 120 "$PYTHON" train/bench_trajtrack.py --device cuda --config all --batch "$BATCH" \
    --frames 50 --warmup 5 --json >"$OUT_DIR/torch.json" 2>"$OUT_DIR/torch.log" \
    || { tail -5 "$OUT_DIR/torch.log"; echo "PyTorch reference failed"; rm -f "$OUT_DIR/torch.json"; }
else
  echo "== PyTorch reference skipped (no torch+spconv with CUDA for $PYTHON)"
fi

echo "== soak (lite, batch 1, $SOAK frames)"
timeout 60 ./target/release/trajtrack bench --soak "$SOAK" --batch 1 --warmup "$WARMUP" \
  >"$OUT_DIR/soak.txt" 2>"$OUT_DIR/soak.log" \
  && grep -E "soak:|host RSS|GPU allocated" "$OUT_DIR/soak.txt" \
  || { tail -2 "$OUT_DIR/soak.log"; echo "soak failed or timed out (last sample above)"; }

"$PYTHON" - "$OUT_DIR" <<'PY' || cat "$OUT_DIR"/trajtrack-*.json
import json, sys, os
d = sys.argv[1]
def load(name):
    p = os.path.join(d, name)
    return json.load(open(p)) if os.path.exists(p) and os.path.getsize(p) else None
runs = [load(f) for f in sorted(os.listdir(d)) if f.startswith("trajtrack-") and f.endswith(".json")]
runs = [r for r in runs if r]
if not runs:
    sys.exit("no trajtrack result")
rust = dict(runs[0], configs=[c for r in runs for c in r["configs"]])
torch = load("torch.json")
ref = {(c["name"], c["batch"]): c for c in (torch or {}).get("configs", [])}
print(f"trajtrack on {rust['adapter']}")
if torch:
    print(f"reference: {torch['adapter']}")
print(f"{'model':<5} {'batch':>5} {'median ms':>9} {'p99 ms':>8} {'frames/s':>9} {'target-fr/s':>11} "
      f"{'GFLOP/s':>8} {'GPU MB':>7} {'torch fr/s':>10} {'speed-up':>8}")
for c in rust["configs"]:
    t = ref.get((c["name"], c["batch"]))
    tf = f"{t['fps']:10.1f}" if t else f"{'-':>10}"
    sp = f"{c['fps'] / t['fps']:7.2f}x" if t else f"{'-':>8}"
    print(f"{c['name']:<5} {c['batch']:>5} {c['latency_ms']['median']:9.3f} {c['latency_ms']['p99']:8.3f} "
          f"{c['fps']:9.1f} {c['target_fps']:11.1f} {c['gflops']:8.1f} {c['gpu_bytes'] / 1e6:7.1f} {tf} {sp}")
for c in rust["configs"]:
    parts = ", ".join(f"{k} {v:.3f}" for k, v in c["passes_ms"].items()) or "no timestamps"
    print(f"  {c['name']} b{c['batch']} GPU ms: {parts}")
print("targets (issue 8): full b1 >= 1000 frames/s; b64 >= 20000 target-frames/s")
PY
