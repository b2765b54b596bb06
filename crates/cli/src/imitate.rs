//! `roundup imitate`: behaviour cloning / DAgger of the heuristic from the UAVs' own
//! observations (issue 9: are the observations enough?).

use anyhow::Result;
use clap::Args;
use roundup_env::registry;
use roundup_learn::imitate::{imitate, ImitateConfig};

/// Arguments of `roundup imitate`.
#[derive(Args, Debug)]
pub struct ImitateArgs {
    /// Scenario id or `.toml` path (scripted targets).
    #[arg(long, default_value = roundup_env::registry::DEFAULT_SCENARIO)]
    pub scenario: String,
    /// Override a scenario key (repeatable).
    #[arg(long = "scenario-set", value_name = "KEY=VALUE")]
    pub scenario_overrides: Vec<String>,
    /// Seed of collection, mixing and initialisation.
    #[arg(long, value_parser = crate::cmdline::parse_seed, default_value_t = 0)]
    pub seed: u64,
    /// DAgger iterations after behaviour cloning (0 = behaviour cloning only).
    #[arg(long, default_value_t = 4)]
    pub dagger_iters: usize,
    /// Episodes collected per iteration.
    #[arg(long, default_value_t = 100)]
    pub episodes: usize,
    /// Gradient steps per iteration.
    #[arg(long, default_value_t = 4000)]
    pub steps: usize,
    /// Hidden width of the agent MLP.
    #[arg(long, default_value_t = 64)]
    pub hidden: usize,
    /// Greedy evaluation episodes after each iteration (the learners' evaluation seeds).
    #[arg(long, default_value_t = 200)]
    pub eval_episodes: usize,
    /// Write the final policy here as VDN/IDQN weights (`model.safetensors` form), for
    /// `roundup train --set init_weights=FILE`.
    #[arg(long, value_name = "FILE")]
    pub save_model: Option<std::path::PathBuf>,
    /// Finish with one JSON line: every iteration's report.
    #[arg(long)]
    pub json: bool,
}

/// Runs `roundup imitate`.
pub fn run(a: &ImitateArgs) -> Result<()> {
    let scenario =
        registry::roundup_scenario(&a.scenario)?.with_overrides(&a.scenario_overrides)?;
    let cfg = ImitateConfig {
        seed: a.seed,
        dagger_iters: a.dagger_iters,
        episodes: a.episodes,
        steps: a.steps,
        hidden: a.hidden,
        eval_episodes: a.eval_episodes,
        ..ImitateConfig::default()
    };
    outln!("iter  beta   rows     train_acc  collect_success  eval_success  eval_steps");
    let reports = imitate(
        &cfg,
        &scenario,
        &roundup_learn::cpu_device(),
        a.save_model.as_deref(),
        &mut |r| {
            outln!(
                "{:<5} {:<6.3} {:<8} {:<10.3} {:<16.3} {:<13.3} {}",
                r.iter,
                r.beta,
                r.rows,
                r.train_accuracy,
                r.collect_success,
                r.eval.success_rate,
                r.eval
                    .mean_steps
                    .map(|s| format!("{s:.1}"))
                    .unwrap_or("–".into())
            );
        },
    )?;
    if let Some(p) = &a.save_model {
        outln!("model         {}", p.display());
    }
    if a.json {
        outln!(
            "{}",
            serde_json::json!({"scenario": scenario.id, "config": cfg, "iterations": reports})
        );
    }
    Ok(())
}
