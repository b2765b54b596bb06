#!/usr/bin/env python3
"""A grid of `roundup train` runs (algorithms × seeds × scenario overrides) as Ray Tune trials.

Each trial is one `scripts/run_job.sh` job: a finished run is skipped, a killed one resumed
from its checkpoint, so a preempted trial (or a re-run of the whole sweep) loses nothing
that was saved. The results are the run directories under --out; the table is made by
`roundup report`, as for every other campaign (--report PREFIX does it at the end).

    # this machine: Ray in local mode with two workers
    scripts/sweep_ray.py --algos vdn idqn --seeds 0 1 --episodes 2000 --workers 2 \\
        --grid target.max_speed=1.0,1.3 --report results/ray_sweep
    # a Ray cluster: start it (`ray start --head` on one node, `ray start --address=HEAD:6379`
    # on the others), then point the script at it; every node needs the repository (same
    # path) and the binary, and --out on storage all nodes share:
    RAY_ADDRESS=HEAD:6379 scripts/sweep_ray.py --algos vdn hccl --seeds 0 1 2 3 4 --out /shared/runs/sweep

Needs `ray[tune]` (pip install "ray[tune]"); the binary is target/release/roundup unless
--bin says otherwise.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--algos", nargs="+", default=["vdn"], help="algorithms (roundup train --algo)")
    p.add_argument("--seeds", nargs="+", type=int, default=[0], help="master seeds")
    p.add_argument("--episodes", type=int, default=2000, help="training episodes per run")
    p.add_argument("--scenario", default="s2-simple-v1", help="scenario id or .toml path")
    p.add_argument("--grid", nargs="*", default=[], metavar="KEY=V1,V2",
                   help="scenario overrides to sweep, each KEY=comma-separated values (crossed)")
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", dest="train_set",
                   help="training config overrides applied to every trial")
    p.add_argument("--out", default=str(ROOT / "runs" / "ray_sweep"), help="root of the run directories")
    p.add_argument("--bin", default=str(ROOT / "target" / "release" / "roundup"), help="the roundup binary")
    p.add_argument("--workers", type=int, default=2, help="local mode: CPUs for Ray (one trial per CPU)")
    p.add_argument("--report", default=None, metavar="PREFIX", help="run `roundup report` into PREFIX.{md,json,png} at the end")
    return p.parse_args(argv)


def grid_points(grid):
    """[(name, [key=value, ...]), ...] of the crossed overrides (one empty point if none)."""
    axes = []
    for g in grid:
        key, _, values = g.partition("=")
        if not key or not values:
            raise SystemExit(f"--grid {g!r}: expected KEY=V1,V2")
        axes.append([(key, v) for v in values.split(",")])
    points = []
    for combo in itertools.product(*axes) if axes else [()]:
        name = "_".join(f"{k.split('.')[-1]}{v}" for k, v in combo) or "base"
        points.append((name, [f"{k}={v}" for k, v in combo]))
    return points


def trial_args(config, args):
    """The run_job.sh command line of one trial."""
    out = Path(args.out) / config["point"] / config["algo"]
    cmd = [str(ROOT / "scripts" / "run_job.sh"), args.bin, str(out), config["algo"], str(config["seed"]),
           "--scenario", args.scenario, "--episodes", str(args.episodes)]
    for o in config["overrides"]:
        # The scenario id must change with the task, so runs of different points differ by id.
        cmd += ["--scenario-set", o]
    if config["overrides"]:
        cmd += ["--scenario-set", f"id={Path(args.scenario).stem}-{config['point']}"]
    for s in args.train_set:
        cmd += ["--set", s]
    return cmd, out


def run_trial(config, args):
    cmd, out = trial_args(config, args)
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    summaries = sorted(out.glob(f"*__{config['algo']}__{config['seed']}__*/summary.json"))
    if proc.returncode != 0 or not summaries:
        raise RuntimeError(f"trial {config} failed:\n{proc.stdout}\n{proc.stderr}")
    s = json.loads(summaries[0].read_text())
    return {"success_rate": s["final_eval"]["success_rate"], "mean_steps": s["final_eval"]["mean_steps"],
            "run_dir": str(summaries[0].parent)}


def main(argv=None):
    args = parse_args(argv)
    import ray
    from ray import tune

    if not Path(args.bin).exists():
        raise SystemExit(f"no roundup binary at {args.bin} (cargo build --release -p roundup)")
    args.out = str(Path(args.out).resolve())
    args.bin = str(Path(args.bin).resolve())
    points = grid_points(args.grid)
    # Ray starts its worker processes at nice 15 (its `worker_niceness`): a trial is a long
    # training run, which then gets only the CPU left over by anything else on the machine
    # (measured here: 100 episodes in 11 minutes beside two campaign runs). Local mode starts
    # them at 0; a cluster's nodes take it from their own environment.
    os.environ.setdefault("RAY_worker_niceness", "0")
    if os.environ.get("RAY_ADDRESS"):
        ray.init(address=os.environ["RAY_ADDRESS"])
    else:
        ray.init(num_cpus=args.workers, include_dashboard=False, log_to_driver=False)
    space = {
        "algo": tune.grid_search(args.algos),
        "seed": tune.grid_search(args.seeds),
        "point": tune.grid_search([p[0] for p in points]),
    }
    overrides = dict(points)

    def trainable(config):
        config = dict(config, overrides=overrides[config["point"]])
        return run_trial(config, args)

    tuner = tune.Tuner(
        tune.with_resources(trainable, {"cpu": 1}),
        param_space=space,
        run_config=tune.RunConfig(storage_path=str(Path(args.out) / "_ray"), name="sweep", verbose=0),
    )
    results = tuner.fit()
    rows = []
    for r in results:
        if r.error:
            print(f"trial {r.config} failed: {r.error}", file=sys.stderr)
            continue
        rows.append((r.config["algo"], r.config["point"], r.config["seed"], r.metrics["success_rate"]))
    for row in sorted(rows):
        print("%-8s %-20s seed %d  success %.3f" % row)
    ray.shutdown()
    if args.report:
        dirs = sorted({str(p.parent.parent) for p in Path(args.out).glob("*/*/*/summary.json")})
        subprocess.run([args.bin, "report", "--runs", *dirs, "--out", args.report], check=True)
    return 0 if len(rows) == len(results) else 1


if __name__ == "__main__":
    sys.exit(main())
