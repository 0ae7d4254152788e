#!/usr/bin/env bash
# One command on a remote GPU host: an optional benchmark or GPU-test step, then a training chunk
# (scripts/train_chunk.sh) that resumes the run under $RUNS_A (default .runs/a) and stops
# <deadline> seconds after the command started; outputs to $OUT (default ./out): the chunk's log,
# checkpoint and params, the benchmark tables, the GPU tests' log and the warp cache.
#   bash scripts/gpu_chunk.sh <deadline seconds> [bench|ppoab|ppotests|nobench] [key=value ... for train.py]
# The step before the chunk:
#   bench     the env benchmark at 4096 worlds (scripts/gpu_check.sh env);
#   ppoab     tests/test_ppo.py, then bench ppo at 4096 flat worlds for rsl_rl's PPO, SyncFreePPO
#             without and with its CUDA graph; if the tests fail the chunk trains with
#             agent.algorithm.cuda_graph=false;
#   ppotests  those tests and that fallback alone (under 100 s);
#   nobench   none.
# Then the GPU tests run beside the chunk (scripts/device_env.sh's gpu_tests) unless NO_TESTS=1
# (the chunk then has the GPU to itself: more iterations per second).
# Environment:
#   RUNS_A / RUNS_B   the runs folders of the chunks (default .runs/a, .runs/b); TASK_A / TASK_B
#                     their tasks (default pose_tracking)
#   B_ARGS="k=v ..."  a second chunk under $RUNS_B with those train.py options, on the same GPU at
#                     the same time: an A/B by iteration, not a throughput figure
#   FROM_KEPT=1       a runs folder without its task's run starts from the kept run,
#                     $KEPT_RUNS/* (default policies/runs/pose_tracking), so that the chunk resumes
#                     it; with B_ARGS both arms start from the same checkpoint
#   GPU_TESTS_K=<expr> only those GPU tests (pytest -k)
#   CACHES=<archive>  the caches of an earlier host (python -m wbpose.tools.cache pack=...), unpacked
#                     first (default .devkit/caches.tar.xz where it exists): the kernels need not
#                     compile and the reset states need not settle again
#   NO_CACHE=1        leave the caches out of $OUT (a later command on the same host compiled and
#                     settled nothing new); else both go to $OUT/caches.tar.xz
#   MID=1             each chunk also keeps its checkpoint nearest its middle
#   EVAL_S=<seconds>  keep that much of the deadline for scripts/evaluate.sh on $RUNS_A's newest
#                     checkpoint after the chunk (reports in $OUT/eval), and with B_ARGS on $RUNS_B's
#                     too, at the same time (reports in $OUT/eval_b): paired with
#                     python -m wbpose.tools.compare once fetched
#   EVAL_WHAT=<parts> what evaluate.sh runs (flat, transitions, flat,transitions, ...; default all)
# At the end $OUT is folded to at most $OUT_MAX_FILES files (scripts/device_env.sh's out_limit).
. scripts/device_env.sh
runs_a=${RUNS_A:-.runs/a}; runs_b=${RUNS_B:-.runs/b}
task_a=${TASK_A:-pose_tracking}; task_b=${TASK_B:-pose_tracking}
kept=${KEPT_RUNS:-policies/runs/pose_tracking}
for r in a ${B_ARGS:+b}; do
  t=$task_a; root=$runs_a
  [ "$r" = b ] && { t=$task_b; root=$runs_b; }
  if [ -n "${FROM_KEPT:-}" ] && [ ! -d "$root/$t" ]; then
    mkdir -p "$root/$t" && cp -r "$kept"/* "$root/$t/" && echo "[$r] $t from the kept run: $(ls "$root/$t")"
  fi
done
nvidia-smi --query-gpu=name --format=csv,noheader | tee "$OUT/gpu.txt"
caches=${CACHES:-.devkit/caches.tar.xz}
[ -f "$caches" ] && python -m wbpose.tools.cache unpack="$caches"
deadline=${1:-560}; bench=${2:-bench}; shift $(($# < 2 ? $# : 2))
if [ "$bench" = bench ]; then
  bash scripts/gpu_check.sh env
  echo "bench done at ${SECONDS}s"
fi
if [ "$bench" = ppoab ] || [ "$bench" = ppotests ]; then
  timeout 100 python -m pytest -q tests/test_ppo.py > "$OUT/ppo_tests.log" 2>&1; graph_ok=$?
  tail -n 3 "$OUT/ppo_tests.log"
  [ "$bench" = ppoab ] && for v in agent.algorithm.class_name=PPO agent.algorithm.cuda_graph=false agent.check_for_nan=true; do
    timeout 100 python -m wbpose.bench ppo task=pose_tracking_flat worlds=4096 iterations=10 "$v" 2>&1 \
      | grep -vE "$GPU_LOG_FILTER" | tail -n 1 | tee -a "$OUT/ppo_ab.txt"
  done
  [ "$graph_ok" = 0 ] || { set -- "$@" agent.algorithm.cuda_graph=false; B_ARGS=${B_ARGS:+$B_ARGS agent.algorithm.cuda_graph=false}; }
  echo "ppo A/B done at ${SECONDS}s; the chunk trains with: $*"
fi
# gpu_tests (device_env.sh), not gpu_check.sh: that sources device_env.sh again, which rebuilds the
# package the training imports
[ -z "${NO_TESTS:-}" ] && gpu_tests "$OUT/tests.log" &
left=$((deadline - SECONDS - 25 - ${EVAL_S:-0}))
# both arms' checkpoints record that they shared the card (wbpose.rl.Runner._segment)
[ -n "${B_ARGS:-}" ] && export WBPOSE_CONCURRENT_RUNS=2
# shellcheck disable=SC2086  # B_ARGS is a list of key=value words
[ -n "${B_ARGS:-}" ] && bash scripts/train_chunk.sh "$runs_b" "$task_b" "$left" $B_ARGS &
bash scripts/train_chunk.sh "$runs_a" "$task_a" "$left" "$@"
wait
if [ -n "${EVAL_S:-}" ]; then
  ck=$(ls -v "$runs_a/$task_a"/*/model_*.pt | tail -n 1)
  if [ -n "${B_ARGS:-}" ]; then
    ck_b=$(ls -v "$runs_b/$task_b"/*/model_*.pt | tail -n 1)
    timeout "$EVAL_S" bash scripts/evaluate.sh "$ck_b" "$OUT/eval_b" 4096 "${EVAL_WHAT:-all}" > "$OUT/eval_b.txt" 2>&1 &
  fi
  timeout "$EVAL_S" bash scripts/evaluate.sh "$ck" "$OUT/eval" 4096 "${EVAL_WHAT:-all}" | tee "$OUT/eval.txt"
  wait
  [ -n "${B_ARGS:-}" ] && tail -n 20 "$OUT/eval_b.txt"
  echo "evaluated $ck ${ck_b:-} at ${SECONDS}s"
fi
[ -z "${NO_CACHE:-}" ] && python -m wbpose.tools.cache pack="$OUT/caches.tar.xz"
out_limit
echo "done at ${SECONDS}s: $(cd "$OUT" && find . -type f | tr '\n' ' ')"
