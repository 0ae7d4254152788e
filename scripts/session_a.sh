#!/usr/bin/env bash
# Device call after the devkit prefix: A/B training chunk (two runs at once), then the profile and
# the flat env benchmark at 4096 envs. Figures and checkpoints under $OUT.
. scripts/device_env.sh
nvidia-smi --query-gpu=name --format=csv,noheader | tee "$OUT/gpu.txt"
secs=${1:-400}
# a: the task's defaults (every reward x dt, tracking kernel 0.25 -> 0.05 m with the errors); b: the paper's fixed 0.05 m kernel
bash scripts/train_chunk.sh .runs/a pose_tracking_flat "$secs" &
bash scripts/train_chunk.sh .runs/b pose_tracking_flat "$secs" env.curriculum.tracking_std.params.start=0.05 &
wait
F=$GPU_LOG_FILTER
timeout 80 python -m wbpose.bench profile --task pose_tracking_flat --worlds 4096 --steps 30 2>&1 | grep -vE "$F" | tee "$OUT/profile.txt" | head -40
timeout 75 python -m wbpose.bench env --task pose_tracking_flat --worlds 4096 --markdown "$OUT/bench_env.md" 2>&1 | grep -vE "$F" | tail -6
tar -C ~/.cache/warp -cf - . | xz -6 -T8 > "$OUT/warp-cache.tar.xz"
