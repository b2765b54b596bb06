#!/usr/bin/env python3
"""Reads a run directory's TensorBoard event file with the TensorBoard package itself and
checks it against metrics.csv (same tags, same values at the same steps).

    python3 -m venv /tmp/tbenv && /tmp/tbenv/bin/pip install tensorboard
    /tmp/tbenv/bin/python scripts/check_tensorboard.py runs/<run-dir>
"""
import csv
import glob
import os
import sys

from tensorboard.backend.event_processing.event_accumulator import EventAccumulator


def main(run):
    files = glob.glob(os.path.join(run, "events.out.tfevents.*"))
    assert files, f"no event file in {run}"
    acc = EventAccumulator(files[0], size_guidance={"scalars": 0})
    acc.Reload()
    tags = set(acc.Tags()["scalars"])
    want = {}
    with open(os.path.join(run, "metrics.csv")) as f:
        for row in csv.DictReader(f):
            want.setdefault(row["name"], []).append((int(row["env_step"]), float(row["value"])))
    assert tags == set(want), f"tags differ: {sorted(tags ^ set(want))}"
    checked = 0
    for tag, rows in want.items():
        got = [(e.step, e.value) for e in acc.Scalars(tag)]
        assert len(got) == len(rows), (tag, len(got), len(rows))
        for (s1, v1), (s2, v2) in zip(got, rows):
            assert s1 == s2 and abs(v1 - v2) <= 1e-6 * max(1.0, abs(v2)), (tag, s1, v1, s2, v2)
            checked += 1
    print(f"tensorboard reads {files[0]}: {len(tags)} tags, {checked} scalars, all equal to metrics.csv")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
