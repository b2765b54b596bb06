#!/usr/bin/env python3
"""Where a campaign stands: `STATUS=1 scripts/reproduce.sh` (with the campaign's PARTS, ALGOS,
OUT ...) pipes its job list here, one `OUT_DIR ALGO SEED ARGS...` line per job.

    campaign_status.py ROOT RECORDS CARRY LANES < jobs

Each job is one of: recorded (its record is under RECORDS: the success rate), finished (a run
in ROOT with summary.json, not recorded yet), running (its run's `lock` is held: the episode,
the process's rate and when it ends), stopped (a run with a checkpoint and no live process:
`reproduce.sh` resumes it), carried (packed under CARRY by scripts/carry.sh: the next campaign
continues it) or queued. It reads only: the lock is looked up in /proc/locks, never taken,
so a lane starting the job at that moment is not refused.

The time left is each running job's own estimate, and for the others the median wall time of
the recorded runs of the same learner, scenario, update rate and length (their hosts may be
faster or slower than this one: a guide, not a promise). A running job's estimate is its
process's steps per second and its last 50 episodes' length: in the warm-up (no updates yet)
it is far too short, so the records' median is shown beside it.
"""
import json
import os
import statistics
import sys
import time
from pathlib import Path


def held_locks():
    """(device, inode) of every file locked now, from /proc/locks (None where it is absent)."""
    try:
        lines = Path("/proc/locks").read_text().splitlines()
    except OSError:
        return None
    held = set()
    for line in lines:
        fields = line.split()
        # "1: FLOCK  ADVISORY  WRITE 22996 fe:00:5439561 0 EOF" ("->" marks a blocked waiter)
        if "->" in fields:
            continue
        for f in fields:
            parts = f.split(":")
            if len(parts) == 3 and all(parts):
                try:
                    held.add((os.makedev(int(parts[0], 16), int(parts[1], 16)), int(parts[2])))
                except ValueError:
                    pass
    return held


def is_locked(lock, held):
    if not lock.exists():
        return False
    if held is None:  # no /proc/locks: ask flock(2) without waiting, and let go at once
        import fcntl

        with open(lock) as f:
            try:
                fcntl.flock(f, fcntl.LOCK_SH | fcntl.LOCK_NB)
            except OSError:
                return True
            fcntl.flock(f, fcntl.LOCK_UN)
        return False
    st = lock.stat()
    return (st.st_dev, st.st_ino) in held


def one_value(path, key):
    """`key = VALUE` of a resolved TOML (the top level), as text."""
    try:
        for line in path.read_text().splitlines():
            if line.startswith("["):
                break
            k, _, v = line.partition("=")
            if k.strip() == key:
                return v.strip().strip('"')
    except OSError:
        pass
    return None


def run_of(parent, algo, seed, marker):
    """The run directory of ALGO and SEED under PARENT that holds MARKER, if any."""
    if not parent.is_dir():
        return None
    for d in sorted(parent.glob(f"*__{algo}__{seed}__*")):
        if marker is None or (d / marker).exists():
            return d
    return None


def tail_rows(csv, nbytes=200_000):
    """The last rows of a metrics.csv (episode, name, value), read from its end."""
    try:
        with open(csv, "rb") as f:
            f.seek(0, 2)
            size = f.tell()
            f.seek(max(0, size - nbytes))
            text = f.read().decode(errors="replace")
    except OSError:
        return []
    rows = []
    for line in text.splitlines()[1:]:
        p = line.split(",")
        if len(p) == 4:
            try:
                rows.append((int(p[1]), p[2], float(p[3])))
            except ValueError:
                pass
    return rows


def from_checkpoint(run, median, episodes):
    """A stopped or packed run's episodes done (its checkpoint's) and the time its rest takes
    at the records' median (the whole median where the length is unknown)."""
    try:
        done = json.loads((run / "checkpoint" / "trainer.json").read_text())["episodes_done"]
    except (OSError, ValueError, KeyError, TypeError):
        return None, median
    return done, (median * (1 - done / episodes) if median and episodes else median)


def hours(s):
    h, m = divmod(int(round(s / 60)), 60)
    return f"{h} h {m:02d} min" if h else f"{m} min"


