#!/usr/bin/env bash
# The learnability study of issue 9 (results/learnability.md): VDN (or ALGO) on variants of
# s2-simple, EPISODES (2000) episodes unless a variant names its own (--episodes N), seeds
# SEEDS ("0 1"), LANES (1) runs at a time, one thread each, into runs/learnability/<variant>/<algo>/. Finished runs are skipped, killed
# ones resumed (scripts/run_job.sh). ONLY="v1 v1_enclose10" picks variants by name;
# EXTRA="name|train args;..." adds variants.
# Each finished run's record (no weights) goes to results/learnability/<variant>/<algo>/
# (scripts/run_job.sh, ARCHIVE), so a fresh machine skips what is committed there.
# Then:  roundup report --runs results/learnability/*/* --out results/learnability_records
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -q -p roundup || [ -x "${OUT:-runs/learnability}/bin/roundup" ] || exit 1  # a broken work tree does not stop a campaign that has its binary
algo=${ALGO:-vdn}
episodes=${EPISODES:-2000}
seeds=${SEEDS:-"0 1"}
root=${OUT:-runs/learnability}
# The study's variants are measured against the old defaults (no curriculum) unless they
# name it; configs/algo/vdn.toml now turns the curriculum on.
base="--set curriculum_episodes=0"
static="--scenario-set target.max_speed=0.01 --scenario-set target.accel=0.01"
wander="--scenario-set target.perception_range=0.01"
variants=(
  "v0|--scenario s2-simple-v0 $base"
  "v1|--scenario s2-simple-v1 $base"
  "v0_static|--scenario s2-simple-v0 $static --scenario-set id=s2-simple-v0-static $base"
  "v1_static|--scenario s2-simple-v1 $static --scenario-set id=s2-simple-v1-static $base"
  "v0_wander|--scenario s2-simple-v0 $wander --scenario-set id=s2-simple-v0-wander $base"
  "v1_wander|--scenario s2-simple-v1 $wander --scenario-set id=s2-simple-v1-wander $base"
  "v1_enclose10|--scenario s2-simple-v1 --scenario-set reward.enclose_weight=10 --scenario-set id=s2-simple-v1-enclose10 $base"
  "v1_curriculum1000|--scenario s2-simple-v1 --set curriculum_episodes=1000"
  "v1_gamma99|--scenario s2-simple-v1 --set gamma=0.99 $base"
  "v1_teacher4|--scenario s2-simple-v1 --set teacher_every=4 $base"
  "v1c_repeat4|--scenario s2-simple-v1 --set action_repeat=4"
  "v1c_repeat2|--scenario s2-simple-v1 --set action_repeat=2"
  "v1c_succ100|--scenario s2-simple-v1 --scenario-set reward.success_bonus=100 --scenario-set id=s2-simple-v1-succ100"
  "v1c_round3|--scenario s2-simple-v1 --scenario-set reward.round_min_uavs=3 --scenario-set id=s2-simple-v1-round3"
  "v1_noround|--scenario s2-simple-v1 --scenario-set reward.w_round=0 --scenario-set id=s2-simple-v1-noround $base"
  "v1c_nstep5|--scenario s2-simple-v1 --set n_step=5"
  "v1c_nstep10|--scenario s2-simple-v1 --set n_step=10"
  "v1c_g99_nstep10|--scenario s2-simple-v1 --set gamma=0.99 --set n_step=10"
  "v1c_ring1|--scenario s2-simple-v1 --scenario-set reward.round_ring_radius=1.0 --scenario-set id=s2-simple-v1-ring1"
  "v1c_ring15|--scenario s2-simple-v1 --scenario-set reward.round_ring_radius=1.5 --scenario-set id=s2-simple-v1-ring15"
  "v1c_lr3e4|--scenario s2-simple-v1 --set lr=0.0003"
  "v1c_succ400|--scenario s2-simple-v1 --scenario-set reward.success_bonus=400 --scenario-set id=s2-simple-v1-succ400"
  "v1c_repeat4_succ100|--scenario s2-simple-v1 --set action_repeat=4 --scenario-set reward.success_bonus=100 --scenario-set id=s2-simple-v1-succ100"
  "v1c_curr1800|--scenario s2-simple-v1 --set curriculum_episodes=1800"
  "v1c_guide1500|--scenario s2-simple-v1 --set guide_episodes=1500 --set guide_steps=150"
  "v1c_bcinit|--scenario s2-simple-v1 --set init_weights=runs/learnability/bc/bc_s{seed}.safetensors --set eps_start=0.05 --set curriculum_episodes=0"
  "v1c_nocross|--scenario s2-simple-v1 --scenario-set reward.boundary_scale=0 --scenario-set id=s2-simple-v1-nocross"
  "v1c_nocross_succ100|--scenario s2-simple-v1 --scenario-set reward.boundary_scale=0 --scenario-set reward.success_bonus=100 --scenario-set id=s2-simple-v1-nocross-succ100"
  "v1c_bcinit_nocross|--scenario s2-simple-v1 --scenario-set reward.boundary_scale=0 --scenario-set id=s2-simple-v1-nocross --set init_weights=runs/learnability/bc/bc_s{seed}.safetensors --set eps_start=0.05 --set curriculum_episodes=0"
  "v2_repeat4|--scenario s2-simple-v2 --set action_repeat=4"
  "v2_lr3e4|--scenario s2-simple-v2 --set lr=0.0003"
  "v2_guide1500|--scenario s2-simple-v2 --set guide_episodes=1500 --set guide_steps=150"
  "v2_wall05|--scenario s2-simple-v2 --scenario-set reward.round_wall_margin=0.05 --scenario-set id=s2-simple-v2-wall05"
  "v2_hccl_wall05|--scenario s2-simple-v2 --scenario-set reward.round_wall_margin=0.05 --scenario-set id=s2-simple-v2-wall05 --set train_every=8"
  "v3_pin1|--scenario s2-simple-v3 --scenario-set reward.pin_penalty=1 --scenario-set id=s2-simple-v3-pin1"
  "v3_pin1_reach75|--scenario s2-simple-v3 --scenario-set reward.pin_penalty=1 --scenario-set reward.pin_reach=0.75 --scenario-set id=s2-simple-v3-pin1-reach75"
  "v3_hccl_guide1500|--scenario s2-simple-v3 --set guide_episodes=1500 --set guide_steps=150 --set train_every=8"
  "v3_hccl_pin1|--scenario s2-simple-v3 --scenario-set reward.pin_penalty=1 --scenario-set id=s2-simple-v3-pin1 --set train_every=8"
  "v3_hccl_pin1_reach75|--scenario s2-simple-v3 --scenario-set reward.pin_penalty=1 --scenario-set reward.pin_reach=0.75 --scenario-set id=s2-simple-v3-pin1-reach75 --set train_every=8"
  "v4_hccl_pin2|--scenario s2-simple-v4 --scenario-set reward.pin_penalty=2 --scenario-set id=s2-simple-v4-pin2 --set train_every=8"
  "v4_maddpg_pin2|--scenario s2-simple-v4 --scenario-set reward.pin_penalty=2 --scenario-set id=s2-simple-v4-pin2 --set train_every=4"
  "v4_maddpg_linear2|--scenario s2-simple-v4 --scenario-set reward.pin_profile=linear --scenario-set reward.pin_penalty=2 --scenario-set id=s2-simple-v4-linear2 --set train_every=4"
  "v4_hccl_linear2|--scenario s2-simple-v4 --scenario-set reward.pin_profile=linear --scenario-set reward.pin_penalty=2 --scenario-set id=s2-simple-v4-linear2 --set train_every=8"
  "v4_every4|--scenario s2-simple-v4 --set train_every=4"
  "v4_every4_noclip|--scenario s2-simple-v4 --set train_every=4 --set grad_clip=1000000"
  "v4_every4_batch256|--scenario s2-simple-v4 --set train_every=4 --set batch_size=256"
  "v4_every4_nstep3|--scenario s2-simple-v4 --set train_every=4 --set n_step=3"
  "v4_every4_long|--scenario s2-simple-v4 --set train_every=4 --episodes 4000"
  "v4_every4_eps500|--scenario s2-simple-v4 --set train_every=4 --set eps_episodes=500"
  "v4_every4_curr500|--scenario s2-simple-v4 --set train_every=4 --set curriculum_episodes=500"
  "v4_every4_eps500_curr500|--scenario s2-simple-v4 --set train_every=4 --set eps_episodes=500 --set curriculum_episodes=500"
  "v4_every4_lr2e3|--scenario s2-simple-v4 --set train_every=4 --set lr=0.002"
  "v3_hccl_rec1|--scenario s2-simple-v3 --set hccl.lambda_rec=1 --set train_every=8"
  "v3_hccl_rec1_cons1e3|--scenario s2-simple-v3 --set hccl.lambda_rec=1 --set hccl.lambda_scd=0.001 --set hccl.lambda_tcd=0.001 --set train_every=8 --set hccl.grad_terms_every=500"
  "v3_hccl_renorm|--scenario s2-simple-v3 --set hccl.renormalise_messages=true --set train_every=8"
  "v3_hccl_gamma95|--scenario s2-simple-v3 --set gamma=0.95 --set train_every=8"
  "v3_hccl_curr500|--scenario s2-simple-v3 --set curriculum_episodes=500 --set train_every=8"
  "v3_hccl_wallshape4|--scenario s2-simple-v3 --scenario-set reward.wall_shaping_weight=4 --scenario-set id=s2-simple-v3-wallshape4 --set train_every=8"
  "v3_hccl_unpin2000|--scenario s2-simple-v3 --set unpin_episodes=2000 --set train_every=8"
  "v3_hccl_call10|--scenario s2-simple-v3 --scenario-set uav.backoff_call_steps=10 --scenario-set id=s2-simple-v3-call10 --set train_every=8"
  "v3_call10|--scenario s2-simple-v3 --scenario-set uav.backoff_call_steps=10 --scenario-set id=s2-simple-v3-call10"
  "v3|--scenario s2-simple-v3"
  "v3_every4|--scenario s2-simple-v3 --set train_every=4"
  "v3_every8|--scenario s2-simple-v3 --set train_every=8"
  "v3_every4_pin1_reach75|--scenario s2-simple-v3 --scenario-set reward.pin_penalty=1 --scenario-set reward.pin_reach=0.75 --scenario-set id=s2-simple-v3-pin1-reach75 --set train_every=4"
  "v3_idqn|--scenario s2-simple-v3"
  "v3_idqn_team|--scenario s2-simple-v3 --set team_reward=true"
  "v3_idqn_team05|--scenario s2-simple-v3 --set team_reward=0.5"
  "v3_hccl_team|--scenario s2-simple-v3 --set train_every=8 --set team_reward=true"
  "v3_hccl_team05|--scenario s2-simple-v3 --set train_every=8 --set team_reward=0.5"
  "v1c_succ100_nstep10|--scenario s2-simple-v1 --scenario-set reward.success_bonus=100 --scenario-set id=s2-simple-v1-succ100 --set n_step=10"
)
# EXTRA="name|args;name2|args2" adds variants without editing this file.
if [ -n "${EXTRA:-}" ]; then IFS=';' read -r -a extra <<< "$EXTRA"; variants+=("${extra[@]}"); fi
# The study runs on one frozen copy of the binary, so a rebuild during it changes nothing.
mkdir -p "$root/bin"
[ -x "$root/bin/roundup" ] && [ -z "${REFRESH_BIN:-}" ] || cp target/release/roundup "$root/bin/roundup"
jobs=()
for v in "${variants[@]}"; do
  name=${v%%|*}; args=${v#*|}
  if [ -n "${ONLY:-}" ] && ! [[ " $ONLY " == *" $name "* ]]; then continue; fi
  # A variant that names its own training length keeps it; the others train EPISODES.
  case " $args " in *" --episodes "*) ;; *) args="--episodes $episodes $args" ;; esac
  for s in $seeds; do jobs+=("$name $s $args"); done
done
# Warm starts from behaviour cloning (`{seed}` in a variant's arguments is the run's seed):
# the cloned policy of each seed, `roundup imitate` (100 heuristic episodes, 4000 steps).
for j in "${jobs[@]}"; do
  case $j in *bc_s\{seed\}*)
    s=${j#* }; s=${s%% *}; f=$root/bc/bc_s$s.safetensors
    [ -f "$f" ] || { mkdir -p "$root/bc"; "$root/bin/roundup" imitate --dagger-iters 0 --seed "$s" --save-model "$f" >"$root/bc/bc_s$s.log"; } ;;
  esac
done
printf '%s\n' "${jobs[@]}" | xargs -P "${LANES:-1}" -L 1 bash -c '
  name=$0 seed=$1; shift 1
  set -- "${@//\{seed\}/$seed}"
  ARCHIVE=results/learnability/"$name"/'"$algo"' scripts/run_job.sh '"$root"'/bin/roundup '"$root"'/"$name"/'"$algo"' '"$algo"' "$seed" "$@"
'
