#!/usr/bin/env python3
"""results/paper.{md,json}: the paper's experiments (issue 37) from the committed run records,
each row beside the paper's figure with its reading. Called by scripts/reproduce.sh (any part);
by hand: python3 scripts/paper.py results/campaign/v4 s2-simple-v4

One JSON row per run: experiment (table3, table4, fig18, fig19, ablation, fig16, s2_complex,
s3), algo, variant, scenario, seed, train_every, success_rate, mean_steps. A reading compares a
row with its experiment's reference (HCCL with the defaults), paired by seed, Student-t 95 %:
"reproduced" where the interval excludes 0 on the paper's side, "reversed" on the other side,
"not separated" where it holds 0, "too few seeds" below 2 paired seeds."""
import json
import os
import statistics
import sys
import tomllib

T95 = [12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228]
records, scenario = sys.argv[1], sys.argv[2]
ver = scenario.rsplit("-", 1)[-1]
complex_id, s3_id = f"s2-complex-{ver}", f"s3-simple-{ver}"

# The paper's figures (success %, after 2000 episodes), where it gives a number.
PAPER = {
    ("table3", "idqn", ""): 12.3, ("table3", "vdn", ""): 55.6, ("table3", "commnet", ""): 55.1,
    ("table3", "ncc_vdn", ""): 59.1, ("table3", "hccl", ""): 75.1,
    ("table4", "hccl", "alpha 0.8 / beta 0.2"): 48.5, ("table4", "hccl", "alpha 0.5 / beta 0.5"): 54.9,
    ("table4", "hccl", "alpha 0.2 / beta 0.8"): 75.1,
    ("fig18", "hccl", "cognition"): 75.1,
    ("fig19", "hccl", "with opponent reasoning"): 75.1, ("fig19", "hccl", "without opponent reasoning"): 59.3,
}
# The paper's qualitative claims where it gives no number: the reference is better.
PAPER_SIGN = {"fig18": -1, "ablation": -1}


def runs(d):
    """The finished run records under directory d (each a directory with summary.json)."""
    if not os.path.isdir(d):
        return []
    out = []
    for name in sorted(os.listdir(d)):
        p = os.path.join(d, name)
        if os.path.isfile(os.path.join(p, "summary.json")):
            s = json.load(open(os.path.join(p, "summary.json")))
            cfg = tomllib.load(open(os.path.join(p, "config.resolved.toml"), "rb"))
            out.append((s, cfg))
    return out


rows = []


def add(experiment, d, variant=None):
    for s, cfg in runs(d):
        fe = s["final_eval"]
        rows.append({
            "experiment": experiment, "algo": s["algo"], "variant": variant or "",
            "scenario": s["scenario"], "seed": s["seed"], "train_every": cfg.get("train_every"),
            "success_rate": fe["success_rate"], "mean_steps": fe.get("mean_steps"),
        })


t3 = os.path.join(records, "table3_every2")
pp = os.path.join(records, "paper")
for algo in ["idqn", "vdn", "qmix", "commnet", "ncc_vdn", "maddpg", "hccl"]:
    add("table3", os.path.join(t3, algo))
add("table4", os.path.join(pp, "table4", "w08_02"), "alpha 0.8 / beta 0.2")
add("table4", os.path.join(pp, "table4", "w05_05"), "alpha 0.5 / beta 0.5")
add("table4", os.path.join(t3, "hccl"), "alpha 0.2 / beta 0.8")
add("fig18", os.path.join(t3, "hccl"), "cognition")
add("fig18", os.path.join(pp, "fig18", "nearest"), "nearest target")
add("fig19", os.path.join(t3, "hccl"), "with opponent reasoning")
add("fig19", os.path.join(pp, "fig19", "no_opponent"), "without opponent reasoning")
add("ablation", os.path.join(t3, "hccl"), "full")
for ab in ["no_hard", "no_soft", "no_scd", "no_tcd", "no_gcd"]:
    add("ablation", os.path.join(pp, "ablations", ab), ab.replace("_", " "))
# Fig. 16 (the paper: IDQN, VDN, CommNet, NCC-VDN and HCCL): every learner with scripted targets
# on the three scenarios (Table 3's, S2-complex's and S3's runs), VDN and HCCL with learned ones.
FIG16_VARIANTS = [f"{scenario}, scripted targets", f"{complex_id}, scripted targets",
                  f"{s3_id}, scripted targets", f"{scenario}, learned targets"]
