#!/usr/bin/env bash
# One prepared benchmark for a machine with a real GPU (about 5 minutes after
# the build):
#   0. checks that a Vulkan loader and a Vulkan driver (ICD) are installed and
#      says what to install when not;
#   1. builds trajtrack in release (up to BUILD_TIMEOUT seconds, default 1800,
#      enough for a cold build on an 8-core ARM board);
#   2. opens the adapter once and prints it and its driver; a software adapter
#      (lavapipe/llvmpipe) is refused, its numbers are no GPU result
#      (ALLOW_SOFTWARE=1 runs anyway and labels the table so);
#   3. runs `trajtrack bench` for full and lite at batch 1 and 64 (one JSON
#      per run, each under its own time limit), timestamps off, then each
#      once more with --profile (FRAMES/4 frames) for the GPU time per pass,
#      under each kernel variant of $VARIANTS (TRAJTRACK_KERNELS; default
#      tiled,lavapipe: the hardware kernels, then the software-tuned ones;
#      an entry KERNELS-FORMAT also sets TRAJTRACK_IMM_WEIGHTS, e.g.
#      VARIANTS=tiled,tiled-f32,lavapipe times the fused IMM's f16 weights
#      (the default where the GPU has SHADER_F16) against f32 ones);
#   4. runs the PyTorch reference (train/bench_trajtrack.py --device cuda)
#      on the same GPU if torch with CUDA is importable;
#   5. runs a steady-state soak (lite, batch 1, $SOAK frames) and prints its
#      host RSS and GPU memory, first / last / max;
#   6. prints one short table: latency, dispatches per frame (with wgpu's
#      validation dispatches), the host's record and submit time, and the
#      GPU time from the profiled runs (and keeps the JSON in $OUT_DIR).
# wgpu's own settings reach the instance, e.g. WGPU_BACKEND=vulkan or
# WGPU_VALIDATION_INDIRECT_CALL=1 (wgpu's check before each indirect dispatch,
# which trajtrack skips off DX12: see README "Benchmarks").
# Usage: benches/gpu.sh [OUT_DIR]   (env: FRAMES, WARMUP, BATCH, SOAK, PYTHON,
#        BUILD_TIMEOUT, ALLOW_SOFTWARE, VARIANTS)
set -uo pipefail
cd "$(dirname "$0")/.."
OUT_DIR=${1:-${OUT:-target/gpu-bench}}
FRAMES=${FRAMES:-100}
WARMUP=${WARMUP:-10}
BATCH=${BATCH:-1,64}
SOAK=${SOAK:-10000}
PYTHON=${PYTHON:-python3}
BUILD_TIMEOUT=${BUILD_TIMEOUT:-1800}
ALLOW_SOFTWARE=${ALLOW_SOFTWARE:-0}
VARIANTS=${VARIANTS:-tiled,lavapipe}
BIN=${CARGO_TARGET_DIR:-target}/release/trajtrack
mkdir -p "$OUT_DIR"
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader 2>/dev/null | sed 's/^/gpu: /'

vulkan_help() {
  cat <<'TXT'
No hardware Vulkan device is visible to trajtrack. Install:
  - the Vulkan loader: `apt-get install libvulkan1` (Debian/Ubuntu),
    `dnf install vulkan-loader` (Fedora);
  - the GPU's Vulkan driver (ICD). NVIDIA: the driver's Vulkan part, which
    puts nvidia_icd.json under /usr/share/vulkan/icd.d or /etc/vulkan/icd.d
    (Debian/Ubuntu: `apt-get install libnvidia-gl-<driver major>`, e.g.
    libnvidia-gl-550 for driver 550; in a container, start it with
    NVIDIA_DRIVER_CAPABILITIES=all, or at least `graphics`, so that the
    NVIDIA container toolkit mounts the ICD); AMD and Intel: `apt-get
    install mesa-vulkan-drivers`.
  `vulkaninfo --summary` (package vulkan-tools) lists what the loader sees.
TXT
}

