#!/usr/bin/env bash
# Here (package registries reachable): the wheels the device machine lacks, in parts that one device call can
# carry (64 MiB each at most). Torch is not among them: the device has its CUDA build. Untested on a device yet.
#   bash benchmarks/device/pack.sh [PYVER]      # PYVER: the device's CPython, default 311
set -euo pipefail
PYVER=${1:-311}
ROOT=$(cd "$(dirname "$0")/../.." && pwd)
OUT="$ROOT/.device"
rm -rf "$OUT" && mkdir -p "$OUT/wheels"
# the resolved closure of astrostab[warp] as installed in .venv, without torch and its CUDA/triton wheels and
# without the dev tools (make test's .venv holds them)
PIP=${PIP:-$( [ -x "$ROOT/.venv/bin/pip" ] && echo "$ROOT/.venv/bin/pip" || echo "python3 -m pip")}
$PIP freeze --exclude-editable | grep -viE '^(torch|triton|nvidia-|pytest|hypothesis|ruff|pyinstrument|pip|setuptools)' \
    | grep -vE '^(iniconfig|pluggy|sortedcontainers|attrs|imageio-ffmpeg|onnx|onnxruntime|onnxscript|onnx-ir)==' \
    > "$OUT/requirements.txt"  # no videos or ONNX export on the device: 4 parts instead of 6
$PIP download --quiet --no-deps --dest "$OUT/wheels" --only-binary=:all: --python-version "$PYVER" \
    --platform manylinux_2_28_x86_64 --platform manylinux2014_x86_64 --platform any -r "$OUT/requirements.txt"
cd "$OUT"
tar cf all.tar wheels && rm -rf wheels
split -b 60m -d -a 1 all.tar part_ && rm all.tar
ls -l "$OUT"
echo "carry .device/part_N in device call N (one part per call, while the machine stays warm), then run.sh"
