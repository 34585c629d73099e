#!/usr/bin/env bash
# One prepared check of clrender on a machine with a GPU, run in one go (device time is scarce).
#
#   bash benchmarks/gpu_check.sh --prepare   here: wheels of clrender and what it needs -> wheels/
#   bash benchmarks/gpu_check.sh             there: install from wheels/ (no network), then
#       1. list the OpenCL platforms (/etc/OpenCL/vendors and what pyopencl sees),
#       2. run the kernel-level tests on the GPU device,
#       3. render every method on the GPU and on PoCL and compare (benchmarks/gpu_check.py),
#       4. print samples/s of the path tracer on the speed suite's scenes.
#
# GPU_DEVICE picks the device (default "gpu"; "cpu" runs the whole script on PoCL, which is how
# it is tested without a GPU). Output: one log per step under ${OUT:-gpu_check_out}/.
# With the device tool: carry wheels/ (about 30 MB) and run `bash benchmarks/gpu_check.sh`.
set -uo pipefail
cd "$(dirname "$0")/.."
WHEELS=${WHEELS:-wheels}

# What the GPU machine installs: clrender itself without its dependencies (PoCL's 57 MB wheel is
# not needed there: PoCL's images are rendered here, by --prepare) and these, from wheels/.
DEPS=("pyopencl>=2024.1" "numpy>=1.26" "Pillow>=10" "OpenEXR>=3.2" "tqdm>=4.66" "pytest>=8" "hypothesis>=6.100")

if [ "${1:-}" = "--prepare" ]; then
    rm -rf "$WHEELS" && mkdir -p "$WHEELS"
    pip wheel -q --no-deps -w "$WHEELS" . || exit 1
    pip download -q -d "$WHEELS" "${DEPS[@]}" || exit 1
    python benchmarks/gpu_check.py --device cpu --save-refs "$WHEELS/refs" || exit 1
    du -sh "$WHEELS"
    exit 0
fi

OUT=${OUT:-gpu_check_out}
DEVICE=${GPU_DEVICE:-gpu}
mkdir -p "$OUT"
status=0
step() { echo "== $1"; }

step "OpenCL platforms"
ls -l /etc/OpenCL/vendors 2>&1 | tee "$OUT/vendors.txt"
cat /etc/OpenCL/vendors/*.icd 2>/dev/null | tee -a "$OUT/vendors.txt"
command -v nvidia-smi >/dev/null && nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv | tee "$OUT/gpu.txt"

step "install from $WHEELS"
VENV=${VENV:-/tmp/clrender-gpu-venv}
if [ ! -x "$VENV/bin/python" ]; then
    python3 -m venv "$VENV" || exit 1
    { "$VENV/bin/pip" install --no-index --find-links "$WHEELS" "${DEPS[@]}" \
        && "$VENV/bin/pip" install --no-index --no-deps "$WHEELS"/clrender-*.whl; } >"$OUT/install.log" 2>&1 \
        || { echo "install failed (see $OUT/install.log)"; tail -5 "$OUT/install.log"; exit 1; }
    if [ "$DEVICE" = cpu ]; then  # the self-test without a GPU: PoCL plays the GPU (needs the index)
        "$VENV/bin/pip" install -q "pocl-binary-distribution>=3.0" >>"$OUT/install.log" 2>&1 || exit 1
    fi
fi
PY="$VENV/bin/python"
CLRENDER_DEVICE=$DEVICE "$PY" -m clrender.cli devices | tee "$OUT/devices.txt"

step "kernel-level tests on '$DEVICE'"
CLRENDER_DEVICE=$DEVICE timeout 900 "$PY" -m pytest -q -x -p no:cacheprovider tests/test_kernel_*.py \
    >"$OUT/kernel_tests.log" 2>&1
rc=$?
tail -3 "$OUT/kernel_tests.log"
[ $rc -eq 0 ] || status=1

step "every method on '$DEVICE' against PoCL's images, and path tracing samples/s"
timeout 900 "$PY" benchmarks/gpu_check.py --device "$DEVICE" --refs "$WHEELS/refs" --out "$OUT" 2>&1 | tee "$OUT/compare.txt"
[ "${PIPESTATUS[0]}" -eq 0 ] || status=1

echo "== done: status $status, logs in $OUT/"
exit $status
