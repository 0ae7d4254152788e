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
# gpu_tests (device_env.sh), not gpu_check.sh: that re-sources device_env.sh, which rebuilds the
# package the training imports
gpu_tests "$OUT/tests.log" &
bash scripts/train_chunk.sh .runs/a pose_tracking "$((deadline - SECONDS - 25))" "$@"
wait
tar -C ~/.cache/warp -cf - . | xz -3 -T8 > "$OUT/warp-cache.tar.xz"
out_limit
echo "done at ${SECONDS}s: $(cd "$OUT" && find . -type f | tr '\n' ' ')"
