#!/usr/bin/env bash
# Is a committed run record reproducible on this machine and build? Retrains the record's
# run from its own resolved config and scenario for the first EPISODES episodes and compares,
# value for value, what the record keeps of them: the per-episode rows of
# charts/success_rate and charts/targets_captured, the eval/* rows and eval.jsonl (the
# evaluations every eval_every episodes). The schedules do not depend on the run's length
# (a finished run extended with --resume equals the longer fresh run: scripts/run_job.sh), so
# the first EPISODES episodes of the 2000-episode record are the short run's, bit for bit.
#
#   scripts/repro_check.sh RECORD_DIR [EPISODES=100]
#   e.g. scripts/repro_check.sh results/campaign/v4/paper/fig19/no_opponent/s2-simple-v4__hccl__2__1798138602 100
#
# Prints `identical: N rows, M evaluations` and exits 0, or the first differing rows and exits 1
# (2: no record, or the retrained run's config or scenario is not the record's).
# BIN (default target/release/roundup, built first) is the binary that retrains; one thread.
# FROM=defaults retrains with `roundup train --algo A --seed S --scenario ID` (the record's
# algo, seed and registered scenario id) instead of its resolved files: does the plain command
# that a table names give the row? A key whose built-in default has moved since the record (or
# a record made with an override) is then refused, named, as is a scenario value that differs.
{
set -euo pipefail
cd "$(dirname "$0")/.."
rec=${1:?usage: scripts/repro_check.sh RECORD_DIR [EPISODES]}
episodes=${2:-100}
[ -f "$rec/config.resolved.toml" ] && [ -f "$rec/scenario.resolved.toml" ] || {
  echo "$rec: not a run record (config.resolved.toml and scenario.resolved.toml expected)" >&2; exit 2; }
case $episodes in ''|*[!0-9]*|0) echo "EPISODES must be a whole number >= 1, got '$episodes'" >&2; exit 2 ;; esac
if [ -z "${BIN:-}" ]; then cargo build --release -q -p roundup; fi
bin=${BIN:-target/release/roundup}
tmp=$(mktemp -d); trap 'rm -rf "$tmp"' EXIT
# --config alone would not do: the config's own `scenario` key names the registered id, and a
# --scenario file keeps the record's resolved scenario (its id included).
from=(--config "$rec/config.resolved.toml" --scenario "$rec/scenario.resolved.toml")
case ${FROM:-record} in
  record) ;;
  defaults)
    top() { sed -n "s/^$1 = \"\{0,1\}\([^\"]*\)\"\{0,1\}\$/\1/p" "$2" | head -1; }
    from=(--algo "$(top algo "$rec/config.resolved.toml")" --seed "$(top seed "$rec/config.resolved.toml")"
          --scenario "$(top id "$rec/scenario.resolved.toml")") ;;
  *) echo "FROM must be record or defaults, got '$FROM'" >&2; exit 2 ;;
esac
echo "retraining: roundup train ${from[*]} --episodes $episodes"
RAYON_NUM_THREADS=1 "$bin" train "${from[@]}" \
  --episodes "$episodes" --out "$tmp" --json > "$tmp/train.log" 2>&1 || { tail -5 "$tmp/train.log" >&2; exit 2; }
run=$(ls -d "$tmp"/*/ | head -1)
python3 - "$rec" "$run" "$episodes" <<'PY'
import csv, json, sys, tomllib
rec, run, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
every = next(int(l.split("=")[1]) for l in open(f"{rec}/config.resolved.toml") if l.startswith("eval_every ="))
# A run also evaluates after its last episode; the record has that only where it is due anyway.
due = lambda ep: ep <= n and every > 0 and ep % every == 0
keep = lambda name, ep: (name in ("charts/success_rate", "charts/targets_captured") and ep <= n) or (name.startswith("eval/") and due(ep))
def rows(d):
    with open(f"{d}/metrics.csv") as f:
        return [(int(r["env_step"]), int(r["episode"]), r["name"], r["value"]) for r in csv.DictReader(f)
                if keep(r["name"], int(r["episode"]))]
def evals(d):
    with open(f"{d}/eval.jsonl") as f:
        out = {}  # the periodic evaluation; the short run's final one follows it at episode n
        for e in map(json.loads, filter(str.strip, f)):
            if due(e["episode"]):
                out.setdefault(e["episode"], e)
        return list(out.values())
# The retrained run must be the record's run: the same resolved config but for its length
# and the scenario key (a path to the record's resolved scenario here). `train --config` once
# dropped the file's algo, and this check then compared an HCCL record with a VDN run.
# A key the record lacks came with a later build (its default keeps the older behaviour): named, not refused.
def flat(d, name, skip=()):  # a resolved TOML as {"hccl.hard_attention": False, ...}
    with open(f"{d}/{name}", "rb") as f:
        out, todo = {}, [("", tomllib.load(f))]
    while todo:
        at, table = todo.pop()
        for k, v in table.items():
            if isinstance(v, dict):
                todo.append((f"{at}{k}.", v))
            else:
                out[f"{at}{k}"] = v
    return {k: v for k, v in out.items() if k not in skip}
for name, what, skip in (("config.resolved.toml", "config", ("episodes", "scenario")),
                         ("scenario.resolved.toml", "scenario", ())):
    cr, cn = flat(rec, name, skip), flat(run, name, skip)
    changed = [f"{k}: {cr[k]!r} -> {cn[k]!r}" for k in sorted(cr.keys() & cn.keys()) if cr[k] != cn[k]]
    changed += [f"{k}: only in the record" for k in sorted(cr.keys() - cn.keys())]
    if changed:
        print(f"NOT THE SAME RUN: the retrained {what} is not the record's: {'; '.join(changed[:5])}")
        sys.exit(2)
    if cn.keys() - cr.keys():
        print(f"{what} keys newer than the record, at their defaults: {', '.join(sorted(cn.keys() - cr.keys()))}")
def build(d):  # meta.json: the binary's commit (`revision_of: build`), older runs the checkout's
    try:
        m = json.load(open(f"{d}/meta.json"))
        return f"{m.get('git_revision', '')[:10] or 'unknown'} ({m.get('revision_of', 'checkout')})"
    except (OSError, ValueError):
        return "unknown (no meta.json)"
print(f"record made by {build(rec)}; retrained by {build(run)}")
a, b = rows(rec), rows(run)
ea, eb = evals(rec), evals(run)
# Values compare as the text each file holds: the same f64 prints the same digits.
if a == b and ea == eb and a:
    print(f"identical: {len(a)} rows, {len(ea)} evaluations (episodes 1-{n} of {rec})")
    sys.exit(0)
print(f"DIFFERENT ({len(a)} recorded rows, {len(b)} retrained; {len(ea)} / {len(eb)} evaluations)")
for x, y in zip(a, b):
    if x != y:
        print(f"  first differing row: recorded {x}, retrained {y}"); break
for x, y in zip(ea, eb):
    if x != y:
        print(f"  first differing evaluation: recorded {x}, retrained {y}"); break
sys.exit(1)
PY
}
