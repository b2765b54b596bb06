//! `roundup plot` and `roundup report`: figures and tables rebuilt from run directories only.

use anyhow::{bail, Context, Result};
use clap::Args;
use plotters::prelude::*;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use roundup_render::ensure_font;

/// Arguments of `roundup plot`.
#[derive(Args, Debug)]
pub struct PlotArgs {
    /// Run directories, or directories that contain run directories.
    #[arg(long, num_args = 1.., required = true)]
    pub runs: Vec<PathBuf>,
    /// Output PNG.
    #[arg(long)]
    pub out: PathBuf,
    /// Metric to plot from metrics.csv.
    #[arg(long, default_value = "charts/success_rate")]
    pub metric: String,
}

/// Arguments of `roundup report`.
#[derive(Args, Debug)]
pub struct ReportArgs {
    /// Run directories, or directories that contain run directories.
    #[arg(long, num_args = 1.., required = true)]
    pub runs: Vec<PathBuf>,
    /// Output prefix: writes PREFIX.md, PREFIX.json, PREFIX.png (curves, Fig. 15),
    /// PREFIX.steps.png (mean steps by algorithm and scenario, Fig. 16) and
    /// PREFIX.marl_eval.json.
    #[arg(long)]
    pub out: PathBuf,
}

/// One finished or running run.
struct Run {
    dir: PathBuf,
    algo: String,
    /// Config keys that differ from the defaults ([`variant`]).
    variant: String,
    scenario: String,
    seed: u64,
    /// (episode, value) of the plotted metric.
    curve: Vec<(f64, f64)>,
    /// The periodic greedy evaluations (eval.jsonl), in order.
    evals: Vec<serde_json::Value>,
    summary: Option<serde_json::Value>,
}

fn find_runs(roots: &[PathBuf]) -> Result<Vec<PathBuf>> {
    let mut out = vec![];
    for r in roots {
        if r.join("config.resolved.toml").exists() {
            out.push(r.clone());
            continue;
        }
        let entries = std::fs::read_dir(r).with_context(|| format!("reading {}", r.display()))?;
        let mut dirs: Vec<PathBuf> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.join("config.resolved.toml").exists())
            .collect();
        dirs.sort();
        out.extend(dirs);
    }
    if out.is_empty() {
        bail!(
            "no run directories (with config.resolved.toml) under {:?}",
            roots
        );
    }
    Ok(out)
}

