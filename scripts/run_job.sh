#!/usr/bin/env bash
# One training job of a campaign, idempotent: run_job.sh BIN OUT ALGO SEED [train args...]
# A finished run in OUT (summary.json present) is skipped; a killed one is resumed from its
# checkpoint; one killed before its first checkpoint is started again. One thread per job.
set -uo pipefail
bin=$1 out=$2 algo=$3 seed=$4; shift 4
mkdir -p "$out"
dir=$(ls -d "$out"/*__"$algo"__"$seed"__* 2>/dev/null | head -1)
log="$out/${algo}_s$seed.log"
if [ -n "$dir" ] && [ -f "$dir/summary.json" ]; then
  echo "skip   $out $algo seed $seed (finished)"; exit 0
fi
if [ -n "$dir" ] && [ -d "$dir/checkpoint" ]; then
  echo "resume $out $algo seed $seed"
  RAYON_NUM_THREADS=1 "$bin" train --resume "$dir" --json >> "$log" 2>&1
else
  [ -n "$dir" ] && rm -rf "$dir"
  echo "start  $out $algo seed $seed: $*"
  RAYON_NUM_THREADS=1 "$bin" train --algo "$algo" --seed "$seed" --out "$out" "$@" --json > "$log" 2>&1
fi
rc=$?
if [ $rc -eq 0 ]; then
  echo "done   $out $algo seed $seed: $(tail -1 "$log" | grep -o '"success_rate":[0-9.]*' | head -1)"
else
  echo "FAILED $out $algo seed $seed (exit $rc, see $log)"
fi
