#!/usr/bin/env bash
# Means of logged metrics over an episode window of one run: the diagnostic figures quoted in
# docs/hccl.md and results/learnability.md (cognition spread, σ, per-term gradient norms).
#   scripts/metric_means.sh RUN_DIR [FROM TO] [NAME_REGEX]
# FROM..TO: episodes (inclusive; default 1901 2000); NAME_REGEX: which metrics (default
# diag/ and losses/). Reads RUN_DIR/metrics.csv (long format: env_step,episode,name,value);
# the committed records under results/ keep only charts/ and eval/, so diagnostics need the
# run directory itself.
set -euo pipefail
dir=${1:?usage: metric_means.sh RUN_DIR [FROM TO] [NAME_REGEX]}
from=${2:-1901} to=${3:-2000} re=${4:-'^(diag|losses)/'}
f=$dir/metrics.csv
[ -f "$f" ] || { echo "metric_means.sh: no $f" >&2; exit 1; }
awk -F, -v a="$from" -v b="$to" -v re="$re" 'NR > 1 && $2 >= a && $2 <= b && $3 ~ re {
  s[$3] += $4; n[$3]++ } END { for (k in s) printf "%-28s %12.4g  (%d values, episodes %d-%d)\n", k, s[k] / n[k], n[k], a, b }' "$f" | sort
