#!/usr/bin/env bash
# Device call after the devkit prefix: a benchmark first (bench: the env benchmark, flat + rough,
# 4096 envs, same states; ppoab: the CUDA tests of wbpose.ppo, then bench ppo at 4096 envs flat
# for rsl_rl's PPO, SyncFreePPO eager and SyncFreePPO with its CUDA graph (the default), and the
# chunk trains with cuda_graph=false if those tests failed; ppotests: those tests and that fallback
# alone, under 100 s; nobench: none), then the GPU tests in the background
# while a training chunk of the rough mix runs until <deadline> seconds after the call started.
# Figures, logs, checkpoint and warp cache under $OUT (at most 8 files: out_limit).
#   bash scripts/session_b.sh <deadline seconds> [bench|ppoab|ppotests|nobench] [key=value ... for train.py]
# With B_ARGS="key=value ..." set, a second chunk (.runs/b, those options plus the ppoab fallback)
# trains at the same time on the same GPU: an A/B by iteration, not a throughput figure.
# NO_TESTS=1 skips the GPU tests (the chunk has the GPU to itself: ~1320 iterations per 560 s
# against ~860 beside the tests).
# GPU_TESTS_K=<pytest -k expression> runs only those GPU tests (scripts/device_env.sh).
# NO_CACHE=1 leaves the warp cache out (a later call on the same machine compiled nothing new).
# MID=1: each chunk also brings back its checkpoint nearest the chunk's middle (scripts/train_chunk.sh).
# EVAL_S=<seconds> keeps that much of the call for scripts/evaluate.sh on .runs/a's newest
# checkpoint after the chunk (flat, mass sweep, terrains at 4096 worlds; reports in $OUT/eval).
# FROM_KEPT=1: a machine without .runs/a/pose_tracking starts it from the run kept in git
# (policies/runs/pose_tracking, docs/training.md "Chunked training"), so the chunk resumes it;
# with B_ARGS, .runs/b too: an A/B of B_ARGS from the same checkpoint.
# TASK_A=<task> / TASK_B=<task> (default pose_tracking): the chunks' tasks, e.g. TASK_B=pose_tracking_flat
# with FROM_KEPT=1 fine-tunes the kept run on flat ground beside the rough-mix control.
. scripts/device_env.sh
task_a=${TASK_A:-pose_tracking}; task_b=${TASK_B:-pose_tracking}
for r in a ${B_ARGS:+b}; do
  t=$task_a; [ "$r" = b ] && t=$task_b
  if [ -n "${FROM_KEPT:-}" ] && [ ! -d ".runs/$r/$t" ]; then
    mkdir -p ".runs/$r/$t" && cp -r policies/runs/pose_tracking/* ".runs/$r/$t/" && echo "[$r] $t from the kept run: $(ls ".runs/$r/$t")"
  fi
done
nvidia-smi --query-gpu=name --format=csv,noheader | tee "$OUT/gpu.txt"
deadline=${1:-560}; bench=${2:-bench}; shift $(($# < 2 ? $# : 2))
if [ "$bench" = bench ]; then
  bash scripts/gpu_check.sh env
  echo "bench done at ${SECONDS}s"
fi
if [ "$bench" = ppoab ] || [ "$bench" = ppotests ]; then
  timeout 100 python -m pytest -q tests/test_ppo.py > "$OUT/ppo_tests.log" 2>&1; graph_ok=$?
  tail -n 3 "$OUT/ppo_tests.log"
  [ "$bench" = ppoab ] && for v in algorithm.class_name=PPO algorithm.cuda_graph=false check_for_nan=true; do
    timeout 100 python -m wbpose.bench ppo --task pose_tracking_flat --worlds 4096 --iterations 10 --agent $v 2>&1 \
      | grep -vE "$GPU_LOG_FILTER" | tail -n 1 | tee -a "$OUT/ppo_ab.txt"
  done
  [ "$graph_ok" = 0 ] || { set -- "$@" agent.algorithm.cuda_graph=false; B_ARGS=${B_ARGS:+$B_ARGS agent.algorithm.cuda_graph=false}; }
  echo "ppo A/B done at ${SECONDS}s; the chunk trains with: $*"
fi
# gpu_tests (device_env.sh), not gpu_check.sh: that re-sources device_env.sh, which rebuilds the
# package the training imports
[ -z "${NO_TESTS:-}" ] && gpu_tests "$OUT/tests.log" &
left=$((deadline - SECONDS - 25 - ${EVAL_S:-0}))
# shellcheck disable=SC2086  # B_ARGS is a list of key=value words
[ -n "${B_ARGS:-}" ] && bash scripts/train_chunk.sh .runs/b "$task_b" "$left" $B_ARGS &
bash scripts/train_chunk.sh .runs/a "$task_a" "$left" "$@"
wait
if [ -n "${EVAL_S:-}" ]; then
  ck=$(ls -v ".runs/a/$task_a"/*/model_*.pt | tail -n 1)
  timeout "$EVAL_S" bash scripts/evaluate.sh "$ck" "$OUT/eval" 4096 all | tee "$OUT/eval.txt"
  echo "evaluated $ck at ${SECONDS}s"
fi
[ -z "${NO_CACHE:-}" ] && tar -C ~/.cache/warp -cf - . | xz -3 -T8 > "$OUT/warp-cache.tar.xz"
out_limit
echo "done at ${SECONDS}s: $(cd "$OUT" && find . -type f | tr '\n' ' ')"
