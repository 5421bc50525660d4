#!/usr/bin/env bash
# Evaluates every checkpoint a training run writes, as the README's ruler tables are:
# `evaluate CK --episodes 100 --seed 0` and `rollout --policy CK --episodes 40 --seed 1000`
# (from the start, no roll-in, on the run's own observation and placement), into
# RUN/evals/evaluate-TAG-100eps-seed0.json and RUN/evals/rollout-TAG-from-start.json, TAG the
# checkpoint's step in thousands (150k), and one line each in RUN/evals/summary.txt. It polls
# while a ruler_sac or knife_sac process trains RUN (start it beside the run), or with --once
# evaluates the current checkpoint and exits. It evaluates a copy of the checkpoint's policy
# (meta.json and arrays.bin, not the replay buffer), so training writes the next one meanwhile;
# a checkpoint already evaluated is skipped, so a restart continues where it stopped.
#
#   bash scripts/watch_eval.sh runs/fxjkn-gt-s2 &
#   bash scripts/watch_eval.sh runs/fxjkn-gt-s2 --once
set -euo pipefail
run=${1:?usage: watch_eval.sh RUN_DIR [--once]}
once=${2:-}
cd "$(dirname "$0")/.."
# Where cargo builds (CARGO_TARGET_DIR when set).
rel="${CARGO_TARGET_DIR:-target}/release"
for b in "$rel/evaluate" "$rel/rollout"; do
  if [[ ! -x $b ]]; then
    echo "watch_eval.sh: $b is missing: cargo build --release -p experiments --bin evaluate --bin rollout" >&2
    exit 2
  fi
done
if [[ ! -f $run/run.json ]]; then
  echo "watch_eval.sh: $run/run.json: no such file (not a run directory?)" >&2
  exit 2
fi
task=$(python3 -c 'import json, sys; print(json.load(open(sys.argv[1]))["extra"]["task"])' "$run/run.json")
out=$run/evals
mkdir -p "$out"
scratch=$(mktemp -d)
trap 'rm -rf "$scratch"' EXIT

# The step of the checkpoint whose meta.json is $1.
step_of() {
  python3 -c 'import json, sys; print(json.load(open(sys.argv[1]))["progress"]["step"])' "$1"
}

# Copies the run's checkpoint into $scratch/ck; fails if training replaced it during the copy.
copy_checkpoint() {
  local ck=$run/checkpoint
  [[ -f $ck/meta.json && -f $ck/arrays.bin ]] || return 1
  rm -rf "$scratch/ck"
  mkdir -p "$scratch/ck"
  cp "$ck/meta.json" "$ck/arrays.bin" "$scratch/ck/" 2> /dev/null || return 1
  cmp -s "$ck/meta.json" "$scratch/ck/meta.json"
}

# Writes $2 from the command after it, through a temporary file, so that a failed or
# interrupted evaluation leaves no report behind.
report() {
  local dst=$1
  shift
  if RAYON_NUM_THREADS=1 "$@" > "$dst.part" 2> "$scratch/err"; then
    mv "$dst.part" "$dst"
  else
    rm -f "$dst.part"
    echo "watch_eval.sh: $* failed: $(tail -n 1 "$scratch/err")" >&2
    return 1
  fi
}

evaluate_current() {
  copy_checkpoint || return 0
  local tag
  tag=$(($(step_of "$scratch/ck/meta.json") / 1000))k
  local e=$out/evaluate-$tag-100eps-seed0.json r=$out/rollout-$tag-from-start.json
  [[ -f $e && -f $r ]] && return 0
  report "$e" "$rel/evaluate" "$scratch/ck" --episodes 100 --seed 0 --json || return 0
  report "$r" "$rel/rollout" --task "$task" --policy "$scratch/ck" --roll-in 0 \
    --episodes 40 --seed 1000 --json || return 0
  python3 - "$e" "$r" "$tag" >> "$out/summary.txt" <<'PY'
import json, sys
e, r = (json.load(open(p)) for p in sys.argv[1:3])
print(f"{sys.argv[3]}: evaluate {e['success_rate']:.2f} (return {e['return']:.1f}), "
      f"rollout {r['success_rate']:.3f} (return {r['return_mean']:.1f}, "
      f"{r['standstill_failures']} standstill failures)")
PY
  tail -n 1 "$out/summary.txt"
}

if [[ $once == --once ]]; then
  evaluate_current
  exit 0
fi
# A training process names the run directory on its command line (--out or --resume); the
# binary may be a renamed copy (ruler_sac_v2) so that rebuilding does not touch a long run.
training() { pgrep -f "_sac[^ /]* .*${run%/}( |/?$)" > /dev/null; }
while training; do
  evaluate_current
  sleep 60
done
evaluate_current
