//! Means and Student-t intervals over seeds, and the mean-steps groups of Fig. 16.

use std::collections::BTreeMap;

use super::runs::label;

/// Mean and 95 % confidence half-width of the mean of `xs`, with Student's t quantile for
/// `n − 1` degrees of freedom: a campaign has 2–5 seeds, where the normal 1.96 would
/// understate the interval (by 6.5× at 2 seeds, 1.4× at 5).
pub(super) fn mean_ci(xs: &[f64]) -> (f64, f64) {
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

/// The (learner, setting) of a run in Fig. 16: runs against co-trained targets
/// (`targets=learned`) are a setting of their scenario, not a variant of their learner, as
/// the paper's figure puts them.
pub(super) fn steps_key(algo: &str, variant: &str, scenario: &str) -> (String, String) {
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
pub(super) fn steps_by_group(
    rows: &[serde_json::Value],
) -> BTreeMap<(String, String), (f64, f64, usize)> {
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

/// `(seed, a − b)` for every seed that both `a` and `b` have, in seed order.
pub(super) fn paired_differences(
    a: &BTreeMap<u64, f64>,
    b: &BTreeMap<u64, f64>,
) -> Vec<(u64, f64)> {
    a.iter()
        .filter_map(|(s, x)| b.get(s).map(|y| (*s, x - y)))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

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
    fn paired_differences_use_only_the_seeds_both_groups_have() {
        let a: BTreeMap<u64, f64> = [(0, 0.665), (1, 0.61), (2, 0.515), (7, 0.9)].into();
        let b: BTreeMap<u64, f64> = [(0, 0.615), (1, 0.55), (2, 0.62), (3, 0.615)].into();
        let d = paired_differences(&a, &b);
        assert_eq!(d.iter().map(|x| x.0).collect::<Vec<_>>(), [0, 1, 2]);
        assert!((d[0].1 - 0.05).abs() < 1e-12 && (d[2].1 + 0.105).abs() < 1e-12);
        assert!(paired_differences(&a, &BTreeMap::new()).is_empty());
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
}
