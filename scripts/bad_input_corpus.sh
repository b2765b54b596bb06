#!/usr/bin/env bash
# The bad-input corpus of issue 39, re-runnable: every case is run in a scratch directory
# holding a finished tiny run and a few fixture files, and must end with the expected status
# (2: refused; 0: a closed pipe), without a panic, and without changing any file there.
# Writes results/bad_input.md (one row per case) and exits 1 if any case failed.
#
#   scripts/bad_input_corpus.sh            # uses target/release/roundup (built if missing)
#   ROUNDUP_BIN=target/debug/roundup scripts/bad_input_corpus.sh
set -uo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
BIN=${ROUNDUP_BIN:-target/release/roundup}
[[ -x $BIN ]] || cargo build --release -p roundup
BIN=$(realpath "$BIN")
OUT=${OUT:-results/bad_input.md}
WORK=$(mktemp -d)
trap 'rm -rf "$WORK"' EXIT

# Fixtures: a finished one-episode run (with its checkpoint), a directory, files.
FIX=$WORK/fixture
mkdir -p "$FIX"
(cd "$FIX" && "$BIN" train --algo idqn --episodes 1 --out runs --set warmup=50 --set batch_size=8 \
  --set eval_every=1 --set eval_episodes=1 --set final_eval_episodes=1 --json >/dev/null) || {
  echo "could not make the fixture run" >&2; exit 1; }
