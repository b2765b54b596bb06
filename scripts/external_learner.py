#!/usr/bin/env python3
"""An outside learner on our scenarios (issue 12, part 3): Stable-Baselines3's PPO with one
policy shared by all UAVs (parameter sharing through SuperSuit, the PettingZoo tutorial's
recipe), trained on a roundup scenario through the `roundup` wheel for the budget of our
runs, then evaluated greedily on the 200 evaluation episodes our learners are evaluated on.

    .venv/bin/pip install torch stable-baselines3 supersuit
    .venv/bin/python scripts/external_learner.py --scenario s2-simple-v0 --episodes 2000 --seed 0

Budget: `--episodes` × `max_steps` environment steps (2000 × 200 = 400 000: what a
2000-episode run of ours may take at most; ours end sooner when they succeed), i.e. six times
as many agent-steps. Prints one JSON line (and appends it to --out if given).
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

import roundup

# The learners' evaluation seeds: episode e resets from mix_seed(EVAL_SEED, e)
# (crates/learn/src/eval.rs), the same for every run and algorithm.
EVAL_SEED = 0x00E7_A15E_ED00_0001


def evaluate(model, scenario, episodes, overrides):
    env = roundup.parallel_env(scenario, overrides=overrides)
    wins, steps, captured = 0, 0, 0
    for e in range(episodes):
        obs, _ = env.reset(seed=roundup.mix_seed(EVAL_SEED, e))
        t = 0
        while env.agents:
            batch = np.stack([obs[a] for a in env.agents])
            act, _ = model.predict(batch, deterministic=True)
            obs, _, term, _, infos = env.step(dict(zip(env.agents, act)))
            t += 1
        first = env.possible_agents[0]
        captured += infos[first]["captured"]
        if term[first]:
            wins += 1
            steps += t
    return {
        "success_rate": wins / episodes,
        "mean_steps": steps / wins if wins else None,
        "mean_captured": captured / episodes,
    }


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scenario", default="s2-simple-v0")
    p.add_argument("--episodes", type=int, default=2000, help="budget in episodes of max_steps steps")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--envs", type=int, default=4, help="parallel copies of the scenario in the rollout")
    p.add_argument("--eval-episodes", type=int, default=200)
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="scenario overrides")
    p.add_argument("--out", default=None, help="append the result line to this JSONL file")
    args = p.parse_args(argv)

    import supersuit as ss
    import torch
    from stable_baselines3 import PPO

    torch.set_num_threads(1)
    overrides = dict(kv.split("=", 1) for kv in args.set)
    env = roundup.parallel_env(args.scenario, overrides=overrides)
    max_steps = env.max_steps
    n_agents = len(env.possible_agents)
    vec = ss.pettingzoo_env_to_vec_env_v1(env)
    vec = ss.concat_vec_envs_v1(vec, args.envs, num_cpus=1, base_class="stable_baselines3")
    budget_env_steps = args.episodes * max_steps
    total_timesteps = budget_env_steps * n_agents
    # SB3's PPO defaults except: a rollout of one episode length per copy, minibatches of
    # one episode's agent-steps, and a small entropy bonus (as MAPPO uses on MPE tasks).
    from stable_baselines3.common.utils import set_random_seed

    # SuperSuit's ConcatVecEnv has no `seed()` (SB3 2.x calls it when given `seed=`): seed
    # torch/numpy/random here, and the environments by one seeded reset (copy i from seed + i;
    # every later reset of a copy draws from the generator that reset seeded).
    set_random_seed(args.seed)
    vec.venv.reset(seed=args.seed)
    vec.venv.seed = lambda seed=None: None
    model = PPO(
        "MlpPolicy",
        vec,
        n_steps=max_steps,
        batch_size=max_steps * n_agents,
        ent_coef=0.01,
        device="cpu",
        verbose=0,
    )
    t0 = time.time()
    model.learn(total_timesteps=total_timesteps)
    train_s = time.time() - t0
    ev = evaluate(model, args.scenario, args.eval_episodes, overrides)
    result = {
        "learner": f"stable-baselines3 {__import__('stable_baselines3').__version__} PPO, shared policy (SuperSuit)",
        "scenario": env.scenario_id,
        "seed": args.seed,
        "budget_episodes": args.episodes,
        "env_steps": budget_env_steps,
        "agent_steps": total_timesteps,
        "eval_episodes": args.eval_episodes,
        **ev,
        "train_s": round(train_s, 1),
    }
    line = json.dumps(result)
    print(line)
    if args.out:
        with open(args.out, "a") as f:
            f.write(line + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