for algo in ["idqn", "vdn", "qmix", "commnet", "ncc_vdn", "maddpg", "hccl"]:
    add("fig16", os.path.join(t3, algo), FIG16_VARIANTS[0])
    add("fig16", os.path.join(pp, complex_id, algo), FIG16_VARIANTS[1])
    add("fig16", os.path.join(pp, s3_id, algo), FIG16_VARIANTS[2])
for algo in ["vdn", "hccl"]:
    add("fig16", os.path.join(pp, "fig16", "learned", algo), FIG16_VARIANTS[3])
for algo in ["idqn", "vdn", "qmix", "commnet", "ncc_vdn", "maddpg", "hccl"]:
    add("s2_complex", os.path.join(pp, complex_id, algo))
    add("s3", os.path.join(pp, s3_id, algo))


def interval(xs):
    m = statistics.mean(xs)
    if len(xs) < 2:
        return m, None
    return m, T95[min(len(xs) - 2, len(T95) - 1)] * statistics.stdev(xs) / len(xs) ** 0.5


def paired_reading(d, sign, scale=100.0):
    """(the text of the mean paired difference, its reading) for paired differences d, where the
    paper's side is sign (+1: ours above the reference, -1: below, None: the paper gives none)."""
    if len(d) < 2:
        return "–", "too few seeds"
    dm, dh = interval(d)
    diff = f"{dm * scale:+.1f} ± {dh * scale:.1f}"
    if dm - dh <= 0 <= dm + dh:
        return diff, "not separated"
    if sign is None:
        return diff, "separated (the paper gives no side)"
    return diff, "reproduced" if (dm > 0) == (sign > 0) else "reversed"


def fmt(m, h, scale=100.0, unit=" %"):
    if m is None:
        return "–"
    return f"{m * scale:.1f}{unit}" + (f" ± {h * scale:.1f}" if h is not None else "")


REFERENCE = {"table3": ("hccl", ""), "table4": ("hccl", "alpha 0.2 / beta 0.8"), "fig18": ("hccl", "cognition"),
             "fig19": ("hccl", "with opponent reasoning"), "ablation": ("hccl", "full"),
             "s2_complex": ("hccl", ""), "s3": ("hccl", "")}
TITLES = {"table3": f"Table 3: the learners on {scenario}", "table4": "Table 4 / Fig. 17: the reward weights (HCCL)",
          "fig18": "Fig. 18: subtask assignment (HCCL)", "fig19": "Fig. 19: opponent reasoning (HCCL)",
          "ablation": "The component ablations (HCCL)", "fig16": "Fig. 16: mean steps of a successful episode",
          "s2_complex": f"S2-complex ({complex_id})", "s3": f"S3 ({s3_id})"}
rev = os.popen("git rev-parse --short HEAD").read().strip()
md = ["# The paper's experiments beside ours", "",
      f"Generated by `python3 scripts/paper.py {records} {scenario}` (git {rev}; `scripts/reproduce.sh` calls it; "
      "the runs: `PARTS=paper scripts/reproduce.sh`, resumable) from the committed run records. 2000 episodes, "
      "final 200-episode greedy evaluation, mean ± Student-t 95 % over seeds; `results/paper.json` has one row per "
      "run. Reading: each row against its experiment's reference (HCCL with the defaults), paired by seed: "
      "*reproduced* (the paper's side, the interval excludes 0), *reversed* (the other side), *not separated* "
      "(the interval holds 0), *too few seeds* (< 2 paired). A `–` in 'ours' means the runs are not there yet.", "",
      "The curves (success over training, mean and 95 % band over seeds; `scripts/reproduce.sh` makes them with "
      "`roundup report` where their runs exist): `paper_fig17.png` (Table 4 / Fig. 17), `paper_fig18.png`, "
      "`paper_fig19.png`, `paper_ablations.png`; Fig. 16's mean steps: `paper_fig16.steps.png` (scripted targets, "
      "the three scenarios) and `paper_fig16_learned.steps.png`; each with its `.md` table.", ""]