fn load(dir: &Path, metric: &str) -> Result<Run> {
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
    if let Ok(text) = std::fs::read_to_string(&eval_path) {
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
    let summary = match std::fs::read_to_string(&summary_path) {
        Ok(t) => Some(
            serde_json::from_str(&t)
                .with_context(|| format!("{}: not a run summary", summary_path.display()))?,
        ),
        Err(_) => None,
    };
    Ok(Run {
        dir: dir.to_path_buf(),
        algo: cfg.algo.name().into(),
        variant: variant(&cfg),
        scenario: scenario.id,
        seed: cfg.seed,
        curve,
        evals,
        summary,
    })
}

/// A JSON object that keeps its keys in insertion order (marl-eval reads `step_0`, `step_1`,
/// … in file order; `serde_json`'s map sorts them, `step_10` before `step_2`).
enum Ordered {
    Object(Vec<(String, Ordered)>),
    Value(serde_json::Value),
}

impl Ordered {
    fn entry(&mut self, key: &str) -> &mut Ordered {
        let Ordered::Object(items) = self else {
            unreachable!("entry is only called on objects")
        };
        match items.iter().position(|(k, _)| k == key) {
            Some(i) => &mut items[i].1,
            None => {
                items.push((key.to_string(), Ordered::Object(vec![])));
                &mut items.last_mut().expect("just pushed").1
            }
        }
    }

    fn write(&self, out: &mut String, indent: usize) {
        match self {
            Ordered::Value(v) => out.push_str(&v.to_string()),
            Ordered::Object(items) => {
                out.push('{');
                for (i, (k, v)) in items.iter().enumerate() {
                    out.push_str(if i == 0 { "\n" } else { ",\n" });
                    out.push_str(&"  ".repeat(indent + 1));
                    out.push_str(&serde_json::Value::String(k.clone()).to_string());
                    out.push_str(": ");
                    v.write(out, indent + 1);
                }
                if !items.is_empty() {
                    out.push('\n');
                    out.push_str(&"  ".repeat(indent));
                }
                out.push('}');
            }
        }
    }
}

/// The finished runs in marl-eval's raw layout (InstaDeep's `marl-eval`, as BenchMARL emits
/// it): environment → task → algorithm → run → `step_i` → `{step_count, metric: [values]}`,
/// then `absolute_metrics` from the final evaluation. Environment `roundup`, task = scenario
/// id, algorithm = name and variant (marl-eval forbids commas in it), run = `seed_<k>`;
/// the metrics are the periodic greedy evaluations' `success_rate` and `return` (one value
/// each: our evaluations log the mean over their episodes).
fn marl_eval_json(runs: &[&Run]) -> String {
    use serde_json::json;
    let mut root = Ordered::Object(vec![]);
    for r in runs {
        let Some(s) = &r.summary else { continue };
        let algo = if r.variant.is_empty() {
            r.algo.clone()
        } else {
            format!("{} [{}]", r.algo, r.variant.replace(", ", "; "))
        };
        let mut steps = vec![];
        for (i, e) in r.evals.iter().enumerate() {
            let m = json!({
                "step_count": e["env_step"],
                "success_rate": [e["success_rate"]],
                "return": [e["mean_return"]],
            });
            steps.push((format!("step_{i}"), Ordered::Value(m)));
        }
        let ev = &s["final_eval"];
        steps.push((
            "absolute_metrics".into(),
            Ordered::Value(
                json!({"success_rate": [ev["success_rate"]], "return": [ev["mean_return"]]}),
            ),
        ));
        *root
            .entry("roundup")
            .entry(&r.scenario)
            .entry(&algo)
            .entry(&format!("seed_{}", r.seed)) = Ordered::Object(steps);
    }
    let mut out = String::new();
    root.write(&mut out, 0);
    out.push('\n');
    out
}

/// Keys of a run's config that only say which run it is, not how it learns.
const BOOKKEEPING: [&str; 9] = [
    "max_memory_mib",
    "algo",
    "scenario",
    "seed",
    "episodes",
    "eval_every",
    "eval_episodes",
    "final_eval_episodes",
    "checkpoint_every",
];

/// What sets a run's learner apart from the defaults: `key=value` for every config key that
/// differs from [`roundup_learn::TrainConfig::default`] (bookkeeping keys left out), sorted,
/// comma-separated; empty for a default run. Runs of one algorithm with different switches
/// (the ablations) are grouped apart by it.
fn variant(cfg: &roundup_learn::TrainConfig) -> String {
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

/// The name a run is grouped under: algorithm, its [`variant`] and, where given, the scenario.
fn label(algo: &str, variant: &str, scenario: Option<&str>) -> String {
    let mut l = algo.to_string();
    if !variant.is_empty() {
        l.push_str(&format!(" [{variant}]"));
    }
    if let Some(s) = scenario {
        l.push_str(&format!(" on {s}"));
    }
    l
}

/// Mean and 95 % confidence half-width of the mean of `xs`, with Student's t quantile for
/// `n − 1` degrees of freedom: a campaign has 2–5 seeds, where the normal 1.96 would
/// understate the interval (by 6.5× at 2 seeds, 1.4× at 5).
fn mean_ci(xs: &[f64]) -> (f64, f64) {
    let n = xs.len() as f64;
    let m = xs.iter().sum::<f64>() / n;
    if xs.len() < 2 {
        return (m, 0.0);
    }
    let var = xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0);
    (m, t975(xs.len() - 1) * (var / n).sqrt())
}

/// The 0.975 quantile of Student's t with `df` degrees of freedom (tabulated to 30, then
/// the normal 1.96; beyond 30 the difference is under 2 %).
fn t975(df: usize) -> f64 {
    const T: [f64; 30] = [
        12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160,
        2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056,
        2.052, 2.048, 2.045, 2.042,
    ];
    T.get(df.wrapping_sub(1)).copied().unwrap_or(1.96)
}

const PALETTE: [RGBColor; 7] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
];

