//! `roundup scenarios` and `roundup simulate`.

use anyhow::{bail, Result};
use clap::Args;
use rayon::prelude::*;
use roundup_env::record::EpisodeRecord;
use roundup_env::registry::{self, Scenario, SCENARIOS};
use roundup_env::rng::mix_seed;
use roundup_env::scripted::{run_episode, team, EpisodeSummary, TEAMS};
use roundup_env::{RoundupEnv, ScenarioConfig};

/// Arguments of `roundup simulate`.
#[derive(Args, Debug)]
pub struct SimulateArgs {
    /// Scenario id (see `roundup scenarios`) or a path to a scenario `.toml` file.
    #[arg(long, default_value = roundup_env::registry::DEFAULT_SCENARIO)]
    pub scenario: String,
    /// Scripted team: `random` or `heuristic`.
    #[arg(long, default_value = "heuristic", value_parser = roundup_env::scripted::TEAMS)]
    pub policy: String,
    /// Number of episodes.
    #[arg(long, default_value_t = 200)]
    pub episodes: usize,
    /// Master seed; episode e is reset from mix(seed, e).
    #[arg(long, value_parser = crate::cmdline::parse_seed, default_value_t = 0)]
    pub seed: u64,
    /// Override a scenario key, e.g. `--scenario-set target.perception_range=0.6` (repeatable;
    /// `--set`, its former spelling, is kept as an alias: in `train` and `eval`, `--set` sets
    /// training keys).
    #[arg(long = "scenario-set", visible_alias = "set", value_name = "KEY=VALUE")]
    pub overrides: Vec<String>,
    /// Write the first episode's trajectory figure (PNG, SVG) and animation (GIF) here.
    #[arg(long)]
    pub render: Option<std::path::PathBuf>,
    /// Finish with one JSON line: scenario, policy, episodes, success_rate, mean_steps, mean_return.
    #[arg(long)]
    pub json: bool,
    /// Write episode 0 step by step as JSON lines here: a header (scenario, reset seed, first
    /// observations), then per step the actions, rewards, observations and outcome — what
    /// the Python bindings' episode is checked against, bit for bit.
    #[arg(long, value_name = "FILE")]
    pub trace: Option<std::path::PathBuf>,
}

/// Episode 0 of `a` as JSON lines (see `SimulateArgs::trace`).
fn write_trace(cfg: &ScenarioConfig, a: &SimulateArgs, path: &std::path::Path) -> Result<()> {
    use std::io::Write;
    let mut env = RoundupEnv::new(cfg.clone())?;
    let mut t = team(&a.policy, a.seed).expect("checked in play");
    let seed = mix_seed(a.seed, 0);
    env.reset(seed)?;
    t.reset(&env);
    // Built in memory (one episode) and written atomically: never half a trace on disk.
    let mut out: Vec<u8> = Vec::new();
    let j = serde_json::json!({"scenario": cfg.id, "reset_seed": seed, "obs": env.obs()});
    writeln!(out, "{j}")?;
    let mut actions = vec![0u8; env.n_uavs()];
    loop {
        t.act(&env, &mut actions);
        let o = env.step(&actions)?;
        let j = serde_json::json!({
            "t": env.t(), "actions": actions, "rewards": env.rewards(), "obs": env.obs(),
            "terminal": o.terminal, "truncated": o.truncated, "captured_now": o.captured_now,
        });
        writeln!(out, "{j}")?;
        if o.done() {
            break;
        }
    }
    crate::output::write_file(path, out)
}

/// Summary statistics of a set of episodes.
pub struct Stats {
    /// Fraction of successful episodes.
    pub success_rate: f64,
    /// Mean steps over successful episodes (NaN if none).
    pub mean_steps: f64,
    /// Mean return over all episodes.
    pub mean_return: f64,
}

/// Success rate, mean steps to success, mean return.
pub fn stats(eps: &[EpisodeSummary]) -> Stats {
    let wins: Vec<&EpisodeSummary> = eps.iter().filter(|e| e.success).collect();
    Stats {
        success_rate: wins.len() as f64 / eps.len().max(1) as f64,
        mean_steps: if wins.is_empty() {
            f64::NAN
        } else {
            wins.iter().map(|e| e.steps as f64).sum::<f64>() / wins.len() as f64
        },
        mean_return: eps.iter().map(|e| e.mean_return).sum::<f64>() / eps.len().max(1) as f64,
    }
}

