#!/usr/bin/env python3
"""Side by side: env-steps per second of mpe2 1.1.1 `simple_tag` and roundup's `mpe-tag-v0`,
measured in one run on this machine, at 6/2/2 and 24/8/2 (adversaries/good/obstacles).

    python3 -m venv /tmp/mpeenv && /tmp/mpeenv/bin/pip install mpe2==1.1.1
    cargo build --release -p roundup
    /tmp/mpeenv/bin/python scripts/bench_mpe2.py [--seconds 5]

mpe2 is stepped through its parallel API with random discrete actions (one process, one
thread); roundup is measured with `roundup bench mpe-tag` (1024 environments), one thread
and all threads. Prints a Markdown table and one JSON line.
"""
import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np
from mpe2 import simple_tag_v3


def mpe2_rate(adv, good, obst, seconds):
    # mpe2 on one core; roundup's subprocess gets the original affinity back.
    allowed = os.sched_getaffinity(0)
    os.sched_setaffinity(0, {min(allowed)})
    try:
        return _mpe2_rate(adv, good, obst, seconds)
    finally:
        os.sched_setaffinity(0, allowed)


def _mpe2_rate(adv, good, obst, seconds):
    env = simple_tag_v3.parallel_env(num_good=good, num_adversaries=adv, num_obstacles=obst, max_cycles=25)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    names = env.possible_agents
    steps = 0
    t0 = time.process_time()
    while time.process_time() - t0 < seconds:
        acts = {n: int(rng.integers(0, 5)) for n in names}
        _, _, term, trunc, _ = env.step(acts)
        steps += 1
        if any(trunc.values()) or any(term.values()):
            env.reset()
    return steps / (time.process_time() - t0)


def roundup_rate(root, adv, good, obst, seconds):
    exe = os.path.join(root, "target", "release", "roundup")
    out = subprocess.check_output([exe, "bench", "mpe-tag", "--adversaries", str(adv), "--good", str(good),
                                   "--obstacles", str(obst), "--envs", "1024", "--seconds", str(seconds), "--json"], text=True)
    return json.loads(out.strip().splitlines()[-1])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=5.0)
    args = ap.parse_args()
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    rows = []
    print("| agents (adv/good/obst) | mpe2 env-steps/s | roundup 1 thread | roundup all threads | ratio (1 thread) |")
    print("|---|---|---|---|---|")
    for adv, good, obst in [(6, 2, 2), (24, 8, 2)]:
        m = mpe2_rate(adv, good, obst, args.seconds)
        r = roundup_rate(root, adv, good, obst, args.seconds)
        ratio = r["steps_per_s_1_thread"] / m
        rows.append({"adversaries": adv, "good": good, "obstacles": obst, "mpe2": m,
                     "roundup_1_thread": r["steps_per_s_1_thread"], "roundup_all": r["steps_per_s_all"], "ratio_1_thread": ratio})
        print(f"| {adv}/{good}/{obst} | {m:,.0f} | {r['steps_per_s_1_thread']:,.0f} | {r['steps_per_s_all']:,.0f} | {ratio:,.0f}x |")
    print(json.dumps({"bench": "mpe2_side_by_side", "rows": rows}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