mkdir -p "$FIX/adir"
ln -s /dev/zero "$FIX/zero.toml"
printf 'id = "s2-simple-v4"\nuavs = 4\n' >"$FIX/reused-id.toml"
printf 'id = "../../escape"\n' >"$FIX/path-id.toml"
RUN=$(cd "$FIX" && ls -d runs/*)

# class | expected status | command (run by bash in a copy of the fixture directory; R is roundup)
CASES=$(cat <<'EOF'
abort|0|R scenarios | head -1 >/dev/null
abort|0|R scenarios --show s2-simple-v4 | head -c 10 >/dev/null
abort|0|R simulate --episodes 3 --json | head -c 1 >/dev/null
abort|0|R eval --run RUN --episodes 1 | head -c 1 >/dev/null
abort|2|R scenarios > /dev/full
abort|2|R simulate --episodes 1 --json > /dev/full
abort|2|R train --algo idqn --episodes 1 --set warmup=50 --set batch_size=8 --set final_eval_episodes=1 --json --out fullruns > /dev/full; s=$?; rm -rf fullruns; exit $s
abort|2|R simulate --scenario $'s2\xff'
abort|2|R train --out $'runs\xfe'
abort|2|R report --runs $'\xff' --out t
abort|2|R simulate --scenario-set world.half_width=0.1 --episodes 1
abort|2|R simulate --scenario-set uav.radius=2 --episodes 1
abort|2|R train --scenario-set world.half_width=0.1 --episodes 1 --out r2
abort|2|R imitate --hidden 1000000 --episodes 1 --dagger-iters 0
abort|2|R imitate --episodes 1000000 --dagger-iters 100
abort|2|R simulate --episodes 100000000000
abort|2|R eval --run RUN --episodes 100000000000
abort|2|R bench env --envs 10000000 --seconds 0.1
abort|2|R bench mpe-tag --envs 10000000 --seconds 0.1
abort|2|R train --set buffer_size=100000000000 --episodes 1 --out r2
abort|2|RAYON_NUM_THREADS=100000000 R simulate --episodes 1
abort|2|RAYON_NUM_THREADS=abc R simulate --episodes 1
abort|2|RAYON_NUM_THREADS=-3 R bench env --envs 2 --seconds 0.1
silent|2|R train --scenario-set id=../../escape --episodes 1 --out r2
silent|2|R train --scenario-set id=a/b --episodes 1 --out r2
silent|2|R train --scenario-set id= --episodes 1 --out r2
silent|2|R train --scenario-set id=.hidden --episodes 1 --out r2
silent|2|R simulate --scenario path-id.toml
silent|2|R simulate --scenario reused-id.toml
silent|2|R train --scenario reused-id.toml --episodes 1 --out r2
silent|2|R train --scenario-set reward.w_round=0.8 --episodes 1 --out r2
silent|2|R eval --run RUN --scenario reused-id.toml
silent|2|R train --set algo=hccl --episodes 1 --out r2
silent|2|R train --set scenario=s3-simple-v4 --episodes 1 --out r2
silent|2|R train --set episodes=5 --out r2
silent|2|R train --set seed=3 --seed 5 --episodes 1 --out r2
silent|2|R train --set targets=learned --episodes 1 --out r2
silent|2|R train --scenario-set 'target={}' --episodes 1 --out r2
silent|2|R train --scenario-set 'reward={w_round = 1.0}' --episodes 1 --out r2
silent|2|R simulate --scenario-set 'uav={}' --episodes 1
silent|2|R train --set 'hccl={}' --episodes 1 --out r2
silent|2|R train --set eval_episodes=0 --episodes 1 --out r2
silent|2|R plot --runs RUN --out p.png --metric nosuch
silent|2|R report --runs RUN RUN --out t
silent|2|R report --runs RUN RUN/../$(basename RUN) --out t
silent|2|mkdir c && cp RUN/*.toml RUN/*.csv RUN/*.jsonl RUN/summary.json c/ && R report --runs RUN c --out t; s=$?; rm -rf c; exit $s
silent|2|mv RUN/eval.jsonl e && mkdir RUN/eval.jsonl && R report --runs RUN --out t; s=$?; rmdir RUN/eval.jsonl; mv e RUN/eval.jsonl; exit $s
silent|2|mv RUN/summary.json sj && mkdir RUN/summary.json && R report --runs RUN --out t; s=$?; rmdir RUN/summary.json; mv sj RUN/summary.json; exit $s
silent|2|cp RUN/metrics.csv m && printf 'X' | dd of=RUN/metrics.csv bs=1 seek=40 conv=notrunc 2>/dev/null && R train --resume RUN --episodes 2; s=$?; cp m RUN/metrics.csv; rm m; exit $s
silent|2|cp RUN/eval.jsonl m && printf 'X' | dd of=RUN/eval.jsonl bs=1 seek=5 conv=notrunc 2>/dev/null && R train --resume RUN --episodes 2; s=$?; cp m RUN/eval.jsonl; rm m; exit $s
silent|2|mv RUN/checkpoint ck && cp RUN/model.safetensors m && printf 'X' | dd of=RUN/model.safetensors bs=1 seek=100 conv=notrunc 2>/dev/null && R eval --run RUN --episodes 1; s=$?; cp m RUN/model.safetensors; rm m; mv ck RUN/checkpoint; exit $s
silent|2|mv RUN/checkpoint ck && cp RUN/model.safetensors m && printf 'X' | dd of=RUN/model.safetensors bs=1 seek=100 conv=notrunc 2>/dev/null && R render --run RUN --out rr; s=$?; cp m RUN/model.safetensors; rm m; mv ck RUN/checkpoint; exit $s
residue|2|R train --set init_weights=missing.safetensors --episodes 1 --out r2
residue|2|R train --set init_weights=adir --episodes 1 --out r2
residue|2|R train --set init_weights=/dev/zero --episodes 1 --out r2
residue|2|R train --algo maddpg --set init_weights=RUN/model.safetensors --episodes 1 --out r2
residue|2|R train --set curriculum_episodes=5 --set curriculum_perception_start=1e9 --episodes 1 --out r2
residue|2|R train --config zero.toml --episodes 1 --out r2
residue|2|R train --resume RUN
residue|2|cp RUN/metrics.csv m && : > RUN/metrics.csv && R train --resume RUN --episodes 2; s=$?; cp m RUN/metrics.csv; rm m; exit $s
weak|2|R simulate --scenario zero.toml
weak|2|R train --scenario zero.toml --episodes 1 --out r2
weak|2|R train --seed 9223372036854775808 --out r2
weak|2|R simulate --seed 9223372036854775808
weak|2|R render --run RUN --seed 9223372036854775808 --out rr
EOF
)

mkdir -p "$(dirname "$OUT")"
{
  echo "# Bad-input corpus (issue 39)"
  echo
  echo "Generated by \`scripts/bad_input_corpus.sh\`: each case runs in a copy of a scratch directory that holds a"
  echo "finished one-episode IDQN run (RUN), a directory and fixture files; it passes when the status is the"
  echo "expected one (2: refused, 0: a closed pipe), no panic is printed, and no file there changed."
  echo
  echo "| class | command | status | passed | message |"
  echo "|---|---|---|---|---|"
} >"$OUT"
fails=0
total=0
while IFS='|' read -r class want cmd; do
  [[ -z $class ]] && continue
  total=$((total + 1))
  CASE=$WORK/case
  rm -rf "$CASE"
  cp -a "$FIX" "$CASE"
  before=$(cd "$CASE" && find . -path ./runs/*/lock -prune -o -type f -print0 | sort -z | xargs -0 sha1sum; find . | sort)
  line=${cmd//RUN/$RUN}
  line=${line//R /\"$BIN\" }
  (cd "$CASE" && timeout 120 bash -c "set -o pipefail; $line" >"$WORK/stdout" 2>"$WORK/stderr")
  status=$?
  after=$(cd "$CASE" && find . -path ./runs/*/lock -prune -o -type f -print0 | sort -z | xargs -0 sha1sum; find . | sort)
  msg=$(grep -m1 '^error' "$WORK/stderr" | cut -c1-160 | sed 's/|/\\|/g')
  ok=yes
  [[ $status == "$want" ]] || ok="no (status)"
  grep -q panicked "$WORK/stderr" && ok="no (panic)"
  [[ $before == "$after" ]] || ok="no (residue: $(diff <(echo "$before") <(echo "$after") | grep '^[<>]' | head -2 | tr '\n' ' ' | cut -c1-120))"
  [[ $ok == yes ]] || { fails=$((fails + 1)); echo "FAIL [$class] $cmd: $ok" >&2; cat "$WORK/stderr" | head -3 >&2; }
  shown=$(printf '%s' "$cmd" | sed 's/|/\\|/g')
  echo "| $class | \`$shown\` | $status | $ok | $msg |" >>"$OUT"
done <<<"$CASES"
echo >>"$OUT"
echo "$((total - fails)) of $total cases passed." >>"$OUT"
echo "$((total - fails)) of $total cases passed; wrote $OUT"
[[ $fails == 0 ]]