fn plot(runs: &[Run], out: &Path, metric: &str) -> Result<()> {
    ensure_font();
    let mut groups: BTreeMap<String, Vec<&Run>> = BTreeMap::new();
    for r in runs {
        groups
            .entry(label(&r.algo, &r.variant, None))
            .or_default()
            .push(r);
    }
    let max_ep = runs
        .iter()
        .flat_map(|r| r.curve.iter().map(|p| p.0))
        .fold(1.0, f64::max);
    if let Some(parent) = out.parent() {
        std::fs::create_dir_all(parent).ok();
    }
    let root = BitMapBackend::new(out, (900, 560)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let scenario = runs.first().map(|r| r.scenario.clone()).unwrap_or_default();
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!("{metric} on {scenario} (mean and 95% CI over seeds)"),
            ("sans-serif", 18),
        )
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(48)
        .build_cartesian_2d(0.0..max_ep, 0.0..1.0)
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    chart
        .configure_mesh()
        .x_desc("training episode")
        .x_label_formatter(&|x| format!("{x:.0}"))
        .y_desc(metric)
        .label_style(("sans-serif", 13))
        .draw()
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    for (k, (algo, rs)) in groups.iter().enumerate() {
        let color = PALETTE[k % PALETTE.len()];
        let len = rs.iter().map(|r| r.curve.len()).min().unwrap_or(0);
        let pts: Vec<(f64, f64, f64)> = (0..len)
            .map(|i| {
                let vals: Vec<f64> = rs.iter().map(|r| r.curve[i].1).collect();
                let (m, ci) = mean_ci(&vals);
                (rs[0].curve[i].0, m, ci)
            })
            .collect();
        if rs.len() > 1 {
            let band: Vec<(f64, f64)> = pts
                .iter()
                .map(|p| (p.0, (p.1 + p.2).min(1.0)))
                .chain(pts.iter().rev().map(|p| (p.0, (p.1 - p.2).max(0.0))))
                .collect();
            chart
                .draw_series(std::iter::once(Polygon::new(band, color.mix(0.18))))
                .map_err(|e| anyhow::anyhow!("{e:?}"))?;
        }
        chart
            .draw_series(LineSeries::new(
                pts.iter().map(|p| (p.0, p.1)),
                color.stroke_width(2),
            ))
            .map_err(|e| anyhow::anyhow!("{e:?}"))?
            .label(format!(
                "{algo} ({} seed{})",
                rs.len(),
                if rs.len() > 1 { "s" } else { "" }
            ))
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2))
            });
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 13))
        .position(SeriesLabelPosition::UpperLeft)
        .draw()
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    root.present().map_err(|e| anyhow::anyhow!("{e:?}"))?;
    Ok(())
}

/// The (learner, setting) of a run in Fig. 16: runs against co-trained targets
/// (`targets=learned`) are a setting of their scenario, not a variant of their learner, as
/// the paper's figure puts them.
fn steps_key(algo: &str, variant: &str, scenario: &str) -> (String, String) {
    let learned = "targets=learned";
    if !variant.split(", ").any(|v| v == learned) {
        return (label(algo, variant, None), scenario.to_string());
    }
    let rest: Vec<&str> = variant.split(", ").filter(|v| *v != learned).collect();
    (
        label(algo, &rest.join(", "), None),
        format!("{scenario}, learned targets"),
    )
}

/// Mean and 95 % CI of the per-seed mean steps of each (algorithm [variant], scenario) in
/// `rows` (report rows; runs with no success have no mean steps and are left out), in
/// sorted order of both keys.
fn steps_by_group(rows: &[serde_json::Value]) -> BTreeMap<(String, String), (f64, f64, usize)> {
    let mut xs: BTreeMap<(String, String), Vec<f64>> = BTreeMap::new();
    for r in rows {
        let text = |k: &str| r[k].as_str().unwrap_or("").to_string();
        if let Some(steps) = r["mean_steps"].as_f64() {
            xs.entry(steps_key(
                &text("algo"),
                &text("variant"),
                &text("scenario"),
            ))
            .or_default()
            .push(steps);
        }
    }
    xs.into_iter()
        .map(|(k, v)| {
            let (m, ci) = mean_ci(&v);
            (k, (m, ci, v.len()))
        })
        .collect()
}

