#!/usr/bin/env bash
# One training job of a campaign, idempotent: run_job.sh BIN OUT ALGO SEED [train args...]
# A finished run in OUT (summary.json present) is skipped; a killed one is resumed from its
# checkpoint; one killed before its first checkpoint is started again. One thread per job.
#
# With ARCHIVE=DIR a finished run's record is also copied to DIR/<run name>/ (config and
# scenario, meta.json, summary.json, eval.jsonl, and the metrics.csv rows of charts/success_rate,
# charts/targets_captured, eval/* and final_eval/*: what `roundup report` reads, without weights,
# checkpoints or the per-episode losses), and a job whose record is already
# in DIR is skipped. Commit DIR, and a campaign goes on across machines that keep nothing
# of runs/ (scripts/reproduce.sh keeps its records under results/campaign/).
#
# A finished run shorter than the job's `--episodes N` is extended: resumed from its final
# checkpoint to N episodes, which gives the fresh N-episode run bit for bit
# (results/learnability.md, "Is VDN capped, or slow?"). With EXTEND_FROM="DIR ..." a job
# with no run of its own starts from a copy of a finished run of the same algo and seed
# found there (e.g. the campaign's 2000-episode runs), which is left as it was.
# With CARRY=DIR a job with no run of its own continues a run packed there (`roundup pack`,
# scripts/carry.sh: a run that outlasted the machine it began on, committed), and removes
# that packed copy once its record is written.
# The whole script is one block, read before it runs: bash reads a script as it goes, so an
# edit during a campaign (hours) used to break the jobs already started (a syntax error at the
# old offset, the finished run left unrecorded).
{
set -uo pipefail
bin=$1 out=$2 algo=$3 seed=$4; shift 4
mkdir -p "$out"
archive=${ARCHIVE:-}
# The job's update regime (`--set train_every=N`; 2, the built-in default, when it names none:
# a CLI test checks it): a run found for the same algo and seed but made at another regime is not this job (the campaign moved its learners
# to one regime, scripts/reproduce.sh); it is an error, not a skip or a resume.
want_every=$(printf '%s\n' "$@" | sed -n 's/^train_every=\([0-9]*\)$/\1/p' | tail -1)
want_every=${want_every:-2}
want_episodes=$(printf '%s\n' "$@" | sed -n '/^--episodes$/{n;p}' | tail -1)
check_regime() {  # RUN_OR_RECORD_DIR
  local got
  got=$(sed -n 's/^train_every = \([0-9]*\)$/\1/p' "$1/config.resolved.toml" 2>/dev/null | head -1)
  if [ -n "$got" ] && [ "$got" != "$want_every" ]; then
    echo "FAILED $out $algo seed $seed ($1 was made with train_every = $got, the job asks $want_every; move it)"; exit 1
  fi
}
found=""; [ -z "$archive" ] || found=$(ls -d "$archive"/*__"$algo"__"$seed"__*/summary.json 2>/dev/null | head -1)
if [ -n "$found" ]; then
  check_regime "$(dirname "$found")"
  echo "skip   $out $algo seed $seed (recorded in $archive)"; exit 0
fi
dir=$(ls -d "$out"/*__"$algo"__"$seed"__* 2>/dev/null | head -1)
if [ -z "$dir" ] && [ -n "${EXTEND_FROM:-}" ]; then
  for from in $EXTEND_FROM; do
    src=$(ls -d "$from"/*__"$algo"__"$seed"__*/summary.json 2>/dev/null | head -1)
    [ -n "$src" ] || continue
    src=$(dirname "$src"); check_regime "$src"
    tmp="$out/.copy.$(basename "$src").$$"
    rm -rf "$tmp" && cp -r "$src" "$tmp" && rm -f "$tmp/lock" && mv "$tmp" "$out/$(basename "$src")" || {
      echo "FAILED $out $algo seed $seed (copying $src failed)"; exit 1; }
    echo "copy   $src -> $out"
    dir="$out/$(basename "$src")"; break
  done
fi
carry=${CARRY:-}
if [ -z "$dir" ] && [ -n "$carry" ]; then
  src=$(ls -d "$carry"/*__"$algo"__"$seed"__*/checkpoint 2>/dev/null | head -1)
  if [ -n "$src" ]; then
    src=$(dirname "$src"); check_regime "$src"
    tmp="$out/.carry.$(basename "$src").$$"
    rm -rf "$tmp" && cp -r "$src" "$tmp" && mv "$tmp" "$out/$(basename "$src")" || {
      echo "FAILED $out $algo seed $seed (copying $src failed)"; exit 1; }
    echo "carry  $src -> $out"
    dir="$out/$(basename "$src")"
  fi
fi
[ -z "$dir" ] || check_regime "$dir"
# A run that a live process is training (its `lock` held: roundup takes it with flock) is not
# this job's to resume or remove: a second lane once removed a run still without checkpoint
# from under the process training it.
if [ -n "$dir" ] && [ -e "$dir/lock" ] && command -v flock >/dev/null && ! flock -n "$dir/lock" true; then
  echo "FAILED $out $algo seed $seed ($dir is being trained by another process; left as it is)"; exit 1
fi
run_episodes() {  # RUN_DIR: the training length its config asks
  sed -n 's/^episodes = \([0-9]*\)$/\1/p' "$1/config.resolved.toml" 2>/dev/null | head -1
}
log="$out/${algo}_s$seed.log"
record() {  # copy the run's record into the archive, summary.json last (it marks it complete)
  [ -n "$archive" ] || return 0
  local d=$1 dst="$archive/$(basename "$1")" tmp
  tmp="$archive/.tmp.$(basename "$1").$$"
  rm -rf "$tmp" && mkdir -p "$tmp" || return 1
  cp "$d/config.resolved.toml" "$d/scenario.resolved.toml" "$d/eval.jsonl" "$tmp/" || return 1
  [ ! -f "$d/meta.json" ] || cp "$d/meta.json" "$tmp/" || return 1  # the build's commit, the command line
  { head -1 "$d/metrics.csv"; grep -E '^[0-9]+,[0-9]+,(charts/(success_rate|targets_captured)|eval/|final_eval/)' "$d/metrics.csv"; } > "$tmp/metrics.csv" || return 1
  cp "$d/summary.json" "$tmp/" && rm -rf "$dst" && mv "$tmp" "$dst" && echo "record $dst" || return 1
  # Recorded: a packed copy of this run has served its purpose.
  if [ -n "${CARRY:-}" ] && [ -d "$CARRY/$(basename "$d")" ]; then rm -rf "${CARRY:?}/$(basename "$d")" && echo "uncarry $CARRY/$(basename "$d")"; fi
}
extend=""
if [ -n "$dir" ] && [ -n "$want_episodes" ] && [ "$(run_episodes "$dir")" -lt "$want_episodes" ] 2>/dev/null; then
  extend="--episodes $want_episodes"
fi
if [ -n "$dir" ] && [ -f "$dir/summary.json" ] && [ -z "$extend" ]; then
  echo "skip   $out $algo seed $seed (finished)"; record "$dir"; exit 0
fi
if [ -n "$dir" ] && [ -d "$dir/checkpoint" ]; then
  echo "resume $out $algo seed $seed${extend:+ (extended to $want_episodes episodes)}"
  # shellcheck disable=SC2086  # $extend is two words or none
  RAYON_NUM_THREADS=1 "$bin" train --resume "$dir" $extend --json >> "$log" 2>&1
else
  [ -n "$dir" ] && rm -rf "$dir"
  echo "start  $out $algo seed $seed: $*"
  RAYON_NUM_THREADS=1 "$bin" train --algo "$algo" --seed "$seed" --out "$out" "$@" --json > "$log" 2>&1
fi
rc=$?
if [ $rc -eq 0 ]; then
  echo "done   $out $algo seed $seed: $(tail -1 "$log" | grep -o '"success_rate":[0-9.]*' | head -1)"
  dir=$(ls -d "$out"/*__"$algo"__"$seed"__* 2>/dev/null | head -1)
  record "$dir" || echo "UNRECORDED $dir (copy to $archive failed)"
else
  echo "FAILED $out $algo seed $seed (exit $rc, see $log)"
fi
exit
}
