#!/usr/bin/env bash
# Table 3, Fig. 15 and Fig. 16 of the paper from real runs (issue 9, part 2), as one
# resumable campaign: finished runs are skipped, killed ones resumed from their checkpoint
# (scripts/run_job.sh), LANES (2) jobs at a time, one thread each. Re-run it after an
# interruption; at the end it regenerates results/table3.{md,json,png} and the other tables
# (results/fig16.steps.png: mean steps by learner and scenario, Fig. 16).
#
#   scripts/reproduce.sh                 # everything below, in this order
#   PARTS="table3" scripts/reproduce.sh  # only some parts: table3 v0 scenarios learned regime long issue36
#                                        # (long: one VDN run of EPISODES_LONG = 10000 episodes;
#                                        # ablations: HCCL's ablations, 3 seeds, not in the default;
#                                        # table3_every2: Table 3 at one update per 2 steps for
#                                        # every learner, issue 37, not in the default;
#                                        # paper: every experiment of the paper at that rate,
#                                        # issue 37, results/paper.{md,json}, not in the default;
#                                        # issue36: HCCL per 4 steps on the current build beside
#                                        # Table 3's, results/issue36_hccl_every4.md, and one run
#                                        # at one update per step, not in the default)
#   DRY=1 scripts/reproduce.sh           # print the job list only
#   STATUS=1 scripts/reproduce.sh        # each job: recorded, running (episode, rate, end), stopped,
#                                        # carried or queued, and the lane-hours left (no build, no runs)
#   ALGOS="vdn hccl" scripts/reproduce.sh  # only these algorithms (all by default)
#   SEEDS="1 2" scripts/reproduce.sh     # only these seeds of each part
#   SEED_ORDER="2 3 4 0 1" scripts/reproduce.sh  # table3's seeds in this order (0 1 2 3 4)
#   REPORT_ONLY=1 scripts/reproduce.sh   # no build, no runs: only the tables from the records
#   NO_REPORT=1 scripts/reproduce.sh     # the runs and their records, no tables (a side campaign
#                                        # with its own RECORDS leaves results/*.md as they are)
#   PIN_LANES=0 scripts/reproduce.sh     # lanes not pinned (by default lane L runs on the L-th usable core)
#
# The campaign runs one frozen copy of the binary (runs/campaign/<version>/bin/roundup, REFRESH_BIN=1
# to replace it), so a rebuild while it goes does not mix builds.
#
# Every finished run's record (config, summary, evaluations, charts; no weights) is copied
# to results/campaign/<version>/<part>/<algo>/ (RECORDS to change it; <version> of SCENARIO,
# s2-simple-v4 by default; the v1, v2, v3 and v5 campaigns' records are in results/campaign/v1/ ...); commit
# it, and a later session
# on a fresh machine skips what is recorded there and runs only the rest. The tables are
# made from the records. A run still going when the machine goes is packed by
# scripts/carry.sh into results/campaign/carry/<version>/ (a few MB; commit it): the next
# session's campaign continues it from there, bit for bit.
# The whole script is one block, read before it runs: bash reads a script as it goes, so an
# edit during a campaign (hours) used to break the jobs already started (a syntax error at the
# old offset, the finished run left unrecorded).
{
set -euo pipefail
cd "$(dirname "$0")/.."
default_scenario=s2-simple-v4  # = roundup_env::registry::DEFAULT_SCENARIO (a CLI test checks it)
default_every=2  # = TrainConfig::default().train_every: runs at it carry no [train_every=…] label (a CLI test checks it)
scenario=${SCENARIO:-$default_scenario}
ver=${scenario##*-}  # v3: the reward version of the campaign (docs/env.md, reward versions)
root=${OUT:-runs/campaign/$ver}
episodes=${EPISODES:-2000}
parts=${PARTS:-"table3 v0 scenarios learned regime long"}
records=${RECORDS:-results/campaign/$ver}
# Unfinished runs packed to go on on the next machine (scripts/carry.sh; run_job.sh's CARRY).
carry=${CARRY_ROOT:-results/campaign/carry/$ver}
[ -z "${REPORT_ONLY:-}" ] || parts=""
if [ -z "${DRY:-}${REPORT_ONLY:-}${STATUS:-}" ]; then
  cargo build --release -q -p roundup || [ -x "$root/bin/roundup" ] || exit 1  # a broken work tree does not stop a campaign that has its binary
  mkdir -p "$root/bin"
  if [ ! -x "$root/bin/roundup" ] || [ -n "${REFRESH_BIN:-}" ]; then cp target/release/roundup "$root/bin/roundup"; fi
fi
# The update regime of each algorithm (spec A38: one update per step, 2-4 allowed for speed).
# From -v4 on, every learner of Table 3 makes one update per 4 steps (train_every = 4): the
# paper trains all methods with the same hyperparameters, and the regime checks showed 4 costs
# none of them anything measurable while HCCL at 1 would take hours a run (docs/learn.md, the
# `regime` part below keeps the earlier regimes beside it). Earlier versions (v0-v3, and the v5
# side campaign) keep the regimes they ran at: VDN, IDQN, QMIX at 1, MADDPG and NCC-VDN at 4,
# HCCL at 8, CommNet at 1 (v0-v3) or 4. The -v4 `scenarios` part ran before the change and
# keeps those regimes too until it is rerun (its records are under results/campaign/v4/).
# Every job names its rate: the built-in default moved from 1 to 2 (issue 37), and a job that
# relied on it would no longer be the run that was recorded.
regime() {  # ALGO [PART]
  local part=${2:-table3}
  [ "$part" = table3_every2 ] && { echo "--set train_every=2"; return; }  # issue 37, every learner
  case $ver in
    v[0-35]) ;;
    *) [ "$part" = scenarios ] || { echo "--set train_every=4"; return; } ;;
  esac
  case $1 in
    maddpg|ncc_vdn) echo "--set train_every=4" ;;
    commnet) case $ver in v[0-3]) echo "--set train_every=1" ;; *) echo "--set train_every=4" ;; esac ;;
    hccl) echo "--set train_every=8" ;;
    *) echo "--set train_every=1" ;;
  esac
}
jobs=()
add() {  # OUT_DIR ALGO SEED ARGS...
  if [ -n "${ALGOS:-}" ] && ! [[ " $ALGOS " == *" $2 "* ]]; then return; fi
  if [ -n "${SEEDS:-}" ] && ! [[ " $SEEDS " == *" $3 "* ]]; then return; fi
  jobs+=("$* --episodes $episodes")
}
learners="vdn idqn qmix commnet ncc_vdn maddpg hccl"  # Table 3's, in the campaign's order
for part in $parts; do
  case $part in
    long)
      jobs+=("$root/long/vdn vdn 0 --scenario $scenario --set train_every=1 --episodes ${EPISODES_LONG:-10000}") ;;
    table3)
      for seed in ${SEED_ORDER:-0 1 2 3 4}; do
        for algo in vdn hccl idqn qmix commnet ncc_vdn maddpg; do
          add "$root/table3/$algo" "$algo" "$seed" --scenario "$scenario" $(regime "$algo")
        done
      done ;;
    table3_every2)  # issue 37: Table 3 with every learner at one update per 2 steps
      for seed in ${SEED_ORDER:-0 1 2 3 4}; do
        for algo in vdn idqn qmix commnet ncc_vdn maddpg hccl; do
          add "$root/table3_every2/$algo" "$algo" "$seed" --scenario "$scenario" $(regime "$algo" table3_every2)
        done
      done ;;
    paper)  # issue 37: the paper's experiments on the -v4 family, every learner at one update per
      # PAPER_EVERY (2) steps: Table 3 (= part table3_every2), Table 4 / Fig. 17, Figs. 18, 19, 16,
      # the component ablations, S2-complex and S3. Records under $records/paper/ (Table 3's under
      # table3_every2/); the defaults' rows of Table 4 (alpha/beta = 0.2/0.8), Fig. 18 (cognition)
      # and Fig. 19 (with opponent reasoning) are Table 3's HCCL runs. results/paper.{md,json}.
      # The queue runs seeds 0-2 of everything first (every reading of the paper at 3 seeds),
      # then seeds 3-4 of the 5-seed experiments: a half-done campaign has readings, not one
      # experiment at 5 seeds and another at none.
      pe="--set train_every=${PAPER_EVERY:-2}"
      for seed in ${SEED_ORDER:-0 1 2 3 4}; do
        for algo in $learners; do
          add "$root/table3_every2/$algo" "$algo" "$seed" --scenario "$scenario" $pe
        done
      done
      other_scenario() {  # SCENARIO SEED ALGO...: S2-complex or S3 (also Fig. 16's scripted rows)
        local s=$1 seed=$2 algo; shift 2
        for algo in "$@"; do add "$root/paper/$s/$algo" "$algo" "$seed" --scenario "$s" $pe; done
      }
      five_seed_experiments() {  # SEED: Table 4, Figs. 18, 19 and 16 (HCCL and VDN)
        local seed=$1 w tag algo
        for w in 0.8:0.2 0.5:0.5; do  # alpha = reward.w_round, beta = reward.w_succ
          tag=w$(echo "${w%%:*}_${w#*:}" | tr -d .)
          add "$root/paper/table4/$tag" hccl "$seed" --scenario "$scenario" $pe --scenario-set "id=$scenario-$tag" \
            --scenario-set "reward.w_round=${w%%:*}" --scenario-set "reward.w_succ=${w#*:}"
        done
        add "$root/paper/fig18/nearest" hccl "$seed" --scenario "$scenario" $pe --set hccl.assignment=nearest
        add "$root/paper/fig19/no_opponent" hccl "$seed" --scenario "$scenario" $pe --set hccl.opponent_reasoning=false
        for algo in vdn hccl; do  # Fig. 16: learned targets on S2-simple (scripted ones: S2-complex, S3 below)
          add "$root/paper/fig16/learned/$algo" "$algo" "$seed" --scenario "$scenario" $pe --targets learned
        done
      }
      for seed in 0 1 2; do five_seed_experiments "$seed"; done
      for seed in 0 1 2; do other_scenario "s2-complex-$ver" "$seed" $learners; done  # every learner, 3 seeds
      for seed in 0 1 2; do
        for ab in no_hard:hccl.hard_attention=false no_soft:hccl.soft_attention=false \
                  no_scd:hccl.lambda_scd=0 no_tcd:hccl.lambda_tcd=0 no_gcd:hccl.lambda_gcd=0; do
          add "$root/paper/ablations/${ab%%:*}" hccl "$seed" --scenario "$scenario" $pe --set "${ab#*:}"
        done
      done
      for seed in 3 4; do
        five_seed_experiments "$seed"
        other_scenario "s2-complex-$ver" "$seed" vdn hccl  # Fig. 16's scripted rows at 5 seeds
      done
      # S3 last: HCCL's update at S3's 9 UAVs costs 2.1x S2's (`roundup bench update --algo hccl
      # --scenario s3-simple-v4`), so a run there can outlast a session, whose runs/ may not be
      # kept; the jobs that fit come first.
      for seed in 0 1 2; do other_scenario "s3-simple-$ver" "$seed" $learners; done
      for seed in 3 4; do other_scenario "s3-simple-$ver" "$seed" vdn hccl; done ;;
    v0)
      for seed in 0 1 2; do
        for algo in vdn hccl; do
          add "$root/v0/$algo" "$algo" "$seed" --scenario s2-simple-v0 $(regime "$algo")
        done
      done ;;
    scenarios)
      for s in "s2-complex-$ver" "s3-simple-$ver"; do
        for seed in 0 1 2; do
          for algo in vdn hccl; do
            add "$root/$s/$algo" "$algo" "$seed" --scenario "$s" $(regime "$algo" scenarios)
          done
        done
      done ;;
    learned)  # Fig. 16's "learned strategy": targets co-trained by their own MADDPG actors
      for seed in 0 1 2; do
        for algo in vdn hccl; do
          add "$root/learned/$algo" "$algo" "$seed" --scenario "$scenario" --targets learned $(regime "$algo")
        done
      done ;;
    ablations)  # issue 9: which part of HCCL helps, on the default reward, 3 seeds each
      for ab in no_opponent:hccl.opponent_reasoning=false no_hard:hccl.hard_attention=false \
                no_soft:hccl.soft_attention=false no_scd:hccl.lambda_scd=0 \
                no_tcd:hccl.lambda_tcd=0 no_gcd:hccl.lambda_gcd=0; do
        for seed in 0 1 2; do
          add "$root/ablations/${ab%%:*}" hccl "$seed" --scenario "$scenario" $(regime hccl) --set "${ab#*:}"
        done
      done ;;
    regime)
      if [ -n "$(regime vdn)" ]; then  # the uniform regime: the earlier ones beside it, 5 seeds
        for seed in 0 1 2 3 4; do
          for algo in vdn idqn qmix; do add "$root/regime/${algo}_every1" "$algo" "$seed" --scenario "$scenario" --set train_every=1; done
          add "$root/regime/hccl_every8" hccl "$seed" --scenario "$scenario" --set train_every=8
        done
      fi
      for seed in 0 1 2; do add "$root/regime/vdn_every8" vdn "$seed" --scenario "$scenario" --set train_every=8; done
      for seed in 0 1; do add "$root/regime/hccl_every2" hccl "$seed" --scenario "$scenario" --set train_every=2; done
      # CommNet at 4 (8x VDN's cost per update at 1): paired with Table 3's CommNet at 1.
      if [ -z "$(regime commnet)" ]; then  # where the campaign runs CommNet at 1
        for seed in 0 1 2; do add "$root/regime/commnet_every4" commnet "$seed" --scenario "$scenario" --set train_every=4; done
      fi ;;
    issue36)  # issue 36's checks of a faster HCCL update on the build that has it: HCCL at one
      # update per 4 steps, 5 seeds, beside Table 3's per-4 runs (item 4: what is learnt does
      # not change), and one run at one update per step (item 3: its wall-clock)
      for seed in ${SEED_ORDER:-0 1 2 3 4}; do
        add "$root/issue36/hccl_every4" hccl "$seed" --scenario "$scenario" --set train_every=4
      done
      add "$root/issue36/hccl_every1" hccl 0 --scenario "$scenario" --set train_every=1 ;;
    *) echo "unknown part $part (table3 v0 scenarios learned regime long ablations table3_every2 paper issue36)"; exit 2 ;;
  esac
