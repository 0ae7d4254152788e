#!/usr/bin/env bash
# One training chunk of at most <seconds>, resuming the newest run under <runs>/<task>/ when there
# is one (else a new run there); outputs to $OUT/<name of runs>/ (default ./out/<name of runs>/).
#   bash scripts/train_chunk.sh <runs> <task> <seconds> [key=value ... for train.py]
# e.g. bash scripts/train_chunk.sh .runs/a pose_tracking 540 agent.algorithm.entropy_coef=0
# For a host where a command may run only so long: the chunk stops with SIGTERM, train.py saves
# the iteration it reached, and the log (train.log, filtered, and train_full.log), the newest
# checkpoint and the run's params/*.yaml (flat, beside it) land in $OUT/<name>/run/. Put them back
# into <runs>/<task>/<run>/ (the yaml files into params/) before the next chunk, or leave <runs>
# where it is on a host that keeps it. Several chunks may run at once on one GPU with different
# <runs> folders: an A/B by iteration. MID=1 also copies the checkpoint written nearest the
# chunk's middle (falls can rise late in a chunk, so the earlier one may be the better).
# Outside scripts/gpu_chunk.sh, source scripts/device_env.sh first where wbpose is not installed.
set -o pipefail
root=$1; task=$2; seconds=$3; shift 3
name=$(basename "$root")
out="${OUT:-out}/$name"
mkdir -p "$out/run"
resume=""
ls "$root/$task"/*/model_*.pt >/dev/null 2>&1 && resume="resume=true"
iteration() { basename "$1" .pt | sed 's/^model_//'; }
start=-1
[ -n "$resume" ] && start=$(iteration "$(ls -v "$root/$task"/*/model_*.pt | tail -n 1)")
echo "[$name] $task for ${seconds}s ${resume:-new run} $*"
timeout --signal=TERM --kill-after=30 "$seconds" python train.py task="$task" log_root="$root" $resume \
  agent.save_interval=25 "$@" > "$out/train_full.log" 2>&1
grep -E "Learning iteration|Steps per second|Mean reward|Mean kl loss|Mean episode length|error_window|terrain_levels|resuming|^startup:|Error|Traceback" \
  "$out/train_full.log" > "$out/train.log"
run=$(ls -d "$root/$task"/*/ | tail -n 1)
mapfile -t ckpts < <(ls -v "$run"/model_*.pt)
cp "${ckpts[-1]}" "$out/run/"
if [ -n "${MID:-}" ]; then  # the middle one of the checkpoints this chunk wrote (never the last, copied above)
  new=()
  for f in "${ckpts[@]}"; do [ "$(iteration "$f")" -gt "$start" ] && new+=("$f"); done
  [ ${#new[@]} -ge 2 ] && cp "${new[$(( (${#new[@]} - 1) / 2 ))]}" "$out/run/"
fi
cp "$run"/params/*.yaml "$out/run/"  # flat: a copy-back that keeps few files keeps shallow ones first
echo "[$name] run $(basename "$run"): $(ls "$out/run" | tr '\n' ' ')"
tail -n 40 "$out/train.log" | grep -E "Learning iteration|error_window|Mean reward" | tail -n 6 | sed "s/^/[$name] /"
{ grep -m 1 "^startup:" "$out/train.log" || true; } | sed "s/^/[$name] /"  # where the wait before iteration 1 went
