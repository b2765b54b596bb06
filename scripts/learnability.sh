#!/usr/bin/env bash
# The learnability study of issue 9 (results/learnability.md): VDN (or ALGO) on variants of
# s2-simple, 2000 episodes, seeds SEEDS, LANES runs at a time (one thread each), into
# runs/learnability/<variant>/. Each variant is "name|extra train args". A finished run
# (summary.json present) is skipped; a killed one is resumed from its checkpoint.
# Then:  roundup report --runs runs/learnability/* --out results/learnability_runs
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -q -p roundup
algo=${ALGO:-vdn}
episodes=${EPISODES:-2000}
seeds=${SEEDS:-"0 1"}
root=${OUT:-runs/learnability}
static="--scenario-set target.max_speed=0.01 --scenario-set target.accel=0.01"
wander="--scenario-set target.perception_range=0.01"
all_variants=(
  "v0|--scenario s2-simple-v0"
  "v1|--scenario s2-simple-v1"
  "v0_static|--scenario s2-simple-v0 $static --scenario-set id=s2-simple-v0-static"
  "v1_static|--scenario s2-simple-v1 $static --scenario-set id=s2-simple-v1-static"
  "v0_wander|--scenario s2-simple-v0 $wander --scenario-set id=s2-simple-v0-wander"
  "v1_wander|--scenario s2-simple-v1 $wander --scenario-set id=s2-simple-v1-wander"
  "v1_enclose10|--scenario s2-simple-v1 --scenario-set reward.enclose_weight=10 --scenario-set id=s2-simple-v1-enclose10"
  "v1_curriculum1000|--scenario s2-simple-v1 --set curriculum_episodes=1000"
  "v1_gamma99|--scenario s2-simple-v1 --set gamma=0.99"
)
# ONLY="v1 v1_enclose10" picks variants by name.
jobs=()
for v in "${all_variants[@]}"; do
  name=${v%%|*}; args=${v#*|}
  if [ -n "${ONLY:-}" ] && ! [[ " $ONLY " == *" $name "* ]]; then continue; fi
  for s in $seeds; do jobs+=("$name|$s|$args"); done
done
printf '%s\n' "${jobs[@]}" | xargs -P "${LANES:-1}" -I{} bash -c '
  IFS="|" read -r name seed args <<< "{}"
  out='"$root"'/$name/'"$algo"'; mkdir -p "$out"
  dir=$(ls -d "$out"/*__'"$algo"'__"$seed"__* 2>/dev/null | head -1 || true)
  if [ -n "$dir" ] && [ -f "$dir/summary.json" ]; then echo "skip $name $seed"; exit 0; fi
  if [ -n "$dir" ] && [ -d "$dir/checkpoint" ]; then
    cmd="target/release/roundup train --resume $dir --json"
  else
    rm -rf "$dir"
    cmd="target/release/roundup train --algo '"$algo"' --seed $seed --episodes '"$episodes"' --out $out $args --json"
  fi
  echo "start $name $seed: $cmd"
  RAYON_NUM_THREADS=1 $cmd > "$out/s$seed.log" 2>&1 && echo "done $name $seed: $(tail -1 $out/s$seed.log)" || echo "FAILED $name $seed"
'
