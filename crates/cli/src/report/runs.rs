//! The run directories a report reads: their config, curves, evaluations and summary.

use anyhow::{bail, Context, Result};
use std::path::{Path, PathBuf};

/// One finished or running run.
pub(super) struct Run {
    pub dir: PathBuf,
    pub algo: String,
    /// Config keys that differ from the defaults ([`variant`]).
    pub variant: String,
    pub scenario: String,
    /// The resolved scenario (runs pooled under one id must share it).
    pub scenario_cfg: roundup_env::ScenarioConfig,
    pub seed: u64,
    /// (episode, value) of the plotted metric.
    pub curve: Vec<(f64, f64)>,
    /// The periodic greedy evaluations (eval.jsonl), in order.
    pub evals: Vec<serde_json::Value>,
    pub summary: Option<serde_json::Value>,
}

/// `NAME=DIR` names a set of runs: its runs are grouped apart from the same config's runs
/// elsewhere (the same learner before and after a change of the code, say), as `@NAME` in
/// their variant. A plain `DIR` (also one that holds a `=`, where it exists) names none.
pub(super) fn split_set_name(arg: &Path) -> Result<(PathBuf, Option<String>)> {
    let text = arg.to_string_lossy();
    match text.split_once('=') {
        Some((name, dir)) if !arg.exists() => {
            let ok = !name.is_empty()
                && name
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || "_.-".contains(c));
            if !ok || dir.is_empty() {
                bail!(
                    "--runs {text}: a set of runs is NAME=DIR with NAME of letters, digits, `_`, `.` or `-` and DIR not empty (or a directory that exists)"
                );
            }
            Ok((PathBuf::from(dir), Some(name.to_string())))
        }
        _ => Ok((arg.to_path_buf(), None)),
    }
}

/// The run directories under each `--runs` argument, with the name of the set it gave them
/// ([`split_set_name`]).
pub(super) fn find_runs(args: &[PathBuf]) -> Result<Vec<(PathBuf, Option<String>)>> {
    let mut out = vec![];
    for arg in args {
        let (r, set) = split_set_name(arg)?;
        if r.join("config.resolved.toml").exists() {
            out.push((r, set));
            continue;
        }
        let entries = std::fs::read_dir(&r).with_context(|| format!("reading {}", r.display()))?;
        let mut dirs: Vec<PathBuf> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.join("config.resolved.toml").exists())
            .collect();
        dirs.sort();
        out.extend(dirs.into_iter().map(|d| (d, set.clone())));
    }
    if out.is_empty() {
        bail!(
            "no run directories (with config.resolved.toml) under {:?}",
            args
        );
    }
    Ok(out)
}

/// Reads one run; `set` is the name of the set of runs it was given in ([`split_set_name`]).
pub(super) fn load(dir: &Path, set: Option<&str>, metric: &str) -> Result<Run> {
    let (cfg, scenario) = roundup_learn::run::read_run(dir)?;
    let path = dir.join("metrics.csv");
    let csv = std::fs::read_to_string(&path).with_context(|| path.display().to_string())?;
    let mut curve = Vec::new();
    for (i, l) in csv.lines().enumerate().skip(1) {
        let row = (|| {
            let mut f = l.split(',');
            let (step, ep, name, v) = (f.next()?, f.next()?, f.next()?, f.next()?);
            if f.next().is_some() || name.is_empty() {
                return None;
            }
            step.parse::<u64>().ok()?;
            Some((name, ep.parse::<f64>().ok()?, v.parse::<f64>().ok()?))
        })();
        let Some((name, ep, v)) = row else {
            bail!(
                "{}:{}: not a metrics row `env_step,episode,name,value`: {:?}",
                path.display(),
                i + 1,
                l.chars().take(80).collect::<String>()
            );
        };
        if name == metric {
            curve.push((ep, v));
        }
    }
    let eval_path = dir.join("eval.jsonl");
    let mut evals = vec![];
    if let Some(text) = read_if_present(&eval_path)? {
        for (i, l) in text.lines().enumerate() {
            match serde_json::from_str::<serde_json::Value>(l)
                .ok()
                .filter(|v| v.is_object())
            {
                Some(v) => evals.push(v),
                None => bail!(
                    "{}:{}: not a JSON object: {:?}",
                    eval_path.display(),
                    i + 1,
                    l.chars().take(80).collect::<String>()
                ),
            }
        }
    }
    let summary_path = dir.join("summary.json");
    let summary = match read_if_present(&summary_path)? {
        Some(t) => Some(
            serde_json::from_str(&t)
                .with_context(|| format!("{}: not a run summary", summary_path.display()))?,
        ),
        None => None,
    };
    Ok(Run {
        dir: dir.to_path_buf(),
        algo: cfg.algo.name().into(),
        variant: with_set(variant(&cfg), set),
        scenario: scenario.id.clone(),
        scenario_cfg: scenario,
        seed: cfg.seed,
        curve,
        evals,
        summary,
    })
}

