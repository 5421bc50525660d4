#!/bin/bash
# knife-a, one seed and mode, through the stages of the README's table: 100k, then resumed to
# 150k, 200k, 300k, 400k, each evaluated on 100 episodes of seed 0. One thread per run (run
# several side by side). Usage: bash chain.sh SEED [gt|origami] [RUNS_DIR]
set -euo pipefail
seed=$1; obs=${2:-origami}; runs=${3:-runs}
cd "$(dirname "$0")/../../../.."
cargo build --release -p experiments --bin knife_sac --bin evaluate
B=target/release; dir=$runs/ka-$obs-w50-s$seed
mkdir -p "$runs"
export RAYON_NUM_THREADS=1
$B/knife_sac --knife a --obs "$obs" --seed "$seed" --steps 100000 --shaping 50 \
  --config docs/results/knife-a-w50/knife.toml --out "$dir" > "$dir.log" 2>&1
$B/evaluate "$dir" --episodes 100 --seed 0 --json > "$dir.eval100-100k.json"
for n in 150000 200000 300000 400000; do
  $B/knife_sac --resume "$dir" --steps $n >> "$dir.log" 2>&1
  $B/evaluate "$dir" --episodes 100 --seed 0 --json > "$dir.eval100-$((n / 1000))k.json"
done
