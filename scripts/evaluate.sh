#!/usr/bin/env bash
# The evaluation of one checkpoint on a GPU host, every play.py run at once; outputs (one report
# and one log per protocol) to <out dir>:
#   bash scripts/evaluate.sh <checkpoint> <out dir> [<worlds, default 4096>] [flat|sweep|terrains|transitions|all (default), or several joined by commas]
# flat: flat ground, EE payload U[0, 2] kg (one episode per world: 3 commands each); sweep: the same
# with the payload fixed at 2.5 ... 4.5 kg (the paper's Table I); terrains: the rough mix, every
# terrain type at the hardest level (9) and at the middle one (5); transitions: the transition
# benchmark (play.py suite=transitions, 64 episodes per move, flat ground). A checkpoint of the rough task
# is evaluated on its flat cells (terrain=flat); one of the flat task on its plane. The reports are
# what `python -m wbpose.tools.ship eval=<out dir>` reads; scripts/evaluate_cpu.sh is the CPU version.
ck=$1; out=$2; n=${3:-4096}; what=${4:-all}
wants() { [ "$what" = all ] || [[ ",$what," == *",$1,"* ]]; }
mkdir -p "$out"
run=$(dirname "$ck"); task=$(basename "$(dirname "$run")")
flat=""; [ "$task" = pose_tracking ] && flat="terrain=flat level=0"
play() { label=$1; shift; python play.py checkpoint="$ck" num_envs="$n" episodes=1 report="$out/$label.json" "$@" \
  > "$out/$label.log" 2>&1; echo "== $label"; grep -E "^commands|error_window|^[a-z_]+ +[0-9]+ +[0-9.]+ +[0-9.]+$" "$out/$label.log"; }
wants flat && play flat $flat &
if wants sweep; then
  for m in 2.5 3.0 3.5 4.0 4.5; do
    play "mass_$m" $flat "env.events.ee_mass.params.mass_range=[$m,$m]" &
  done
fi
if [ "$task" = pose_tracking ] && wants terrains; then
  play terrains_level9 level=9 &
  play terrains_level5 level=5 &
fi
if wants transitions; then
  { python play.py checkpoint="$ck" suite=transitions suite_moves=64 report="$out/transitions.json" \
      > "$out/transitions.log" 2>&1; echo "== transitions"; grep -A10 "^transition" "$out/transitions.log"; } &
fi
wait
