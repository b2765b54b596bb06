#!/usr/bin/env bash
# The paper's HCCL ablations on s2-simple-v0, 2000 episodes, train_every = 8 like
# scripts/run_hccl.sh, one thread per run, two runs at a time, into runs/ablations/<name>/:
#   no_opponent   hccl.opponent_reasoning = false (no predictor, no prediction inputs, no R_in)
#   nearest       assignment = "nearest" (groups by nearest target: "with neighborhoods")
#   w_round_08    Table 4's reward weights w_round 0.8 / w_succ 0.2 (scenario override)
#   learned       targets co-trained by MADDPG (--targets learned, Fig. 16)
#   no_hard       hccl.hard_attention = false (every comm link kept)
# ONLY="no_opponent nearest" picks some; SEED=1 another seed. Then:
#   roundup report --runs runs/hccl_v2 runs/ablations --out results/archive/hccl_ablations
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -q -p roundup
# A private copy, so that rebuilding while the runs go does not touch them.
bin=$(mktemp /tmp/roundup-ablation.XXXXXX)
cp target/release/roundup "$bin"
chmod +x "$bin"
seed=${SEED:-0}
episodes=${EPISODES:-2000}
declare -A args=(
  [no_opponent]="--set hccl.opponent_reasoning=false"
  [nearest]="--set hccl.assignment=nearest"
  [w_round_08]="--scenario-set reward.w_round=0.8 --scenario-set reward.w_succ=0.2 --scenario-set id=s2-simple-w08-v0"
  [learned]="--targets learned"
  [no_hard]="--set hccl.hard_attention=false"
)
names=${ONLY:-"no_opponent nearest w_round_08 learned"}
running=0
for name in $names; do
  [ -n "${args[$name]+x}" ] || { echo "unknown ablation $name"; exit 1; }
  out=runs/ablations/$name
  mkdir -p "$out"
  # shellcheck disable=SC2086
  RAYON_NUM_THREADS=1 "$bin" train --algo hccl --seed "$seed" --episodes "$episodes" --out "$out" \
    --set train_every=${TRAIN_EVERY:-8} ${args[$name]} --json > "$out/hccl_$seed.log" 2>&1 \
    && echo "done $name" || echo "FAILED $name" &
  running=$((running + 1))
  if [ "$running" -ge 2 ]; then wait -n; running=$((running - 1)); fi
done
wait