def main():
    root, records, carry, lanes = Path(sys.argv[1]), Path(sys.argv[2]), Path(sys.argv[3]), int(sys.argv[4])
    jobs = []
    for line in sys.stdin:
        w = line.split()
        if len(w) < 3:
            continue
        args = w[3:]
        episodes = int(args[args.index("--episodes") + 1]) if "--episodes" in args else None
        scenario = args[args.index("--scenario") + 1] if "--scenario" in args else None
        every = [a.split("=", 1)[1] for a in args if a.startswith("train_every=")]
        jobs.append((Path(w[0]), w[1], w[2], episodes, scenario, every[-1] if every else None))
    # Wall times of the recorded runs by learner, scenario, update rate and length: the
    # estimate for a job not running (a run at another rate or length costs another time).
    walls = {}
    if records.is_dir():
        for s in records.rglob("summary.json"):
            try:
                j = json.loads(s.read_text())
                every = one_value(s.parent / "config.resolved.toml", "train_every")
                key = (j["algo"], j["scenario"], every, int(j["episodes"]))
                walls.setdefault(key, []).append(float(j["wall_s"]))
            except (OSError, ValueError, KeyError, TypeError):
                pass
    held = held_locks()
    counts, left_s, unknown = {}, 0.0, 0
    now = time.time()
    for out, algo, seed, episodes, scenario, every in jobs:
        rel = out.relative_to(root) if out.is_relative_to(root) else out
        name = f"{rel} {algo} s{seed}"
        typical = walls.get((algo, scenario, every, episodes))
        median = statistics.median(typical) if typical else None
        state, say, rest = "queued", "", median
        rec = run_of(records / rel, algo, seed, "summary.json")
        run = run_of(out, algo, seed, None)
        if rec is not None:
            state, rest = "recorded", 0.0
            try:
                say = f"{100 * json.loads((rec / 'summary.json').read_text())['final_eval']['success_rate']:.1f} %"
            except (OSError, ValueError, KeyError, TypeError):
                say = rec.name
        elif run is not None and (run / "summary.json").exists():
            state, say, rest = "finished", f"not recorded yet ({run})", 0.0
        elif run is not None and is_locked(run / "lock", held):
            state = "running"
            rows = tail_rows(run / "metrics.csv")
            ep = max((e for e, _, _ in rows), default=0)
            steps = [v for e, n, v in rows if n == "charts/episode_steps"][-50:]
            sps = [v for e, n, v in rows if n == "charts/sps"]
            total = episodes or int(one_value(run / "config.resolved.toml", "episodes") or 0)
            if steps and sps and sps[-1] > 0 and total:
                per_episode = statistics.mean(steps) / sps[-1]  # seconds
                rest = (total - ep) * per_episode
                ends = time.strftime("%H:%M %Z", time.localtime(now + rest))
                say = f"episode {ep}/{total}, {60 / per_episode:.1f} episodes/min, ~{hours(rest)} left (about {ends})"
                if median:
                    say += f"; the records' median: ~{hours(median * (1 - ep / total))}"
            else:
                say, rest = f"episode {ep}, no rate yet", median
        elif run is not None and (run / "checkpoint").is_dir():
            state = "stopped"
            done, rest = from_checkpoint(run, median, episodes)
            say = f"checkpoint at episode {done}: the campaign resumes it ({run})"
        else:
            packed = run_of(carry / rel, algo, seed, "checkpoint")
            if packed is not None:
                state = "carried"
                done, rest = from_checkpoint(packed, median, episodes)
                say = f"packed at episode {done}: the campaign continues it ({packed})"
            elif run is not None:
                say = f"started, no checkpoint yet: starts again ({run})"
        if state in ("queued", "stopped", "carried") and rest is not None:
            say = (say + "; " if say else "") + f"~{hours(rest)} (median of {len(typical)} recorded)"
        if rest is None:
            unknown += 1
            say = (say + "; " if say else "") + f"no recorded {algo} run on {scenario} to estimate from"
        else:
            left_s += rest
        counts[state] = counts.get(state, 0) + 1
        print(f"{state:9} {name}  {say}")
    order = ["recorded", "finished", "running", "stopped", "carried", "queued"]
    print(f"{len(jobs)} jobs: " + ", ".join(f"{counts[s]} {s}" for s in order if s in counts))
    if left_s or unknown:
        more = f", and {unknown} job(s) with no estimate" if unknown else ""
        print(f"left: ~{left_s / 3600:.1f} lane-hours, ~{left_s / 3600 / max(lanes, 1):.1f} h at {lanes} lanes{more}"
              " (from the recorded runs' wall times, on the hosts that made them)")


if __name__ == "__main__":
    main()
