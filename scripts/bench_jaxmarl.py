#!/usr/bin/env python3
"""JaxMARL 0.2.0 `MPE_simple_tag_v3` on CPU: env-steps per second with B environments
stepped by one jit-compiled, vmapped step inside a `lax.scan` (compile time excluded),
random discrete actions, auto-reset as JaxMARL does.

    python3 -m venv /tmp/jaxenv && /tmp/jaxenv/bin/pip install jax jaxmarl
    taskset -c 1 /tmp/jaxenv/bin/python scripts/bench_jaxmarl.py --adversaries 6 --good 2 --obstacles 2 --envs 1024

Pin it with `taskset`: XLA's own flags do not keep it on one thread. Prints one JSON line.
"""
import argparse
import json
import time

import jax
import jax.numpy as jnp
import jaxmarl


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--adversaries", type=int, default=6)
    ap.add_argument("--good", type=int, default=2)
    ap.add_argument("--obstacles", type=int, default=2)
    ap.add_argument("--envs", type=int, default=1024)
    ap.add_argument("--steps", type=int, default=100, help="steps per compiled scan")
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args()
    env = jaxmarl.make("MPE_simple_tag_v3", num_good_agents=a.good, num_adversaries=a.adversaries, num_obs=a.obstacles)
    agents = env.agents

    def one_step(carry, _):
        key, state = carry
        key, k_act, k_step = jax.random.split(key, 3)
        ks = jax.random.split(k_act, len(agents))
        acts = {ag: jax.random.randint(ks[i], (a.envs,), 0, 5) for i, ag in enumerate(agents)}
        step_keys = jax.random.split(k_step, a.envs)
        _, state, rew, done, _ = jax.vmap(env.step)(step_keys, state, acts)
        return (key, state), rew[agents[0]].sum()

    @jax.jit
    def run(key, state):
        return jax.lax.scan(one_step, (key, state), None, length=a.steps)

    key = jax.random.PRNGKey(0)
    _, state = jax.vmap(env.reset)(jax.random.split(key, a.envs))
    (key, state), out = run(key, state)  # compile
    jax.block_until_ready(out)
    best = 0.0
    for _ in range(a.repeats):
        t0 = time.perf_counter()
        (key, state), out = run(key, state)
        jax.block_until_ready(out)
        best = max(best, a.steps * a.envs / (time.perf_counter() - t0))
    print(json.dumps({"bench": "jaxmarl_simple_tag", "jax": jax.__version__, "adversaries": a.adversaries,
                      "good": a.good, "obstacles": a.obstacles, "envs": a.envs, "steps_per_s": best}))


if __name__ == "__main__":
    main()
