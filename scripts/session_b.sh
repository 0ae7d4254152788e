#!/usr/bin/env bash
# Device call after the devkit prefix: the env benchmark (flat + rough, 4096 envs, same states),
# then the GPU tests in the background while a training chunk of the rough mix runs until
# <deadline> seconds after the call started. Figures, logs, checkpoint and warp cache under $OUT.
#   bash scripts/session_b.sh <deadline seconds> [bench|nobench] [key=value ... for train.py]
. scripts/device_env.sh
nvidia-smi --query-gpu=name --format=csv,noheader | tee "$OUT/gpu.txt"
deadline=${1:-560}; bench=${2:-bench}; shift $(($# < 2 ? $# : 2))
if [ "$bench" = bench ]; then
  bash scripts/gpu_check.sh env
  echo "bench done at ${SECONDS}s"
fi
# not gpu_check.sh: it re-sources device_env.sh, which rebuilds the package the training imports
timeout 240 python -m pytest -q -x tests/test_gpu.py tests/test_sim.py -k "cuda or graph" > "$OUT/tests.log" 2>&1 &
bash scripts/train_chunk.sh .runs/a pose_tracking "$((deadline - SECONDS - 25))" "$@"
wait
tar -C ~/.cache/warp -cf - . | xz -3 -T8 > "$OUT/warp-cache.tar.xz"
echo "done at ${SECONDS}s"
