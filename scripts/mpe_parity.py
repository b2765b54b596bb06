#!/usr/bin/env python3
"""Parity of roundup's `mpe-tag-v0` with the reference `mpe2` 1.1.1 `simple_tag`.

Steps mpe2 from a recorded initial state with recorded actions, writes one JSON trace per
case (initial positions/velocities, actions, and after every step: positions, velocities,
observations, rewards), then runs the Rust test that replays each trace on roundup's
physics core and compares (crates/env/tests/mpe_parity.rs).

    python3 -m venv /tmp/mpeenv && /tmp/mpeenv/bin/pip install mpe2==1.1.1
    /tmp/mpeenv/bin/python scripts/mpe_parity.py            # regenerate fixtures + compare
    /tmp/mpeenv/bin/python scripts/mpe_parity.py --out /tmp/traces   # fresh traces elsewhere

Cases cover several agent counts (not only 3/1/2), discrete and continuous actions, and
crowded starts that force many soft contacts.
"""
import argparse
import json
import os
import subprocess
import sys

import numpy as np
from mpe2 import simple_tag_v3

CASES = [
    # (adversaries, good, obstacles, continuous, crowded, seed)
    (3, 1, 2, False, False, 0),
    (3, 1, 2, True, False, 1),
    (3, 1, 2, False, True, 2),
    (6, 2, 2, False, True, 3),
    (6, 2, 2, True, True, 4),
    (2, 3, 1, True, True, 5),
    (8, 4, 3, False, True, 6),
    (1, 1, 0, True, False, 7),
]
STEPS = 25


def run_case(adv, good, obst, continuous, crowded, seed):
    env = simple_tag_v3.parallel_env(
        num_good=good, num_adversaries=adv, num_obstacles=obst,
        max_cycles=STEPS, continuous_actions=continuous,
    )
    env.reset(seed=seed)
    world = env.unwrapped.world
    rng = np.random.default_rng(1000 + seed)
    if crowded:
        # Pack everything into a small box so that soft contacts happen at every step.
        for a in world.agents:
            a.state.p_pos = rng.uniform(-0.35, 0.35, 2)
            a.state.p_vel = rng.uniform(-0.5, 0.5, 2)
        for lm in world.landmarks:
            lm.state.p_pos = rng.uniform(-0.3, 0.3, 2)
    trace = {
        "adversaries": adv, "good": good, "obstacles": obst, "continuous": continuous,
        "mpe2_version": "1.1.1",
        "agent_pos": [a.state.p_pos.tolist() for a in world.agents],
        "agent_vel": [a.state.p_vel.tolist() for a in world.agents],
        "landmark_pos": [lm.state.p_pos.tolist() for lm in world.landmarks],
        "steps": [],
    }
    names = env.possible_agents
    for t in range(STEPS):
        if continuous:
            acts = {n: rng.uniform(0, 1, 5).astype(np.float32) for n in names}
            logged = [[float(x) for x in acts[n]] for n in names]
        else:
            acts = {n: int(rng.integers(0, 5)) for n in names}
            logged = [acts[n] for n in names]
        obs, rew, term, trunc, _ = env.step(acts)
        trace["steps"].append({
            "actions": logged,
            "agent_pos": [a.state.p_pos.tolist() for a in world.agents],
            "agent_vel": [a.state.p_vel.tolist() for a in world.agents],
            "obs": [[float(x) for x in obs[n]] for n in names],
            "rewards": [float(rew[n]) for n in names],
            "truncated": bool(trunc[names[0]]),
        })
    env.close()
    return trace


def main():
    here = os.path.dirname(os.path.abspath(__file__))
    root = os.path.dirname(here)
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default=os.path.join(root, "crates/env/tests/fixtures/mpe_tag"))
    ap.add_argument("--no-check", action="store_true", help="only write traces")
    args = ap.parse_args()
    os.makedirs(args.out, exist_ok=True)
    for case in CASES:
        adv, good, obst, cont, crowded, seed = case
        name = f"tag_{adv}a{good}g{obst}o_{'cont' if cont else 'disc'}{'_crowded' if crowded else ''}.json"
        with open(os.path.join(args.out, name), "w") as f:
            json.dump(run_case(*case), f, separators=(",", ":"))
        print("wrote", name)
    if args.no_check:
        return 0
    env = dict(os.environ, MPE_PARITY_DIR=os.path.abspath(args.out))
    cmd = ["cargo", "test", "--release", "-p", "roundup-env", "--test", "mpe_parity", "--", "--nocapture"]
    print("running:", " ".join(cmd))
    return subprocess.call(cmd, cwd=root, env=env)


if __name__ == "__main__":
    sys.exit(main())
