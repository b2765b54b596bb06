#!/usr/bin/env bash
# Trains every baseline on s2-simple-v0 for 2000 episodes (VDN and MADDPG on 3 seeds), two
# runs at a time, one thread each, into runs/baselines/. Then build the report with
#   roundup report --runs runs/baselines --out results/archive/baselines
# MADDPG and NCC-VDN use train_every = 4 (spec A38 allows 2-4 for speed): their updates cost ~5x a VDN update;
# the others 1, the default of the time (named: the built-in default is 2 since issue 37).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -q -p roundup
out=${OUT:-runs/baselines}
episodes=${EPISODES:-2000}
mkdir -p "$out"
jobs=(
  "vdn 0 --set train_every=1" "maddpg 0 --set train_every=4" "vdn 1 --set train_every=1" "idqn 0 --set train_every=1"
  "qmix 0 --set train_every=1" "commnet 0 --set train_every=1" "ncc_vdn 0 --set train_every=4"
  "vdn 2 --set train_every=1" "maddpg 1 --set train_every=4" "maddpg 2 --set train_every=4"
)
printf '%s\n' "${jobs[@]}" | xargs -P "${LANES:-2}" -I{} sh -c '
  set -- {}; algo=$1; seed=$2; shift 2
  RAYON_NUM_THREADS=1 target/release/roundup train --algo "$algo" --seed "$seed" --episodes '"$episodes"' --out '"$out"' "$@" --json > '"$out"'/"$algo"_"$seed".log 2>&1 && echo "done $algo $seed" || echo "FAILED $algo $seed"
'