for exp, title in TITLES.items():
    er = [r for r in rows if r["experiment"] == exp]
    md += [f"## {title}", ""]
    keys = []
    for r in er:
        k = (r["algo"], r["variant"])
        if k not in keys:
            keys.append(k)
    for k, v in PAPER.items():
        if k[0] == exp and (k[1], k[2]) not in keys:
            keys.append((k[1], k[2]))
    if exp == "fig16":
        md += ["| scenario and targets | learner | seeds | ours: mean steps | ours: success | "
               "HCCL minus this learner, steps, paired | reading |", "|---|---|---|---|---|---|---|"]
        keys += [("hccl", v) for v in FIG16_VARIANTS if ("hccl", v) not in keys]  # '–' until its runs exist
        keys.sort(key=lambda k: FIG16_VARIANTS.index(k[1]))  # grouped by scenario, learners in order
        mean_steps = {var: {} for var in FIG16_VARIANTS}  # variant -> learner -> mean steps
        for algo, var in keys:
            rs = [r for r in er if (r["algo"], r["variant"]) == (algo, var)]
            st = [r["mean_steps"] for r in rs if r["mean_steps"] is not None]
            m, h = interval(st) if st else (None, None)
            if st:
                mean_steps[var][algo] = m
            sm, sh = interval([r["success_rate"] for r in rs]) if rs else (None, None)
            if algo == "hccl":
                diff, reading = "–", "the reference"
            else:  # the paper: HCCL needs fewer steps than every other learner (sign -1)
                hccl = {r["seed"]: r["mean_steps"] for r in er if (r["algo"], r["variant"]) == ("hccl", var)}
                d = [hccl[r["seed"]] - r["mean_steps"] for r in rs
                     if r["mean_steps"] is not None and hccl.get(r["seed"]) is not None]
                diff, reading = paired_reading(d, -1, scale=1.0)
            md.append(f"| {var} | {algo} | {len(rs)} | {fmt(m, h, 1.0, '')} | {fmt(sm, sh)} | {diff} | {reading} |")
        ranks = []  # the paper's order at each end: HCCL the fewest steps, IDQN the most
        for var, ms in mean_steps.items():
            if len(ms) > 1:
                lo, hi = min(ms, key=ms.get), max(ms, key=ms.get)
                ranks.append(f"{var}: fewest {lo} ({ms[lo]:.1f}), most {hi} ({ms[hi]:.1f}) of {len(ms)} learners")
        md += ["", "By the means alone (not a test): " + "; ".join(ranks) + "."] if ranks else []
        md += ["", "The paper: HCCL needs the fewest steps in every scenario, with either target strategy, and "
               "IDQN the most (its Fig. 16 gives no numbers); each reading pairs HCCL with the row's learner by "
               "seed on the row's scenario. Mean steps count only successful episodes, so a learner that "
               "succeeds only on the easy episodes can show few steps: read them beside the success column.", ""]
        continue
    ref = REFERENCE[exp]
    ref_by_seed = {r["seed"]: r["success_rate"] for r in er if (r["algo"], r["variant"]) == ref}
    md += ["| learner | variant | seeds | ours: success | the paper | ours minus the reference, paired | reading |",
           "|---|---|---|---|---|---|---|"]
    for algo, var in keys:
        rs = [r for r in er if (r["algo"], r["variant"]) == (algo, var)]
        m, h = interval([r["success_rate"] for r in rs]) if rs else (None, None)
        paper = PAPER.get((exp, algo, var))
        if (algo, var) == ref:
            diff, reading = "–", "the reference"
        else:
            d = [r["success_rate"] - ref_by_seed[r["seed"]] for r in rs if r["seed"] in ref_by_seed]
            ref_paper = PAPER.get((exp, ref[0], ref[1]))
            sign = (1 if paper > ref_paper else -1) if paper is not None and ref_paper is not None else PAPER_SIGN.get(exp)
            diff, reading = paired_reading(d, sign)
        md.append(f"| {algo} | {var or '–'} | {len(rs)} | {fmt(m, h)} | {f'{paper:.1f} %' if paper else '–'} | {diff} | {reading} |")
    md.append("")
os.makedirs("results", exist_ok=True)
for path, text in [("results/paper.json", json.dumps(rows, indent=1) + "\n"), ("results/paper.md", "\n".join(md) + "\n")]:
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        f.write(text)
    os.replace(tmp, path)
print(f"wrote results/paper.md and results/paper.json ({len(rows)} rows)")
