#!/usr/bin/env bash
# On the device machine, after the calls that carried .device/part_*: install and run the prepared GPU check.
# Writes its JSON, logs and the short training run under $OUT. Untested on a device yet.
set -euo pipefail
cd "$(dirname "$0")/../.."
STORE=${STORE:-$HOME/astrostab_device}   # kept between calls while the machine is warm
mkdir -p "$STORE" && cp -n .device/part_* "$STORE"/ 2>/dev/null || true
if [ ! -x "$STORE/venv/bin/python" ]; then
    ls "$STORE"/part_* >/dev/null
    cat "$STORE"/part_* | tar x -C "$STORE"
    python3 -m venv --system-site-packages "$STORE/venv"   # the device's CUDA torch stays visible
    "$STORE/venv/bin/pip" install --quiet --no-index --no-deps "$STORE"/wheels/*.whl
    "$STORE/venv/bin/pip" install --quiet --no-index --no-deps --no-build-isolation -e .
fi
PY="$STORE/venv/bin/python"
OUT=${OUT:-/tmp/out}
nvidia-smi --query-gpu=name,memory.total --format=csv | tee "$OUT/gpu.txt"
"$PY" -m astrostab.cli bench --backend warp --device cuda --envs 1024 4096 8192 --physics paper \
    --json "$OUT/warp.json" 2>&1 | tee "$OUT/bench_warp.log"
"$PY" -m astrostab.cli bench --backend rollout --envs 1024 --physics paper --json "$OUT/cpu.json" \
    2>&1 | tee "$OUT/bench_cpu.log"
timeout 240 "$PY" -m astrostab.cli train --preset paper --backend warp --device cuda --iterations 20 \
    --run-dir "$OUT/paper" 2>&1 | tee "$OUT/train_paper.log" || true
"$PY" -c "import torch; print('peak CUDA GiB', torch.cuda.max_memory_allocated() / 2**30)" || true
