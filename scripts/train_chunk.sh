#!/usr/bin/env bash
# One training chunk on the GPU machine (a device call lasts at most 10 minutes), resuming the
# run found under <runs>/<task>/ when there is one. After the devkit prefix and
# `. scripts/device_env.sh`:
#   bash scripts/train_chunk.sh <runs> <task> <seconds> [key=value ...]
# e.g. bash scripts/train_chunk.sh .runs/a pose_tracking_flat 480 agent.algorithm.entropy_coef=0.005
# Several chunks may run at once (one GPU, separate <runs> folders). Brings back, under
# $OUT/<name of runs>/run/, the log, the latest checkpoint and the params (env.yaml, agent.yaml,
# flat); put them into <runs>/<task>/<run>/ (yaml files in params/) here and carry <runs> in the
# next call (docs/training.md).
# MID=1 also brings back the checkpoint written nearest the chunk's middle (a stage's falls can
# rise late, so the judge may want the earlier one): 2 checkpoints per chunk instead of 1.
set -o pipefail
root=$1; task=$2; seconds=$3; shift 3
name=$(basename "$root")
out="${OUT:-/tmp}/$name"
mkdir -p "$out/run"
resume=""
ls "$root/$task"/*/model_*.pt >/dev/null 2>&1 && resume="resume=true"
iteration() { basename "$1" .pt | sed 's/^model_//'; }
start=-1
[ -n "$resume" ] && start=$(iteration "$(ls -v "$root/$task"/*/model_*.pt | tail -n 1)")
echo "[$name] $task for ${seconds}s ${resume:-new run} $*"
timeout --signal=TERM --kill-after=30 "$seconds" python train.py task="$task" log_root="$root" $resume \
  agent.save_interval=25 "$@" > "$out/train_full.log" 2>&1
grep -E "Learning iteration|Steps per second|Mean reward|Mean kl loss|Mean episode length|error_window|terrain_levels|resuming|Error|Traceback" \
  "$out/train_full.log" > "$out/train.log"
run=$(ls -d "$root/$task"/*/ | tail -n 1)
mapfile -t ckpts < <(ls -v "$run"/model_*.pt)
cp "${ckpts[-1]}" "$out/run/"
if [ -n "${MID:-}" ]; then  # the middle one of the checkpoints this chunk wrote (never the last, copied above)
  new=()
  for f in "${ckpts[@]}"; do [ "$(iteration "$f")" -gt "$start" ] && new+=("$f"); done
  [ ${#new[@]} -ge 2 ] && cp "${new[$(( (${#new[@]} - 1) / 2 ))]}" "$out/run/"
fi
cp "$run"/params/*.yaml "$out/run/"  # flat: the device brings back no sub-folder this deep
echo "[$name] run $(basename "$run"): $(ls "$out/run" | tr '\n' ' ')"
tail -n 40 "$out/train.log" | grep -E "Learning iteration|error_window|Mean reward" | tail -n 6 | sed "s/^/[$name] /"
