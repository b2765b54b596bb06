#!/usr/bin/env bash
# Packs every unfinished run of a campaign (one with a checkpoint and no summary.json) into
# the carry directory its job continues from (scripts/run_job.sh's CARRY, which
# scripts/reproduce.sh sets), so a run that outlasts this machine goes on on the next one.
# `roundup pack` keeps a run in a few MB: the replay is rebuilt from the episodes' actions
# on resume and checked bit for bit. Run it before the machine goes (the runs may go on
# training; each is packed at its last checkpoint), then commit the carry directory:
#
#   scripts/carry.sh [OUT (runs/campaign/v4)]    # into results/campaign/carry/v4/ (CARRY_ROOT)
#   git add -A results/campaign/carry && git commit -m "carry: unfinished runs"
#
# BIN: the binary that packs (default target/release/roundup, built first).
{
set -euo pipefail
cd "$(dirname "$0")/.."
scenario=${SCENARIO:-s2-simple-v4}
ver=${scenario##*-}
root=${1:-${OUT:-runs/campaign/$ver}}
carry=${CARRY_ROOT:-results/campaign/carry/$ver}
[ -d "$root" ] || { echo "no campaign directory $root" >&2; exit 2; }
if [ -z "${BIN:-}" ]; then cargo build --release -q -p roundup; fi
bin=${BIN:-target/release/roundup}
packed=0 failed=0
while IFS= read -r run; do
  [ ! -f "$run/summary.json" ] || continue
  rel=$(dirname "${run#"$root"/}")
  mkdir -p "$carry/$rel"
  if "$bin" pack "$run" --out "$carry/$rel"; then packed=$((packed + 1)); else failed=$((failed + 1)); fi
done < <(find "$root" -mindepth 2 -type d \( -name checkpoint -o -name checkpoint.old \) -path '*__*__*__*' -exec dirname {} \; | sort -u)
echo "$packed runs packed into $carry, $failed failed"
[ "$failed" -eq 0 ]
}
