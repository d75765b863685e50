#!/usr/bin/env bash
# The GPU check, in at most 8 minutes on one GPU:
#   1. the tests that take --device (tests/deep/agents/test_device.py) on the device;
#   2. TD3 and TC-M2TD3 training on Hopper-v5, the device against the CPU in the same process
#      (benchmarks/bench_td3.py --devices cpu DEVICE), one torch thread;
#   3. the batched jax solve at 100,000 models against the loop over solve on 1,000 of them
#      (benchmarks/bench_batched.py --loop-models), on whatever backend jax finds.
# Every step writes its JSON record (commit, machine, threads, raw rounds) into OUT, and the pytest log beside.
#
#   benchmarks/device_check.sh OUT                 # on a GPU machine (DEVICE cuda)
#   benchmarks/device_check.sh OUT cpu --smoke     # the CPU smoke run the tests make of it (seconds)
#
# PYTHON names the interpreter (default: .venv/bin/python if there is one, else python3).
set -euo pipefail
cd "$(dirname "$0")/.."

usage="usage: benchmarks/device_check.sh OUT [DEVICE (cuda)] [--smoke]"
OUT=${1:?$usage}
DEVICE=${2:-cuda}
SIZE=${3:-full}
case "$DEVICE" in cpu | cuda | cuda:[0-9]*) ;; *) echo "device_check: DEVICE must be cpu or cuda[:N], got '$DEVICE'" >&2; exit 2 ;; esac
case "$SIZE" in full | --smoke) ;; *) echo "device_check: the third argument must be --smoke, got '$SIZE'" >&2; exit 2 ;; esac
if [ -z "${PYTHON:-}" ]; then
    if [ -x .venv/bin/python ]; then PYTHON=.venv/bin/python; else PYTHON=python3; fi
fi
mkdir -p "$OUT"
OUT=$(cd "$OUT" && pwd)
export TCMDP_BENCH_RECORDS="$OUT" PYTHONUNBUFFERED=1

if [ "$SIZE" = full ]; then
    # Hopper-v5's random phase, then 10 rounds of 200 learning steps per method and device.
    td3=(--env Hopper-v5 --learning-starts 1000 --chunk 200 --repeats 10)
    batched=(--models 100000 --states 20 --actions 3 --psi 9 --rounds 2 --loop-models 1000)
else
    td3=(--env Pendulum-v1 --learning-starts 50 --chunk 20 --repeats 2)
    batched=(--models 40 --states 4 --rounds 1 --loop-models 8)
fi
devices=(cpu)
[ "$DEVICE" = cpu ] || devices+=("$DEVICE")

echo "== device_check: tests on $DEVICE"
"$PYTHON" -m pytest -q -p no:cacheprovider tests/deep/agents/test_device.py --device "$DEVICE" \
    --junitxml "$OUT/device_tests.xml" 2>&1 | tee "$OUT/device_tests.log"
echo "== device_check: training speed, ${devices[*]}"
(cd benchmarks && "$PYTHON" bench_td3.py --devices "${devices[@]}" --methods TD3 TC-M2TD3 "${td3[@]}" \
    --record-dir "$OUT")
echo "== device_check: batched solve"
"$PYTHON" benchmarks/bench_batched.py "${batched[@]}" || [ $? -eq 1 ]  # 1: below its target, still recorded
echo "== device_check: records in $OUT"
ls "$OUT"