/// Fig. 16: grouped bars of the mean steps of successful evaluation episodes, one group per
/// algorithm, one bar per scenario, with the 95 % CI over seeds as an error bar.
fn plot_steps(rows: &[serde_json::Value], out: &Path) -> Result<()> {
    ensure_font();
    let groups = steps_by_group(rows);
    let algos: Vec<&String> = groups
        .keys()
        .map(|k| &k.0)
        .collect::<std::collections::BTreeSet<_>>()
        .into_iter()
        .collect();
    let scenarios: Vec<&String> = groups
        .keys()
        .map(|k| &k.1)
        .collect::<std::collections::BTreeSet<_>>()
        .into_iter()
        .collect();
    let top = groups.values().map(|v| v.0 + v.1).fold(10.0, f64::max) * 1.15;
    let root = BitMapBackend::new(out, (900, 520)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let n_algos = algos.len().max(1);
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "mean steps of successful episodes (mean and 95% CI over seeds)",
            ("sans-serif", 18),
        )
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(48)
        .build_cartesian_2d(-0.5..n_algos as f64 - 0.5, 0.0..top)
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let names: Vec<String> = algos.iter().map(|a| a.to_string()).collect();
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(n_algos)
        .x_label_formatter(&|x| {
            let i = x.round();
            if (x - i).abs() < 1e-6 && i >= 0.0 {
                names.get(i as usize).cloned().unwrap_or_default()
            } else {
                String::new()
            }
        })
        .y_desc("mean steps")
        .y_label_formatter(&|y| format!("{y:.0}"))
        .label_style(("sans-serif", 13))
        .draw()
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let width = 0.8 / scenarios.len().max(1) as f64;
    for (s, scenario) in scenarios.iter().enumerate() {
        let color = PALETTE[s % PALETTE.len()];
        let bars: Vec<(f64, f64, f64)> = algos
            .iter()
            .enumerate()
            .filter_map(|(a, algo)| {
                groups
                    .get(&(algo.to_string(), scenario.to_string()))
                    .map(|v| (a as f64 - 0.4 + width * s as f64, v.0, v.1))
            })
            .collect();
        chart
            .draw_series(bars.iter().map(|&(x, m, _)| {
                Rectangle::new([(x, 0.0), (x + width * 0.92, m)], color.filled())
            }))
            .map_err(|e| anyhow::anyhow!("{e:?}"))?
            .label(scenario.to_string())
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 12, y + 5)], color.filled()));
        chart
            .draw_series(bars.iter().filter(|b| b.2 > 0.0).map(|&(x, m, ci)| {
                let c = x + width * 0.46;
                PathElement::new(
                    vec![(c, (m - ci).max(0.0)), (c, m + ci)],
                    BLACK.stroke_width(1),
                )
            }))
            .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 13))
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    root.present().map_err(|e| anyhow::anyhow!("{e:?}"))?;
    Ok(())
}

/// `roundup plot`.
pub fn run_plot(a: &PlotArgs) -> Result<()> {
    let runs: Vec<Run> = find_runs(&a.runs)?
        .iter()
        .map(|d| load(d, &a.metric))
        .collect::<Result<_>>()?;
    plot(&runs, &a.out, &a.metric)?;
    println!("wrote {}", a.out.display());
    Ok(())
}

