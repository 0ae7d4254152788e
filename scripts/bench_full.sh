#!/usr/bin/env bash
# Issue 5's whole benchmark on the GPU machine in one call, after the devkit prefix: the GPU tests
# first, then sim, env and ppo at 1024 / 4096 / 8192 worlds, each part with
# its own time limit and Markdown file under $OUT (a part that runs out leaves the others).
#   bash scripts/bench_full.sh
set -o pipefail
. scripts/device_env.sh
O=${OUT:-/tmp}
F=$GPU_LOG_FILTER
nvidia-smi --query-gpu=name --format=csv,noheader | tee "$O/gpu.txt"
GPU_TESTS_TIMEOUT=120 gpu_tests "$O/tests.log"
tail -2 "$O/tests.log"
echo "tests done at ${SECONDS}s"
timeout 60 python -m wbpose.bench sim --markdown "$O/bench_sim.md" 2>&1 | grep -vE "$F" | tee -a "$O/log"
echo "sim done at ${SECONDS}s"
timeout 250 python -m wbpose.bench env --worlds 1024 4096 8192 --markdown "$O/bench_env.md" 2>&1 | grep -vE "$F" | tail -9 | tee -a "$O/log"
echo "env done at ${SECONDS}s"
timeout $((565 - SECONDS)) python -m wbpose.bench ppo --worlds 1024 4096 8192 --iterations 5 --markdown "$O/bench_ppo.md" 2>&1 | grep -vE "$F" | tail -9 | tee -a "$O/log"
echo "ppo done at ${SECONDS}s"
