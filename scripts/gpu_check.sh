#!/usr/bin/env bash
# On the GPU machine, after the devkit prefix: GPU-only tests, then the benchmarks, figures into $OUT.
#   . scripts/gpu_check.sh [tests|sim|env|all]
set -o pipefail
. scripts/device_env.sh
F='^Module|Warp 1|CUDA Tool|Devices|cpu"|cuda:0"|Kernel cache|/root/.cache'
what=${1:-all}
L=${OUT:-/tmp}/log
if [ "$what" = tests ] || [ "$what" = all ]; then
  timeout 240 python -m pytest -q tests/test_gpu.py tests/test_sim.py -k "cuda or graph" 2>&1 | grep -vE "$F" | tail -25 | tee -a "$L"
fi
if [ "$what" = sim ] || [ "$what" = all ]; then
  python -m wbpose.bench sim --markdown "${OUT:-/tmp}/bench_sim.md" 2>&1 | grep -vE "$F" | tee -a "$L"
fi
if [ "$what" = env ] || [ "$what" = all ]; then
  timeout 400 python -m wbpose.bench env --worlds 1024 4096 --markdown "${OUT:-/tmp}/bench_env.md" 2>&1 | grep -vE "$F" | tail -12 | tee -a "$L"
fi
tar -C ~/.cache/warp -cf - . | xz -6 -T8 > "${OUT:-/tmp}/warp-cache.tar.xz"