/// The metric names of a run's metrics.csv, sorted, for the message of a metric no run logged.
pub(super) fn logged_metrics(dir: &Path) -> Result<Vec<String>> {
    let path = dir.join("metrics.csv");
    let csv = std::fs::read_to_string(&path).with_context(|| path.display().to_string())?;
    let names: std::collections::BTreeSet<String> = csv
        .lines()
        .skip(1)
        .filter_map(|l| l.split(',').nth(2).map(str::to_string))
        .collect();
    Ok(names.into_iter().collect())
}

/// The text of `path`, `None` when it does not exist (a run still training has no summary);
/// any other failure (unreadable, a directory, not UTF-8) is an error, never passed over.
fn read_if_present(path: &Path) -> Result<Option<String>> {
    match std::fs::read_to_string(path) {
        Ok(t) => Ok(Some(t)),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(e).with_context(|| format!("reading {}", path.display())),
    }
}

/// Refuses a set of runs that cannot be pooled as seeds: one directory given twice (also
/// through another path), two runs of one group with the same seed, or runs under one
/// scenario id whose resolved scenarios differ (a file or overrides that kept the id).
pub(super) fn check_pooling(runs: &[Run]) -> Result<()> {
    let mut seen: std::collections::BTreeMap<PathBuf, &Path> = Default::default();
    for r in runs {
        let canonical = std::fs::canonicalize(&r.dir).unwrap_or_else(|_| r.dir.clone());
        if let Some(first) = seen.insert(canonical, &r.dir) {
            bail!(
                "run {} is given twice (also as {}): each run counts once",
                r.dir.display(),
                first.display()
            );
        }
    }
    for (i, a) in runs.iter().enumerate() {
        for b in &runs[..i] {
            if a.scenario == b.scenario && a.scenario_cfg != b.scenario_cfg {
                bail!(
                    "runs {} and {} both name their scenario `{}` but were trained on different values: give a changed scenario its own id (--scenario-set id=...) and report them apart",
                    b.dir.display(),
                    a.dir.display(),
                    a.scenario
                );
            }
            if a.scenario == b.scenario
                && a.algo == b.algo
                && a.variant == b.variant
                && a.seed == b.seed
            {
                bail!(
                    "runs {} and {} are the same group ({}) and the same seed {}: a copy of one run, or a rerun; pass one of them",
                    b.dir.display(),
                    a.dir.display(),
                    label(&a.algo, &a.variant, Some(&a.scenario)),
                    a.seed
                );
            }
        }
    }
    Ok(())
}

/// Keys of a run's config that only say which run it is, not how it learns. `episodes` is not
/// one: the training budget is a condition of the result (VDN on `s2-simple-v4`: 47.0 % after
/// 2000 episodes, 76.2 % after 4000), so runs of different lengths are grouped apart.
const BOOKKEEPING: [&str; 8] = [
    "max_memory_mib",
    "algo",
    "scenario",
    "seed",
    "eval_every",
    "eval_episodes",
    "final_eval_episodes",
    "checkpoint_every",
];

/// What sets a run's learner apart from the defaults: `key=value` for every config key that
/// differs from [`roundup_learn::TrainConfig::default`] (bookkeeping keys left out), sorted,
/// comma-separated; empty for a default run. Runs of one algorithm with different switches
/// (the ablations) are grouped apart by it.
pub(super) fn variant(cfg: &roundup_learn::TrainConfig) -> String {
    let table = |c: &roundup_learn::TrainConfig| match toml::Value::try_from(c) {
        Ok(toml::Value::Table(t)) => t,
        _ => toml::map::Map::new(),
    };
    // Sections (`[hccl]`, …) as dotted keys, the way `--set` names them.
    fn flatten(
        prefix: &str,
        t: &toml::map::Map<String, toml::Value>,
        out: &mut Vec<(String, toml::Value)>,
    ) {
        for (k, v) in t {
            let key = if prefix.is_empty() {
                k.clone()
            } else {
                format!("{prefix}.{k}")
            };
            match v {
                toml::Value::Table(sub) => flatten(&key, sub, out),
                other => out.push((key, other.clone())),
            }
        }
    }
    let (mut run, mut defaults) = (vec![], vec![]);
    flatten("", &table(cfg), &mut run);
    flatten(
        "",
        &table(&roundup_learn::TrainConfig::default()),
        &mut defaults,
    );
    let mut diff: Vec<String> = run
        .iter()
        .filter(|(k, v)| {
            !BOOKKEEPING.contains(&k.as_str())
                && !defaults.iter().any(|(dk, dv)| dk == k && dv == v)
        })
        .map(|(k, v)| match v {
            toml::Value::String(s) => format!("{k}={s}"),
            other => format!("{k}={other}"),
        })
        .collect();
    diff.sort();
    diff.join(", ")
}