done
echo "${#jobs[@]} jobs, ${LANES:-2} at a time, into $root"
if [ -n "${DRY:-}" ]; then printf '  %s\n' "${jobs[@]}"; exit 0; fi
if [ -n "${STATUS:-}" ]; then  # where each job stands, and the time left (reads only)
  printf '%s\n' "${jobs[@]}" | python3 scripts/campaign_status.py "$root" "$records" "$carry" "${LANES:-2}"; exit
fi
# Each lane's jobs run on a core of their own (PIN_LANES=0: wherever the scheduler puts them):
# lane L (xargs' slot) takes the L-th core this script may use. Two one-thread jobs left to
# the scheduler can be put on one core side by side.
lane_cores=$(python3 -c 'import os; print(" ".join(map(str, sorted(os.sched_getaffinity(0)))))')
[ "${PIN_LANES:-1}" = 1 ] && [ "$(wc -w <<< "$lane_cores")" -ge "${LANES:-2}" ] || lane_cores=""
export LANE_CORES=$lane_cores
printf '%s\n' "${jobs[@]}" | xargs -r -P "${LANES:-2}" --process-slot-var=LANE -L 1 bash -c '
  out=$0 algo=$1 seed=$2; shift 2
  pin=(); [ -z "$LANE_CORES" ] || pin=(taskset -c "$(cut -d" " -f$((LANE + 1)) <<< "$LANE_CORES")")
  ARCHIVE='"$records"'/${out#'"$root"'/} CARRY='"$carry"'/${out#'"$root"'/} "${pin[@]}" scripts/run_job.sh '"$root"'/bin/roundup "$out" "$algo" "$seed" "$@"
' | { k=0; while IFS= read -r line; do case $line in done*|skip*|FAILED*) k=$((k+1));; esac; printf '[%d/%d] %s\n' "$k" "${#jobs[@]}" "$line"; done; }
[ -z "${NO_REPORT:-}" ] || exit 0
# The tables come from the records with the current build (its report has the newest
# tables and figures); the frozen campaign binary only where there is none.
bin=target/release/roundup; [ -x "$bin" ] || bin=$root/bin/roundup
report() {  # RECORDS_DIR OUT_PREFIX [report args...]
  local d=$1 out=$2; shift 2
  [ -d "$d" ] && "$bin" report --runs "$d"/* --out "$out" "$@" || true
}
# Every learner beside HCCL, paired by seed (the seeds both have).
label() {  # ALGO [PART]: the report's label of ALGO's runs in the campaign's regime
  local r; r=$(regime "$1" "${2:-table3}" | sed 's/--set //')
  if [ -n "$r" ] && [ "$r" != "train_every=$default_every" ]; then echo "$1 [$r]"; else echo "$1"; fi
}
hccl=$(label hccl)
mkdir -p results
# The default version's tables are results/table3.* etc.; another version's carry its suffix.
sfx=""; [ "$ver" = "${default_scenario##*-}" ] || sfx="_$ver"
has_hccl() { ls "$1"/hccl/*/summary.json >/dev/null 2>&1; }
# Table 3 and the scenario tables pair every learner with HCCL by seed, where HCCL has runs.
report_paired() {  # RECORDS_DIR OUT_PREFIX [PART]
  if has_hccl "$1"; then report "$1" "$2" --paired-with "$(label hccl "${3:-table3}")"; else report "$1" "$2"; fi
}
report_paired "$records/table3" "results/table3$sfx"
report_paired "$records/table3_every2" "results/table3_every2$sfx" table3_every2
report "$records/v0" "results/table3_v0$sfx"
# The paper's experiments side by side with the paper's figures (issue 37): results/paper.{md,json}.
[ -d "$records/paper" ] || [ -d "$records/table3_every2" ] && python3 scripts/paper.py "$records" "$scenario" || true
# Their curves with 95 % bands (Fig. 17: Table 4's reward weights; Figs. 18, 19; the ablations)
# beside Table 3's HCCL runs (the defaults), paired by seed, and Fig. 16's mean steps.
paper_fig() {  # OUT_PREFIX PAIRED_LABEL ('' for none) RECORD_DIR...: the directories with runs
  local out=$1 with=$2 ds=() d paired=() need=1; shift 2
  for d in "$@"; do ls "$d"/*/summary.json >/dev/null 2>&1 && ds+=("$d"); done
  # A comparison needs the reference and one more group.
  [ -z "$with" ] || { paired=(--paired-with "$with"); need=2; }
  [ ${#ds[@]} -ge $need ] || return 0
  "$bin" report --runs "${ds[@]}" --out "$out" "${paired[@]}" || true
}
t3=$records/table3_every2 pp=$records/paper
paper_fig "results/paper_fig17$sfx" "hccl on $scenario" "$t3/hccl" "$pp/table4/w08_02" "$pp/table4/w05_05"
paper_fig "results/paper_fig18$sfx" hccl "$t3/hccl" "$pp/fig18/nearest"
paper_fig "results/paper_fig19$sfx" hccl "$t3/hccl" "$pp/fig19/no_opponent"
paper_fig "results/paper_ablations$sfx" hccl "$t3/hccl" "$pp"/ablations/*
fig16_dirs=()  # Fig. 16's scripted rows: every learner on the three scenarios
for s in "$t3" "$pp/s2-complex-$ver" "$pp/s3-simple-$ver"; do
  for algo in $learners; do fig16_dirs+=("$s/$algo"); done
done
paper_fig "results/paper_fig16$sfx" "" "${fig16_dirs[@]}"
paper_fig "results/paper_fig16_learned$sfx" "" "$pp/fig16/learned/vdn" "$pp/fig16/learned/hccl"
report_paired "$records/s2-complex-$ver" "results/table3_s2_complex$sfx" scenarios
report_paired "$records/s3-simple-$ver" "results/table3_s3$sfx" scenarios
# The regime checks: each cheaper regime beside the same learner's Table 3 runs, paired by seed.
regime_check() {  # CHECK ALGO LABEL_OF_THE_CAMPAIGN_REGIME
  [ -d "$records/regime/$1" ] && [ -d "$records/table3/$2" ] || return 0
  "$bin" report --runs "$records/regime/$1" "$records/table3/$2" --out "results/regime_$1$sfx" --paired-with "$3" || true
}
for check in vdn_every1 idqn_every1 qmix_every1 hccl_every8 hccl_every2 vdn_every8 commnet_every4; do
  regime_check "$check" "${check%_every*}" "$(label "${check%_every*}")"
done
report "$records/long" "results/long_run$sfx"
# Issue 36's check: HCCL per 4 steps on the faster build beside Table 3's runs, paired by seed.
if [ -d "$records/issue36/hccl_every4" ] && [ -d "$records/table3/hccl" ]; then
  "$bin" report --runs "table3=$records/table3/hccl" "issue36=$records/issue36/hccl_every4" \
    --out "results/issue36_hccl_every4$sfx" --paired-with "hccl [train_every=4, @table3]" || true
fi
# HCCL's ablations beside the full method's Table 3 runs.
if [ -d "$records/ablations" ]; then
  full=() paired=(); has_hccl "$records/table3" && full=("$records/table3/hccl") paired=(--paired-with "$hccl")
  "$bin" report --runs "$records/ablations"/* "${full[@]}" --out "results/hccl_ablations_$ver" "${paired[@]}" || true
fi
# Fig. 16: mean steps of VDN and HCCL (and every Table 3 learner) on each scenario.
fig16=()
for d in "$records/table3" "$records/s2-complex-$ver" "$records/s3-simple-$ver" "$records/learned"; do [ -d "$d" ] && fig16+=("$d"/*); done
[ ${#fig16[@]} -eq 0 ] || "$bin" report --runs "${fig16[@]}" --out "results/fig16$sfx" || true
exit
}
