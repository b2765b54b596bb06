#!/usr/bin/env bash
# Diagnostic sweep for the learners-below-the-paper question (issue 3): VDN seed 0 on
# s2-simple-v0 variants, EPISODES (default 1000) each, one at a time, one thread, into
# runs/diag/<variant>/. Then: roundup report --runs runs/diag/* --out results/diag_vdn
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -q -p roundup
bin=target/release/roundup
episodes=${EPISODES:-1000}
mkdir -p runs/diag/scen
base=runs/diag/scen/base.toml
$bin scenarios --show s2-simple-v0 > "$base"
[ -s "$base" ] || { echo "empty $base" >&2; exit 1; }
variant() { # name, sed expression on the scenario, extra train args...
  local name=$1 expr=$2; shift 2
  local scen=runs/diag/scen/$name.toml
  sed -e "$expr" -e "s/^id = .*/id = \"s2-simple-$name\"/" "$base" > "$scen"
  RAYON_NUM_THREADS=1 $bin train --algo vdn --seed 0 --episodes "$episodes" --scenario "$scen" \
    --out "runs/diag/$name" "$@" --json > "runs/diag/$name.log" 2>&1 && echo "done $name" || echo "FAILED $name"
}
only=${ONLY:-}
run() { if [ -z "$only" ] || [[ " $only " == *" $1 "* ]]; then variant "$@"; fi; }
run base 's/x/x/'
run succ5 's/^w_succ = .*/w_succ = 5.0/'
run noround 's/^w_round = .*/w_round = 0.0/;s/^w_succ = .*/w_succ = 5.0/'
run epymarl 's/x/x/' --set lr=0.0005 --set hidden=128