echo "== Vulkan"
if ! ldconfig -p 2>/dev/null | grep -q 'libvulkan\.so\.1'; then
  echo "no Vulkan loader (libvulkan.so.1)"; vulkan_help; exit 1
fi
icds=$(ls /usr/share/vulkan/icd.d/*.json /etc/vulkan/icd.d/*.json /usr/local/share/vulkan/icd.d/*.json \
  $(echo "${VK_ICD_FILENAMES:-}:${VK_DRIVER_FILES:-}" | tr ':' ' ') 2>/dev/null | sort -u)
if [ -z "$icds" ]; then
  echo "no Vulkan driver (ICD) file"; vulkan_help; exit 1
fi
echo "$icds" | sed 's/^/icd: /'

echo "== build (release, up to $BUILD_TIMEOUT s)"
if ! timeout "$BUILD_TIMEOUT" cargo build --release --bin trajtrack >"$OUT_DIR/build.log" 2>&1; then
  tail -20 "$OUT_DIR/build.log"; echo "build failed or ran past $BUILD_TIMEOUT s (raise BUILD_TIMEOUT)"; exit 1
fi

echo "== adapter"
if ! timeout 300 "$BIN" bench --config lite --batch 1 --frames 1 --warmup 0 --json \
    >"$OUT_DIR/probe.json" 2>"$OUT_DIR/probe.log"; then
  tail -5 "$OUT_DIR/probe.log"; echo "opening the adapter failed"
  if grep -q "no GPU adapter" "$OUT_DIR/probe.log"; then vulkan_help; fi
  exit 1
fi
# Gpu::describe: NAME (DEVICE TYPE, BACKEND, DRIVER DRIVER-INFO)
adapter=$(sed -n 's/^ *"adapter": *"\(.*\)",*$/\1/p' "$OUT_DIR/probe.json" | head -1)
echo "adapter: $adapter"
echo "driver: $(echo "$adapter" | sed 's/), kernels .*$/)/' | sed -n 's/.*([A-Za-z]*, [A-Za-z0-9]*, \(.*\))$/\1/p')"
label=""
case "$adapter" in
  *"(Cpu,"*|*llvmpipe*|*lavapipe*|*SwiftShader*)
    if [ "$ALLOW_SOFTWARE" != 1 ]; then
      echo "refusing: $adapter is a software adapter; its numbers are no GPU result"
      vulkan_help; exit 3
    fi
    label=" (SOFTWARE ADAPTER: NOT A GPU RESULT)"
    echo "ALLOW_SOFTWARE=1: benchmarking the software adapter anyway" ;;
esac

PROFILE_FRAMES=$(( FRAMES / 4 > 0 ? FRAMES / 4 : 1 ))
echo "== trajtrack bench (kernels $VARIANTS; full, lite; batch $BATCH; $WARMUP + $FRAMES frames, then $PROFILE_FRAMES with --profile)"
rm -f "$OUT_DIR"/trajtrack-*.json "$OUT_DIR"/profile-*.json
for entry in ${VARIANTS//,/ }; do
  kernels=${entry%%-*}
  weights=""; [ "$entry" != "$kernels" ] && weights=${entry#*-}
  for config in full lite; do
    for b in ${BATCH//,/ }; do
      for run in trajtrack profile; do
        if [ "$run" = profile ]; then extra=(--profile); frames=$PROFILE_FRAMES; else extra=(); frames=$FRAMES; fi
        name="$run-$entry-$config-$b"
        TRAJTRACK_KERNELS=$kernels TRAJTRACK_IMM_WEIGHTS=$weights timeout 45 "$BIN" bench --config "$config" --batch "$b" --frames "$frames" \
          --warmup "$WARMUP" "${extra[@]}" --json >"$OUT_DIR/$name.json" 2>"$OUT_DIR/$name.log" \
          || { tail -3 "$OUT_DIR/$name.log"; echo "trajtrack bench $kernels $config batch $b ${extra[*]} failed or timed out"; \
               rm -f "$OUT_DIR/$name.json"; }
      done
    done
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
timeout 60 "$BIN" bench --soak "$SOAK" --batch 1 --warmup "$WARMUP" \
  >"$OUT_DIR/soak.txt" 2>"$OUT_DIR/soak.log" \
  && grep -E "soak:|host RSS|GPU allocated" "$OUT_DIR/soak.txt" \
  || { tail -2 "$OUT_DIR/soak.log"; echo "soak failed or timed out (last sample above)"; }

"$PYTHON" - "$OUT_DIR" "$label" <<'PY' || cat "$OUT_DIR"/trajtrack-*.json
import json, os, re, sys
d, label = sys.argv[1], sys.argv[2]
def load(name):
    p = os.path.join(d, name)
    return json.load(open(p)) if os.path.exists(p) and os.path.getsize(p) else None
def configs(prefix):
    runs = [load(f) for f in sorted(os.listdir(d)) if f.startswith(prefix) and f.endswith(".json")]
    runs = [r for r in runs if r]
    for r in runs:
        m = re.search(r"kernels (\w+)", r["adapter"])
        w = re.search(r"IMM weights (\w+)", r["adapter"])
        for c in r["configs"]:
            c["kernels"] = (m.group(1) if m else "?") + (f"/{w.group(1)}" if w else "")
    return runs, [c for r in runs for c in r["configs"]]
runs, timed = configs("trajtrack-")
if not runs:
    sys.exit("no trajtrack result")
rust = dict(runs[0], configs=timed)
profiled = {(c["kernels"], c["name"], c["batch"]): c for c in configs("profile-")[1]}
torch = load("torch.json")
ref = {(c["name"], c["batch"]): c for c in (torch or {}).get("configs", [])}
print(f"trajtrack on {rust['adapter']}{label}")
if torch:
    print(f"reference: {torch['adapter']}")
print(f"{'kernels':<12} {'model':<5} {'batch':>5} {'median ms':>9} {'p99 ms':>8} {'frames/s':>9} {'target-fr/s':>11} "
      f"{'GFLOP/s':>8} {'GPU MB':>7} {'torch fr/s':>10} {'speed-up':>8}")
for c in rust["configs"]:
    t = ref.get((c["name"], c["batch"]))
    tf = f"{t['fps']:10.1f}" if t else f"{'-':>10}"
    sp = f"{c['fps'] / t['fps']:7.2f}x" if t else f"{'-':>8}"
    print(f"{c['kernels']:<12} {c['name']:<5} {c['batch']:>5} {c['latency_ms']['median']:9.3f} {c['latency_ms']['p99']:8.3f} "
          f"{c['fps']:9.1f} {c['target_fps']:11.1f} {c['gflops']:8.1f} {c['gpu_bytes'] / 1e6:7.1f} {tf} {sp}")
print(f"per frame (wgpu validates indirect dispatches: {rust['indirect_validation']}):")
for c in rust["configs"]:
    n, h = c["dispatches"], c["host_ms"]
    print(f"  {c['kernels']} {c['name']} b{c['batch']}: {n['per_frame']} dispatches ({n['indirect']} indirect) "
          f"+ {n['wgpu_validation']} wgpu validation, {n['pipelines']} pipelines; "
          f"host record {h['record']:.3f} ms, submit {h['submit']:.3f} ms")
for c in rust["configs"]:
    p = profiled.get((c["kernels"], c["name"], c["batch"]))
    if p and p["gpu_ms"] is not None:
        parts = ", ".join(f"{k} {v:.3f}" for k, v in p["passes_ms"].items())
        print(f"  {c['kernels']} {c['name']} b{c['batch']} GPU ms (--profile, {p['frames']} frames): {p['gpu_ms']:.3f} = {parts}; "
              f"frame {p['latency_ms']['median']:.3f} ms with timestamps")
    else:
        print(f"  {c['kernels']} {c['name']} b{c['batch']} GPU ms: no timestamps")
print("targets (issue 8): full b1 >= 1000 frames/s; b64 >= 20000 target-frames/s")
PY
