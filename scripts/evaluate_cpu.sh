#!/usr/bin/env bash
# The evaluation of one checkpoint on the CPU (docs/results.md), one play.py run after another
# (on a few cores parallel runs only slow each other down); outputs to <out dir>.
# scripts/evaluate.sh is the GPU version.
#   bash scripts/evaluate_cpu.sh <checkpoint> <out dir> [part ...]
# parts, in the order given (default: flat seeds deploy):
#   flat      the checkpoint, flat ground, EE mass U[0, 2] kg, 64 worlds x 6 episodes (~5 min)
#   seeds     the exported file on the same protocol with seed=1..4, then the four pooled
#             command by command (~20 min; exports first when <run>/exported/policy.pt is missing
#             or older than the checkpoint)
#   sweep     the checkpoint with the EE mass fixed at 2.5 ... 4.5 kg, 64 worlds x 3 episodes
#   terrains  the rough mix with every cell at level 5 and at level 9, 120 worlds x 2 episodes
#   deploy    the exported file on C MuJoCo, 900 targets, seed 0 (deploy.py)
# Reports are <out>/<part>.json as `python -m wbpose.tools.ship eval=<out>` reads them (flat.json,
# mass_<kg>.json, terrains_level<k>.json, deploy.json), seed_<n>.json and seeds_pooled.json (the
# four seeds' commands together); one summary line per
# run goes to <out>/summary.txt.
# PLAY_ARGS="key=value ..." go to every play.py run and to the export (e.g. the command
# integrator: PLAY_ARGS="env.commands.ee_pose.params.integral_gain=1.0"; the exported file's
# policy.json then carries it, so the seeds and deploy runs have it too).
set -euo pipefail
ck=$1; out=$2; shift 2
parts=("$@"); [ ${#parts[@]} -gt 0 ] || parts=(flat seeds deploy)
[ -f "$ck" ] || { echo "checkpoint not found: $ck" >&2; exit 2; }
for part in "${parts[@]}"; do
  case $part in flat|seeds|sweep|terrains|deploy) ;;
    *) echo "unknown part '$part' (flat, seeds, sweep, terrains, deploy)" >&2; exit 2 ;; esac
done
mkdir -p "$out"
run=$(dirname "$ck")
policy="$run/exported/policy.pt"
flat=(terrain=flat level=0 device=cpu)

summary() {  # <label> <report.json>
  python - "$1" "$2" <<'EOF' | tee -a "$out/summary.txt"
import json, sys
label, path = sys.argv[1:]
r = json.load(open(path))
key = "targets" if "targets" in r else "commands"
fallen = r["failures"] if "failures" in r else r["fallen_targets"]
p, o = r["position_error_window_cm"], r["orientation_error_window_deg"]
print(f"{label:<14} {key} {r[key]:>5}  fallen {fallen}  position {p['mean']:.2f} / {p['median']:.2f} / {p['p90']:.2f} cm"
      f"  orientation {o['mean']:.2f} / {o['median']:.2f} / {o['p90']:.2f} deg (mean / median / p90)")
EOF
}

play() {  # <label> key=value ...
  local label=$1; shift
  # backend=warp: mujoco_warp's physics whatever the run trained on (a checkpoint's run may
  # record env.sim.backend=mujoco), so that figures compare across runs
  # shellcheck disable=SC2086  # PLAY_ARGS is a list of key=value words
  python play.py "$@" ${PLAY_ARGS:-} backend=warp report="$out/$label.json" > "$out/$label.log" 2>&1 \
    || { echo "play.py failed for $label: see $out/$label.log" >&2; exit 1; }
  summary "$label" "$out/$label.json"
}

export_policy() {
  if [ ! -f "$policy" ] || [ "$policy" -ot "$ck" ]; then
    # shellcheck disable=SC2086
    python play.py checkpoint="$ck" num_envs=8 episodes=1 "${flat[@]}" ${PLAY_ARGS:-} export=true > "$out/export.log" 2>&1 \
      || { echo "export failed: see $out/export.log" >&2; exit 1; }
  fi
}

for part in "${parts[@]}"; do
  case $part in
    flat) play flat checkpoint="$ck" num_envs=64 episodes=6 "${flat[@]}" ;;
    seeds)
      export_policy
      for s in 1 2 3 4; do play "seed_$s" policy="$policy" num_envs=64 episodes=6 "${flat[@]}" seed=$s; done
      python - "$out" <<'EOF'
import json, sys
from pathlib import Path
from wbpose.utils.stats import percentiles
out = Path(sys.argv[1])
rs = [json.loads((out / f"seed_{s}.json").read_text()) for s in (1, 2, 3, 4)]
pooled = {k: sum(r[k] for r in rs) for k in ("commands", "episodes", "failures")}
for key, values in (("position_error_window_cm", "pos_window_cm"), ("orientation_error_window_deg", "rot_window_deg")):
    pooled[key] = percentiles([x for r in rs for x in r["per_command"][values]])
(out / "seeds_pooled.json").write_text(json.dumps(pooled, indent=1))
EOF
      summary "seeds 1-4" "$out/seeds_pooled.json"
      ;;
    sweep) for m in 2.5 3.0 3.5 4.0 4.5; do
             play "mass_$m" checkpoint="$ck" num_envs=64 episodes=3 "${flat[@]}" "env.events.ee_mass.params.mass_range=[$m,$m]"
           done ;;
    terrains) for l in 5 9; do play "terrains_level$l" checkpoint="$ck" num_envs=120 episodes=2 level=$l device=cpu; done ;;
    deploy)
      export_policy
      python deploy.py policy="$policy" num_targets=900 seed=0 report="$out/deploy.json" > "$out/deploy.log" 2>&1 \
        || { echo "deploy.py failed: see $out/deploy.log" >&2; exit 1; }
      summary deploy "$out/deploy.json" ;;
  esac
done
