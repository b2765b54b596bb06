#!/usr/bin/env bash
# Trains HCCL on s2-simple-v0 for 2000 episodes, seeds 0 and 1 side by side (one thread
# each), train_every = 8 by default (TRAIN_EVERY=4 for spec 4.5's ~100k updates: an HCCL update
# costs ~45 ms here, so 4 takes ~1.8 h per run on this machine and two seeds did not fit; see
# `roundup bench update --algo hccl`), into runs/hccl/. The VDN reference runs are those of
# scripts/run_baselines.sh (same scenario, seeds, binary behaviour). Then:
#   roundup report --runs runs/hccl runs/baselines/*vdn* --out results/archive/hccl
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -q -p roundup
# A private copy, so that rebuilding while the runs go does not touch them.
bin=$(mktemp /tmp/roundup-hccl.XXXXXX)
cp target/release/roundup "$bin"
chmod +x "$bin"
out=${OUT:-runs/hccl}
episodes=${EPISODES:-2000}
seeds=${SEEDS:-"0 1"}
mkdir -p "$out"
for seed in $seeds; do
  RAYON_NUM_THREADS=1 "$bin" train --algo hccl --seed "$seed" --episodes "$episodes" --out "$out" \
    --set train_every=${TRAIN_EVERY:-8} "$@" --json > "$out/hccl_$seed.log" 2>&1 && echo "done hccl $seed" || echo "FAILED hccl $seed" &
done
wait