/// Plays `episodes` episodes of `policy` in parallel; episode e uses seed mix(seed, e).
pub fn play(
    cfg: &ScenarioConfig,
    policy: &str,
    episodes: usize,
    seed: u64,
) -> Result<Vec<EpisodeSummary>> {
    if team(policy, 0).is_none() {
        bail!("unknown policy `{policy}` (allowed: {})", TEAMS.join(", "));
    }
    let env = RoundupEnv::new(cfg.clone())?;
    (0..episodes)
        .into_par_iter()
        .map_init(
            || (env.clone(), team(policy, seed).expect("checked above")),
            |(env, t), e| {
                Ok(run_episode(
                    env,
                    t.as_mut(),
                    mix_seed(seed, e as u64),
                    None,
                )?)
            },
        )
        .collect()
}

/// `roundup simulate`.
pub fn run(a: &SimulateArgs) -> Result<()> {
    crate::cmdline::check_episodes(a.episodes)?;
    let cfg = registry::roundup_scenario(&a.scenario)?.with_overrides(&a.overrides)?;
    let t0 = std::time::Instant::now();
    let eps = play(&cfg, &a.policy, a.episodes, a.seed)?;
    let s = stats(&eps);
    outln!("scenario      {}", cfg.id);
    outln!("policy        {}", a.policy);
    outln!("episodes      {}", a.episodes);
    outln!("success_rate  {:.3}", s.success_rate);
    outln!(
        "mean_steps    {:.1}  (over successful episodes)",
        s.mean_steps
    );
    outln!("mean_return   {:.2}", s.mean_return);
    outln!("wall_s        {:.2}", t0.elapsed().as_secs_f64());
    if let Some(dir) = &a.render {
        let mut env = RoundupEnv::new(cfg.clone())?;
        let mut t = team(&a.policy, a.seed).expect("checked in play");
        // Render the first successful episode if there is one, else episode 0.
        let e = eps.iter().position(|e| e.success).unwrap_or(0);
        let mut rec = EpisodeRecord::default();
        run_episode(
            &mut env,
            t.as_mut(),
            mix_seed(a.seed, e as u64),
            Some(&mut rec),
        )?;
        let title = format!("{} · {} · seed {} (episode {e})", cfg.id, a.policy, a.seed);
        let files = roundup_render::render_episode(&rec, dir, &title)?;
        for f in files {
            outln!("wrote         {}", f.display());
        }
    }
    if let Some(path) = &a.trace {
        write_trace(&cfg, a, path)?;
        outln!("wrote         {}", path.display());
    }
    if a.json {
        let j = serde_json::json!({
            "scenario": cfg.id,
            "policy": a.policy,
            "episodes": a.episodes,
            "success_rate": s.success_rate,
            "mean_steps": if s.mean_steps.is_nan() { serde_json::Value::Null } else { s.mean_steps.into() },
            "mean_return": s.mean_return,
        });
        outln!("{j}");
    }
    Ok(())
}

/// `roundup scenarios`.
pub fn scenarios(show: Option<&str>) -> Result<()> {
    if let Some(id) = show {
        match registry::scenario(id)? {
            Scenario::Roundup(c) => out!("{}", c.to_toml_string()),
            Scenario::MpeTag(c) => out!("{}", toml::to_string(&c)?),
        }
        return Ok(());
    }
    outln!(
        "{:<14} {:>4} {:>4} {:>4} {:>10} {:>6} {:>6} {:>6} {:>6}  description",
        "id",
        "N",
        "K",
        "M",
        "strategy",
        "v_u",
        "v_t",
        "R_det",
        "R_tdet"
    );
    for (id, desc) in SCENARIOS {
        match registry::scenario(id)? {
            Scenario::Roundup(c) => outln!(
                "{:<14} {:>4} {:>4} {:>4} {:>10} {:>6} {:>6} {:>6} {:>6}  {}",
                id,
                c.uavs,
                c.targets,
                c.obstacles,
                c.target.strategy.name(),
                c.uav.max_speed,
                c.target.max_speed,
                c.uav.detection_range,
                c.target.perception_range,
                desc
            ),
            Scenario::MpeTag(c) => outln!(
                "{:<14} {:>4} {:>4} {:>4} {:>10} {:>6} {:>6} {:>6} {:>6}  {}",
                id,
                c.adversaries,
                c.good,
                c.obstacles,
                "learned",
                1.0,
                1.3,
                "-",
                "-",
                desc
            ),
        }
    }
    outln!("\nFull parameters: roundup scenarios --show ID. Any scenario can be a TOML file (see configs/scenarios/).");
    Ok(())
}
