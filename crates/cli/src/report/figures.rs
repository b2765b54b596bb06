//! The report's figures: success curves with a CI band (Fig. 15) and mean-steps bars
//! (Fig. 16), drawn with plotters and the bundled font.

use anyhow::Result;
use plotters::prelude::*;
use std::collections::BTreeMap;
use std::path::Path;

use roundup_render::ensure_font;

use super::runs::{label, Run};
use super::stats::{mean_ci, steps_by_group};

/// A plotters error as an anyhow error, in words (not Rust's Debug form).
fn err<E: std::fmt::Display>(e: E) -> anyhow::Error {
    anyhow::anyhow!("drawing failed: {e}")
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

/// The curves' groups, named as the report's summary table names them: by algorithm and
/// variant, and by scenario too where the runs come from more than one (a Table 4 report
/// holds HCCL on three reward settings, each its own scenario id).
fn curve_groups(runs: &[Run]) -> BTreeMap<String, Vec<&Run>> {
    let several = one_scenario(runs).is_none();
    let mut groups: BTreeMap<String, Vec<&Run>> = BTreeMap::new();
    for r in runs {
        groups
            .entry(label(
                &r.algo,
                &r.variant,
                several.then_some(r.scenario.as_str()),
            ))
            .or_default()
            .push(r);
    }
    groups
}

/// The scenario of all `runs`, or `None` where they come from more than one (or none).
fn one_scenario(runs: &[Run]) -> Option<&str> {
    let first = runs.first()?.scenario.as_str();
    runs.iter().all(|r| r.scenario == first).then_some(first)
}

/// Fig. 15: the mean of `metric` over the seeds of each learner, with its 95 % CI band.
pub(super) fn plot(runs: &[Run], out: &Path, metric: &str) -> Result<()> {
    ensure_font();
    let groups = curve_groups(runs);
    let max_ep = runs
        .iter()
        .flat_map(|r| r.curve.iter().map(|p| p.0))
        .fold(1.0, f64::max);
    let root = BitMapBackend::new(out, (900, 560)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    // Runs of several scenarios: each group's label names its scenario.
    let on = one_scenario(runs).map_or(String::new(), |s| format!(" on {s}"));
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!("{metric}{on} (mean and 95% CI over seeds)"),
            ("sans-serif", 18),
        )
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(48)
        .build_cartesian_2d(0.0..max_ep, 0.0..1.0)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("training episode")
        .x_label_formatter(&|x| format!("{x:.0}"))
        .y_desc(metric)
        .label_style(("sans-serif", 13))
        .draw()
        .map_err(err)?;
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
                .map_err(err)?;
        }
        chart
            .draw_series(LineSeries::new(
                pts.iter().map(|p| (p.0, p.1)),
                color.stroke_width(2),
            ))
            .map_err(err)?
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
        .map_err(err)?;
    root.present().map_err(err)?;
    Ok(())
}

/// Fig. 16: grouped bars of the mean steps of successful evaluation episodes, one group per
/// algorithm, one bar per scenario, with the 95 % CI over seeds as an error bar.
pub(super) fn plot_steps(rows: &[serde_json::Value], out: &Path) -> Result<()> {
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
    root.fill(&WHITE).map_err(err)?;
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
        .map_err(err)?;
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
        .map_err(err)?;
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
            .map_err(err)?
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
            .map_err(err)?;
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 13))
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(err)?;
    root.present().map_err(err)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(algo: &str, scenario: &str, seed: u64) -> Run {
        Run {
            dir: format!("{scenario}__{algo}__{seed}").into(),
            algo: algo.into(),
            variant: String::new(),
            scenario: scenario.into(),
            scenario_cfg: roundup_env::registry::roundup_scenario("s2-simple-v4")
                .expect("registered"),
            seed,
            curve: vec![(1.0, 0.5)],
            evals: vec![],
            summary: None,
        }
    }

    /// Regression: the curves pooled every run of one algorithm, whatever its scenario, and
    /// titled the figure with the first run's scenario (HCCL at three reward settings, each
    /// its own scenario id, became one curve), while the summary table kept them apart.
    #[test]
    fn curves_of_runs_on_different_scenarios_are_not_pooled() {
        let runs = vec![
            run("hccl", "s2-simple-v4", 0),
            run("hccl", "s2-simple-v4", 1),
            run("hccl", "s2-simple-v4-w08_02", 0),
        ];
        let groups = curve_groups(&runs);
        let sizes: Vec<(&str, usize)> = groups.iter().map(|(k, v)| (k.as_str(), v.len())).collect();
        assert_eq!(
            sizes,
            vec![
                ("hccl on s2-simple-v4", 2),
                ("hccl on s2-simple-v4-w08_02", 1)
            ]
        );
        let one = curve_groups(&runs[..2]);
        assert_eq!(one.keys().collect::<Vec<_>>(), vec!["hccl"]);
    }
}
