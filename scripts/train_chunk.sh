# One training chunk on the GPU machine (a device call lasts at most 10 minutes), resuming the
# run carried in .runs/ when there is one. Source it after the devkit prefix:
#   . scripts/train_chunk.sh <task> <minutes> [key=value ...]
# It brings back, under $OUT/run/, the latest checkpoint and params/ (env.yaml, agent.yaml);
# put them into .runs/<task>/<run>/ here and carry .runs in the next call (docs/training.md).
. scripts/device_env.sh
task=$1; minutes=$2; shift 2
root=.runs
resume=""
ls "$root/$task"/*/model_*.pt >/dev/null 2>&1 && resume="resume=true"
timeout $((minutes * 60)) python train.py task="$task" log_root="$root" $resume agent.save_interval=20 "$@" 2>&1 \
  | grep -E "Learning iteration|Steps per second|Mean reward|Mean episode length|_error_window|terrain_levels|resuming|Error|Traceback" \
  | tee "$OUT/train.log" | tail -n 30
run=$(ls -d "$root/$task"/*/ | tail -n 1)
mkdir -p "$OUT/run/params"
cp "$(ls -v "$run"/model_*.pt | tail -n 1)" "$OUT/run/"
cp "$run"/params/*.yaml "$OUT/run/params/"
echo "run $(basename "$run"): $(ls "$OUT/run")"
