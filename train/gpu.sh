#!/usr/bin/env bash
# One prepared training run for a machine with an NVIDIA GPU.
#   1. installs a CUDA build of torch and spconv (from the package registry, or
#      from the wheels in $WHEELS without network), into $SITE;
#   2. builds the trajtrack binary and simulates the training data unless
#      $DATA already holds it (nuScenes preset, three difficulties);
#   3. trains Stage 1 of $CATEGORY for $MINUTES minutes (at most 8), resuming
#      from and writing $CK_DIR/$CATEGORY.pt (model, optimizer, step), starting
#      from the shipped assets/lite-$CATEGORY.safetensors on the first run;
#   4. exports $CK_DIR/lite-$CATEGORY.safetensors (BatchNorm statistics
#      recomputed) and prints the training log's last lines.
# Usage: train/gpu.sh CK_DIR   (env: CATEGORY=car|pedestrian, MINUTES, DEVICE,
#        BATCH, DATA, WHEELS, SITE, PYTHON, TORCH_PKG, SPCONV_PKG)
set -uo pipefail
cd "$(dirname "$0")/.."
CK_DIR=${1:?usage: train/gpu.sh CK_DIR}
CATEGORY=${CATEGORY:-car}
MINUTES=${MINUTES:-7}
DEVICE=${DEVICE:-cuda}
BATCH=${BATCH:-64}
DATA=${DATA:-/tmp/trajtrack-train}
SITE=${SITE:-/tmp/trajtrack-site}
PYTHON=${PYTHON:-python3}
TORCH_PKG=${TORCH_PKG:-torch}
SPCONV_PKG=${SPCONV_PKG:-spconv-cu121==2.3.8}
mkdir -p "$CK_DIR"
if awk "BEGIN { exit !($MINUTES > 8) }"; then echo "MINUTES=$MINUTES: at most 8"; exit 2; fi
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader 2>/dev/null | sed 's/^/gpu: /'

echo "== python packages"
if ! "$PYTHON" -c 'import torch, spconv, numpy, safetensors' 2>/dev/null; then
  if [ -n "${WHEELS:-}" ]; then
    "$PYTHON" -m pip install -q --no-index --no-deps --no-compile --target "$SITE" "$WHEELS"/*.whl || exit 1
  else
    "$PYTHON" -m pip install -q --target "$SITE" "$TORCH_PKG" "$SPCONV_PKG" numpy safetensors || exit 1
  fi
  export PYTHONPATH="$SITE${PYTHONPATH:+:$PYTHONPATH}"
fi
"$PYTHON" -c 'import torch, spconv; print("torch", torch.__version__, "cuda", torch.cuda.is_available(), "spconv", spconv.__version__)' || exit 1

if [ ! -d "$DATA/standard" ]; then
  echo "== simulate training data into $DATA"
  timeout 300 cargo build --release --bin trajtrack >"$CK_DIR/build.log" 2>&1 || { tail -20 "$CK_DIR/build.log"; exit 1; }
  seed=10
  for d in easy standard hard; do
    seed=$((seed + 1))
    ./target/release/trajtrack simulate --preset nuscenes --scenes 17 --val-scenes 1 --frames 40 --seed "$seed" \
      --difficulty "$d" --crop 12 --out "$DATA/$d" >/dev/null 2>&1 || { echo "simulate $d failed"; exit 1; }
  done
fi

echo "== train $CATEGORY for $MINUTES min on $DEVICE (checkpoint $CK_DIR/$CATEGORY.pt)"
init=()
[ -f "$CK_DIR/$CATEGORY.pt" ] || init=(--init "assets/lite-$CATEGORY.safetensors")
PYTHONUNBUFFERED=1 "$PYTHON" train/train.py --data "$DATA/easy" "$DATA/standard" "$DATA/hard" \
  --category "$CATEGORY" --stage1-preset "lite-$CATEGORY" --imm lite --device "$DEVICE" --batch-size "$BATCH" \
  --imm-batch 0 --max-minutes "$MINUTES" --checkpoint "$CK_DIR/$CATEGORY.pt" --checkpoint-minutes 2 --resume \
  "${init[@]}" --log-every 20 --log-file "$CK_DIR/$CATEGORY.jsonl" --export "$CK_DIR/lite-$CATEGORY.safetensors" \
  >"$CK_DIR/train.log" 2>&1
rc=$?
grep -v Warning "$CK_DIR/train.log" | tail -8
echo "exit $rc; checkpoint $CK_DIR/$CATEGORY.pt, weights $CK_DIR/lite-$CATEGORY.safetensors"
exit $rc