/// `roundup report`.
pub fn run_report(a: &ReportArgs) -> Result<()> {
    let runs: Vec<Run> = find_runs(&a.runs)?
        .iter()
        .map(|d| load(d, "charts/success_rate"))
        .collect::<Result<_>>()?;
    let done: Vec<&Run> = runs.iter().filter(|r| r.summary.is_some()).collect();
    let mut rows = vec![];
    for r in &done {
        let s = r.summary.as_ref().expect("filtered");
        let ev = &s["final_eval"];
        rows.push(serde_json::json!({
            "algo": r.algo, "variant": r.variant, "scenario": r.scenario, "seed": r.seed, "episodes": s["episodes"],
            "success_rate": ev["success_rate"], "mean_steps": ev["mean_steps"], "wall_s": s["wall_s"],
            "targets_captured": ev["mean_captured"],
            "train_success_last100": s["train_success_last100"], "updates": s["updates"],
            "run_dir": r.dir.display().to_string(),
        }));
    }
    let png = a.out.with_extension("png");
    plot(&runs, &png, "charts/success_rate")?;
    let steps_png = a.out.with_extension("steps.png");
    plot_steps(&rows, &steps_png)?;
    let json_path = a.out.with_extension("json");
    std::fs::write(&json_path, serde_json::to_string_pretty(&rows)? + "\n")?;
    let marl_path = a.out.with_extension("marl_eval.json");
    std::fs::write(&marl_path, marl_eval_json(&done))?;
    let command = std::env::args().collect::<Vec<_>>().join(" ");
    let mut md = String::new();
    md.push_str(&format!(
        "Generated by `{command}` from the run directories listed below.\n\n"
    ));
    md.push_str("Final evaluation: 200 greedy episodes on fixed evaluation seeds after training; mean steps over successful episodes; captured: mean targets rounded up per episode (success needs all; – in runs made before it was recorded); wall-clock time of the whole run.\n\n");
    md.push_str(
        "Variant: the config keys that differ from the defaults (`TrainConfig::default()`).\n\n",
    );
    md.push_str("| algo | variant | scenario | seed | episodes | success | captured | mean steps | train success (last 100) | updates | wall s |\n|---|---|---|---|---|---|---|---|---|---|---|\n");
    for r in &rows {
        let steps = r["mean_steps"]
            .as_f64()
            .map(|s| format!("{s:.1}"))
            .unwrap_or("–".into());
        md.push_str(&format!(
            "| {} | {} | {} | {} | {} | {:.1} % | {} | {} | {:.1} % | {} | {:.0} |\n",
            r["algo"].as_str().unwrap_or(""),
            r["variant"].as_str().unwrap_or(""),
            r["scenario"].as_str().unwrap_or(""),
            r["seed"],
            r["episodes"],
            100.0 * r["success_rate"].as_f64().unwrap_or(0.0),
            r["targets_captured"]
                .as_f64()
                .map(|c| format!("{c:.2}"))
                .unwrap_or("–".into()),
            steps,
            100.0 * r["train_success_last100"].as_f64().unwrap_or(0.0),
            r["updates"],
            r["wall_s"].as_f64().unwrap_or(0.0)
        ));
    }
    let scenarios: std::collections::BTreeSet<&str> =
        rows.iter().filter_map(|r| r["scenario"].as_str()).collect();
    let mut by_algo: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    // Each table group's key into `steps_by_group`.
    let mut group_of: BTreeMap<String, (String, String)> = BTreeMap::new();
    for r in &rows {
        let text = |k: &str| r[k].as_str().unwrap_or("").to_string();
        let scenario = text("scenario");
        let key = label(
            &text("algo"),
            &text("variant"),
            (scenarios.len() > 1).then_some(scenario.as_str()),
        );
        group_of.insert(
            key.clone(),
            steps_key(&text("algo"), &text("variant"), &scenario),
        );
        by_algo
            .entry(key)
            .or_default()
            .push(r["success_rate"].as_f64().unwrap_or(0.0));
    }
    let steps = steps_by_group(&rows);
    md.push_str(
        "\n| algo [variant] | seeds | final success, mean ± 95% CI (Student t) | mean steps (seeds with a success) |\n|---|---|---|---|\n",
    );
    for (algo, xs) in &by_algo {
        let (m, ci) = mean_ci(xs);
        // One seed has no interval: say so rather than print ± 0.
        let ci = if xs.len() < 2 {
            "(one seed, no interval)".to_string()
        } else {
            format!("± {:.1}", 100.0 * ci)
        };
        let mean_steps = match steps.get(&group_of[algo]) {
            Some(&(m, _, 1)) => format!("{m:.1}"),
            Some(&(m, ci, _)) => format!("{m:.1} ± {ci:.1}"),
            None => "–".into(),
        };
        md.push_str(&format!(
            "| {algo} | {} | {:.1} % {ci} | {mean_steps} |\n",
            xs.len(),
            100.0 * m
        ));
    }
    let unfinished: Vec<String> = runs
        .iter()
        .filter(|r| r.summary.is_none())
        .map(|r| r.dir.display().to_string())
        .collect();
    if !unfinished.is_empty() {
        md.push_str(&format!(
            "\nUnfinished runs (no summary.json, left out of the tables): {}\n",
            unfinished.join(", ")
        ));
    }
    md.push_str(&format!(
        "\nCurves: `{}` (training success, 100-episode moving average); mean steps by algorithm and scenario (Fig. 16): `{}`.\n",
        png.display(),
        steps_png.display()
    ));
    let md_path = a.out.with_extension("md");
    std::fs::write(&md_path, md)?;
    println!(
        "wrote {}, {}, {}, {}, {}",
        md_path.display(),
        json_path.display(),
        png.display(),
        steps_png.display(),
        marl_path.display()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use roundup_learn::{Algo, Assignment, TrainConfig};

    #[test]
    fn confidence_intervals_over_few_seeds_use_students_t() {
        // Two seeds, 45.5 and 44.0: s = 1.0607, s/sqrt(2) = 0.75, t(1) = 12.706.
        let (m, h) = mean_ci(&[45.5, 44.0]);
        assert!((m - 44.75).abs() < 1e-12);
        assert!((h - 12.706 * 0.75).abs() < 1e-9, "{h}");
        // Five seeds: t(4) = 2.776, not 1.96.
        let xs = [56.5, 46.5, 55.0, 44.5, 45.5];
        let (m, h) = mean_ci(&xs);
        let s = (xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / 4.0).sqrt();
        assert!((h - 2.776 * s / 5f64.sqrt()).abs() < 1e-9);
        assert_eq!(mean_ci(&[0.3]).1, 0.0, "one seed has no interval");
        assert_eq!(t975(100), 1.96);
    }

    #[test]
    fn mean_steps_are_grouped_by_algorithm_and_scenario_without_runs_that_never_succeed() {
        let row = |algo: &str, scenario: &str, steps: Option<f64>| serde_json::json!({"algo": algo, "variant": "", "scenario": scenario, "mean_steps": steps});
        let rows = [
            row("vdn", "s2", Some(100.0)),
            row("vdn", "s2", Some(120.0)),
            row("vdn", "s2", None),
            row("vdn", "s3", Some(150.0)),
            row("hccl", "s2", None),
        ];
        let g = steps_by_group(&rows);
        let (m, ci, n) = g[&("vdn".to_string(), "s2".to_string())];
        assert_eq!((m, n), (110.0, 2));
        assert!((ci - 12.706 * 10.0).abs() < 1e-9, "{ci}");
        assert_eq!(g[&("vdn".to_string(), "s3".to_string())], (150.0, 0.0, 1));
        assert!(!g.contains_key(&("hccl".to_string(), "s2".to_string())));
        // Runs against learned targets are a setting of the scenario, beside the scripted one.
        let learned = serde_json::json!({"algo": "hccl", "variant": "targets=learned, train_every=8",
            "scenario": "s2", "mean_steps": 90.0});
        let g = steps_by_group(&[learned]);
        assert_eq!(
            g.keys().next().unwrap(),
            &(
                "hccl [train_every=8]".to_string(),
                "s2, learned targets".to_string()
            )
        );
    }

    #[test]
    fn marl_eval_export_has_the_environment_task_algorithm_run_step_layout() {
        let run = Run {
            dir: "r".into(),
            algo: "vdn".into(),
            variant: "n_step=5, train_every=2".into(),
            scenario: "s2-simple-v1".into(),
            seed: 3,
            curve: vec![],
            evals: vec![
                serde_json::json!({"env_step": 100, "success_rate": 0.25, "mean_return": -3.0}),
                serde_json::json!({"env_step": 200, "success_rate": 0.5, "mean_return": -2.0}),
            ],
            summary: Some(
                serde_json::json!({"final_eval": {"success_rate": 0.4, "mean_return": -2.5}}),
            ),
        };
        let text = marl_eval_json(&[&run]);
        assert!(
            text.find("\"step_1\"") < text.find("\"absolute_metrics\""),
            "in order"
        );
        let j: serde_json::Value = serde_json::from_str(&text).unwrap();
        let r = &j["roundup"]["s2-simple-v1"]["vdn [n_step=5; train_every=2]"]["seed_3"];
        assert_eq!(r["step_1"]["step_count"], 200);
        assert_eq!(r["step_1"]["success_rate"], serde_json::json!([0.5]));
        assert_eq!(r["absolute_metrics"]["return"], serde_json::json!([-2.5]));
        assert_eq!(
            r.as_object().unwrap().len(),
            3,
            "two steps and the absolute metrics"
        );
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
            "",
            "algo, seed and episodes are bookkeeping"
        );
        let mut ablation = TrainConfig {
            train_every: 8,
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
}
