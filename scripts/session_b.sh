#!/usr/bin/env bash
# Device call after the devkit prefix: the env benchmark (flat + rough, 4096 envs, same states),
# then the GPU tests in the background while a training chunk of the rough mix runs until
# <deadline> seconds after the call started. Figures, logs, checkpoint and warp cache under $OUT.
#   bash scripts/session_b.sh <deadline seconds> [bench|nobench] [key=value ... for train.py]
. scripts/device_env.sh
nvidia-smi --query-gpu=name --format=csv,noheader | tee "$OUT/gpu.txt"
deadline=${1:-560}; bench=${2:-bench}; shift 2
F='^Module|Warp 1|CUDA Tool|Devices|cpu"|cuda:0"|Kernel cache|/root/.cache|USDT|_warn_once'
if [ "$bench" = bench ]; then
  timeout 240 python -m wbpose.bench env --worlds 4096 --markdown "$OUT/bench_env.md" 2>&1 | grep -vE "$F" | tail -6
  echo "bench done at ${SECONDS}s"
  (timeout 240 python -m pytest -q -x tests/test_gpu.py tests/test_sim.py -k "cuda or graph" 2>&1 | grep -vE "$F" | tail -25 > "$OUT/tests.log") &
fi
left=$((deadline - SECONDS - 25))
bash scripts/train_chunk.sh .runs/a pose_tracking "$left" "$@"
wait
tar -C ~/.cache/warp -cf - . | xz -3 -T8 > "$OUT/warp-cache.tar.xz"
echo "done at ${SECONDS}s"
