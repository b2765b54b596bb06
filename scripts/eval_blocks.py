#!/usr/bin/env python3
"""Learning speed from the periodic evaluations: the mean success of the 20-episode greedy
evaluations (every 50 episodes, `eval.jsonl`) by blocks of episodes, over every run given.
The block means quoted in results/learnability.md ("Is VDN capped, or slow?", "Does the lead
of HCCL survive a doubled budget?") are its output. The final 200-episode evaluation is left
out (it is the summary's figure, not a point of the curve).

    scripts/eval_blocks.py [--block 250] [--from 1001] RUN_OR_RECORD_DIR...
    scripts/eval_blocks.py --from 1001 results/learnability/v4_every4_long/hccl/*
"""
import argparse
import json
import os
import sys


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", help="run directories or their records (with eval.jsonl)")
    ap.add_argument("--block", type=int, default=250, help="episodes per block (default 250)")
    ap.add_argument("--from", dest="start", type=int, default=1, help="first episode (default 1)")
    ap.add_argument("--episodes", type=int, default=20, help="size of the periodic evaluations (default 20)")
    a = ap.parse_args()
    if a.block < 1:
        sys.exit("eval_blocks.py: --block must be at least 1")
    blocks = {}
    for run in a.runs:
        path = os.path.join(run, "eval.jsonl")
        if not os.path.isfile(path):
            sys.exit(f"eval_blocks.py: no {path}")
        with open(path) as f:
            for line in f:
                e = json.loads(line)
                if e["episodes"] != a.episodes or e["episode"] < a.start:
                    continue
                b = (e["episode"] - a.start) // a.block
                blocks.setdefault(b, []).append(e["success_rate"])
    print(f"{len(a.runs)} runs; mean success of the {a.episodes}-episode evaluations by {a.block} episodes")
    for b, v in sorted(blocks.items()):
        lo = a.start + b * a.block
        print(f"episodes {lo}-{lo + a.block - 1}: {100 * sum(v) / len(v):5.1f} %  ({len(v)} evaluations)")


if __name__ == "__main__":
    main()
