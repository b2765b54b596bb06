//! The marl-eval export of a report (`PREFIX.marl_eval.json`).

use super::runs::Run;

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
pub(super) fn marl_eval_json(runs: &[&Run]) -> String {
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
        // The final evaluation is `absolute_metrics` below, not a step of the curve.
        let periodic = r
            .evals
            .iter()
            .filter(|e| e["final"] != serde_json::Value::Bool(true));
        for (i, e) in periodic.enumerate() {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn marl_eval_export_has_the_environment_task_algorithm_run_step_layout() {
        let run = Run {
            dir: "r".into(),
            algo: "vdn".into(),
            variant: "n_step=5, train_every=2".into(),
            scenario: "s2-simple-v1".into(),
            scenario_cfg: roundup_env::ScenarioConfig::default(),
            seed: 3,
            curve: vec![],
            evals: vec![
                serde_json::json!({"env_step": 100, "success_rate": 0.25, "mean_return": -3.0}),
                serde_json::json!({"env_step": 200, "success_rate": 0.5, "mean_return": -2.0}),
                // The final evaluation's line: `absolute_metrics`, not a step.
                serde_json::json!({"env_step": 200, "success_rate": 0.4, "mean_return": -2.5, "final": true}),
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
}
