#!/usr/bin/env bash
# The learning-curve sweep of issue 5: SAC on TASK for each observation mode and seed, two
# single-thread runs side by side (the update is single-threaded; two runs fill two cores),
# then plot_curves over every run. Re-running continues: a run directory that already holds
# a checkpoint is resumed with the larger budget (--resume DIR --steps N), one that is
# finished at that budget is skipped. Run directories go under $RUNS (default runs/sweep).
#
#   bash scripts/sweep.sh knife-a 150000            # gt and origami, seeds 1 2 3
#   SEEDS="1 2" OBS="gt" SHAPING=2 bash scripts/sweep.sh ruler 300000
#   CONFIG=my.toml bash scripts/sweep.sh knife-a 300000   # SacConfig keys for new runs
#   CONFIG=docs/results/ruler-guide/ruler-her-paced33-b5m-n3.toml SEEDS="2 3" bash scripts/sweep.sh ruler 1000000
#
# New ruler runs take ruler_sac's defaults, the README's ruler recipe (sparse reward, fixed
# root, root pose, hindsight goals keeping the root); CONFIG gives the README runs' SacConfig.
# EXTRA: more flags for new runs (a resumed run keeps its own). Each run, once at its budget,
# is evaluated as the README's tables are (evaluate DIR --episodes 100 --seed 0), into
# DIR.evaluate-STEPS.json, and the closing table is of those evaluations.
set -euo pipefail
task=${1:?usage: sweep.sh TASK STEPS}
steps=${2:?usage: sweep.sh TASK STEPS}
runs=${RUNS:-runs/sweep}
seeds=${SEEDS:-1 2 3}
modes=${OBS:-gt origami}
shaping=${SHAPING:-0}
jobs=${JOBS:-2}
cd "$(dirname "$0")/.."
cargo build --release -p experiments --bin ruler_sac --bin knife_sac --bin plot_curves --bin evaluate
# cargo builds into CARGO_TARGET_DIR when it is set: run what it built.
rel="${CARGO_TARGET_DIR:-target}/release"
case "$task" in
  ruler) bin=("$rel/ruler_sac") ;;
  knife-a|knife-b|knife-c) bin=("$rel/knife_sac" --knife "${task#knife-}") ;;
  *) echo "sweep.sh: unknown task $task (ruler, knife-a, knife-b, knife-c)" >&2; exit 2 ;;
esac
mkdir -p "$runs"
# The README's protocol on a finished run: 100 deterministic episodes of seed 0.
evaluate() {
  local out="$1.evaluate-$steps.json"
  if RAYON_NUM_THREADS=1 "$rel/evaluate" "$1" --episodes 100 --seed 0 --json > "$out.part"; then
    mv "$out.part" "$out"
  else
    rm -f "$out.part"
    echo "$1: evaluation failed" >&2
  fi
}
one() {
  local obs=$1 seed=$2 dir="$runs/$task-$1-s$2"
  if [[ -f "$dir/summary.json" ]] && python3 - "$dir/summary.json" "$steps" <<'PY'
import json, sys
sys.exit(0 if json.load(open(sys.argv[1]))["steps"] >= int(sys.argv[2]) else 1)
PY
  then
    echo "$dir: done at $steps steps"
    [[ -f "$dir.evaluate-$steps.json" ]] || evaluate "$dir"
    return
  fi
  local args=(--steps "$steps")
  if [[ -d "$dir/checkpoint" ]]; then
    args+=(--resume "$dir")
  else
    args+=(--obs "$obs" --seed "$seed" --shaping "$shaping" --out "$dir")
    [[ -n "${CONFIG:-}" ]] && args+=(--config "$CONFIG")
    # shellcheck disable=SC2206 # EXTRA is a list of flags, split on purpose
    [[ -n "${EXTRA:-}" ]] && args+=($EXTRA)
  fi
  echo "$dir: ${args[*]}"
  if RAYON_NUM_THREADS=1 "${bin[@]}" "${args[@]}" >> "$dir.log" 2>&1; then
    evaluate "$dir"
  else
    echo "$dir: failed, see $dir.log" >&2
  fi
}
running=0
for seed in $seeds; do
  for obs in $modes; do
    one "$obs" "$seed" &
    running=$((running + 1))
    if (( running >= jobs )); then
      wait -n || true
      running=$((running - 1))
    fi
  done
done
wait
"$rel/plot_curves" "$runs"/"$task"-*-s*/ --out "$runs/$task-curves.png"
python3 - "$runs" "$task" "$steps" <<'PY'
import glob, json, os, statistics, sys
runs, task, steps = sys.argv[1], sys.argv[2], sys.argv[3]
by_mode = {}
for d in sorted(glob.glob(os.path.join(runs, f"{task}-*-s*"))):
    f = f"{d}.evaluate-{steps}.json"
    if os.path.isdir(d) and os.path.isfile(f):
        mode = os.path.basename(d)[len(task) + 1:].rsplit("-s", 1)[0]
        by_mode.setdefault(mode, []).append(json.load(open(f)))
print(f"evaluate --episodes 100 --seed 0 at {steps} steps")
print(f"{'obs':<10} {'seeds':>5} {'success %':>16} {'return':>18}")
for mode, ss in sorted(by_mode.items()):
    sr = [100 * s["success_rate"] for s in ss]
    rt = [s["return"] for s in ss]
    sd = lambda v: statistics.stdev(v) if len(v) > 1 else 0.0
    print(f"{mode:<10} {len(ss):>5} {statistics.mean(sr):>8.1f} +- {sd(sr):<5.1f} "
          f"{statistics.mean(rt):>9.2f} +- {sd(rt):<6.2f}")
PY