/// A run's variant with the name of its set, `@NAME`, last.
fn with_set(variant: String, set: Option<&str>) -> String {
    match set {
        None => variant,
        Some(n) if variant.is_empty() => format!("@{n}"),
        Some(n) => format!("{variant}, @{n}"),
    }
}

/// The name a run is grouped under: algorithm, its [`variant`] and, where given, the scenario.
pub(super) fn label(algo: &str, variant: &str, scenario: Option<&str>) -> String {
    let mut l = algo.to_string();
    if !variant.is_empty() {
        l.push_str(&format!(" [{variant}]"));
    }
    if let Some(s) = scenario {
        l.push_str(&format!(" on {s}"));
    }
    l
}

#[cfg(test)]
mod tests {
    use super::*;
    use roundup_learn::{Algo, Assignment, TrainConfig};

    #[test]
    fn a_named_set_of_runs_is_grouped_apart_and_a_bad_name_is_refused() {
        let (dir, set) = split_set_name(Path::new("head=runs/check")).unwrap();
        assert_eq!(
            (dir, set.as_deref()),
            (PathBuf::from("runs/check"), Some("head"))
        );
        let (dir, set) = split_set_name(Path::new("runs/check")).unwrap();
        assert_eq!((dir, set), (PathBuf::from("runs/check"), None));
        for bad in ["=runs/check", "a b=runs/check", "head="] {
            let e = split_set_name(Path::new(bad)).unwrap_err().to_string();
            assert!(e.contains("NAME=DIR") && e.contains(bad), "{bad}: {e}");
        }
        // A directory that exists is a directory, `=` in its name or not.
        let tmp = std::env::temp_dir().join(format!("roundup-set=name-{}", std::process::id()));
        std::fs::create_dir_all(&tmp).unwrap();
        assert_eq!(split_set_name(&tmp).unwrap(), (tmp.clone(), None));
        std::fs::remove_dir_all(&tmp).unwrap();
        assert_eq!(
            with_set("train_every=4".into(), Some("head")),
            "train_every=4, @head"
        );
        assert_eq!(with_set(String::new(), Some("head")), "@head");
        assert_eq!(with_set("n_step=5".into(), None), "n_step=5");
    }

    #[test]
    fn variant_names_the_switches_that_differ_from_the_defaults() {
        let base = TrainConfig {
            algo: Algo::Hccl,
            seed: 3,
            episodes: 10,
            ..Default::default()
        };
        assert_eq!(
            variant(&base),
            "episodes=10",
            "algo and seed are bookkeeping"
        );
        let mut ablation = TrainConfig {
            train_every: 8,
            episodes: TrainConfig::default().episodes,
            ..base
        };
        ablation.hccl.opponent_reasoning = false;
        ablation.hccl.assignment = Assignment::Nearest;
        assert_eq!(
            variant(&ablation),
            "hccl.assignment=nearest, hccl.opponent_reasoning=false, train_every=8"
        );
        assert_eq!(
            label("hccl", &variant(&ablation), Some("s2")),
            "hccl [hccl.assignment=nearest, hccl.opponent_reasoning=false, train_every=8] on s2"
        );
    }

    /// Regression: the 2000- and 4000-episode VDN runs of one seed were averaged as one group
    /// (and the paired table kept only one of them) because `episodes` was bookkeeping.
    #[test]
    fn report_groups_runs_of_different_training_lengths_apart() {
        let short = TrainConfig {
            algo: Algo::Vdn,
            train_every: 4,
            ..Default::default()
        };
        let long = TrainConfig {
            episodes: 2 * short.episodes,
            ..short.clone()
        };
        assert_eq!(variant(&short), "train_every=4");
        assert_eq!(
            variant(&long),
            format!("episodes={}, train_every=4", long.episodes)
        );
        assert_ne!(
            label("vdn", &variant(&short), None),
            label("vdn", &variant(&long), None)
        );
    }
}
