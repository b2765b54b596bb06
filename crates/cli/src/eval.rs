//! `roundup eval`: a trained run on the fixed evaluation episodes, greedy or exploring
//! (`--epsilon`), with the diagnostics of results/learnability.md (the scripted back-off of
//! `--unpin-after`, the discounted returns against the heuristic).

use anyhow::{bail, Result};
use clap::{Args, ValueEnum};
use roundup_env::registry;
use roundup_learn::trainer::load_trained;
use std::path::PathBuf;

use crate::train::device;

/// Arguments of `roundup eval`.
#[derive(Args, Debug)]
pub struct EvalArgs {
    /// A run directory written by `roundup train`.
    #[arg(long)]
    pub run: PathBuf,
    /// Greedy evaluation episodes (fixed evaluation seeds).
    #[arg(long, default_value_t = 200)]
    pub episodes: usize,
    /// Evaluate on this scenario (id or `.toml`) instead of the run's own; it must have the
    /// run's dimensions (UAVs, targets, obstacles: the networks' input sizes).
    #[arg(long)]
    pub scenario: Option<String>,
    /// Override a key of the evaluation scenario, e.g. `--scenario-set target.max_speed=1.0`
    /// (repeatable).
    #[arg(long = "scenario-set", value_name = "KEY=VALUE")]
    pub scenario_overrides: Vec<String>,
    /// Also measure the discounted returns (the run's γ) of the learner and of the scripted
    /// heuristic on the same episodes: does the reward prefer what the learner does?
    #[arg(long)]
    pub against_heuristic: bool,
    /// Diagnostic (not the learner's own play): once an active target has been pinned within
    /// `reward.round_wall_margin` (0.05 if 0) of a wall for this many steps, every UAV within
    /// `--unpin-reach` of it backs straight off for `--unpin-steps` steps
    /// (`roundup_env::unpin`): would a joint back-off free pinned targets? 0 = off.
    #[arg(long, default_value_t = 0)]
    pub unpin_after: usize,
    /// Steps each back-off lasts (with `--unpin-after`).
    #[arg(long, default_value_t = 10)]
    pub unpin_steps: usize,
    /// UAVs within this distance of a pinned target back off (with `--unpin-after`; the
    /// targets' perception range is 0.5).
    #[arg(long, default_value_t = 0.75)]
    pub unpin_reach: f64,
    /// Evaluate the learner's exploring policy instead of its greedy one: ε-greedy learners
    /// take a uniformly random action with probability E; the stochastic policies (MADDPG,
    /// HCCL) sample from their softmax (and HCCL its links) whenever E > 0, as in their
    /// rollouts. The draws come from the evaluation's seeded stream. 0 = greedy; in [0, 1].
    #[arg(long, default_value_t = 0.0)]
    pub epsilon: f64,
    /// Which noise `--epsilon` plays: `policy`, the learner's own exploring policy (above);
    /// `uniform`, the greedy action replaced by a uniformly random one with probability E,
    /// the same dither for every learner (the ε-greedy of the Q-learners, for the actors too).
    #[arg(long, value_enum, default_value_t = EvalNoise::Policy)]
    pub noise: EvalNoise,
    /// Finish with one JSON line: success_rate, mean_steps, mean_return.
    #[arg(long)]
    pub json: bool,
}

/// `roundup eval`.
pub fn run_eval(a: &EvalArgs) -> Result<()> {
    crate::cmdline::check_episodes(a.episodes)?;
    if !(0.0..=1.0).contains(&a.epsilon) {
        bail!("--epsilon {}: must be in [0, 1] (0 = greedy)", a.epsilon);
    }
    let (run_cfg, trained_on, learner, targets) = load_trained(&a.run, &device())?;
    let mut scenario = match &a.scenario {
        Some(id) => registry::roundup_scenario(id)?,
        None => trained_on.clone(),
    };
    if targets.is_some() {
        scenario.target.strategy = roundup_env::TargetStrategy::External;
    }
    let scenario = scenario.with_overrides(&a.scenario_overrides)?;
    let dims = |s: &roundup_env::ScenarioConfig| (s.uavs, s.targets, s.obstacles);
    if dims(&scenario) != dims(&trained_on) {
        bail!(
            "--scenario {}: {} UAVs, {} targets, {} obstacles, but the run was trained on {} with {} UAVs, {} targets, {} obstacles (the networks' input sizes): evaluate on a scenario of the same dimensions",
            scenario.id,
            scenario.uavs,
            scenario.targets,
            scenario.obstacles,
            trained_on.id,
            trained_on.uavs,
            trained_on.targets,
            trained_on.obstacles
        );
    }
    let calls = |s: &roundup_env::ScenarioConfig| s.uav.backoff_call_steps > 0;
    if calls(&scenario) != calls(&trained_on) {
        bail!(
            "the run was trained with uav.backoff_call_steps = {} ({} actions per UAV) but the evaluation scenario {} has {}: evaluate with a call action exactly where the policy has one (e.g. --scenario-set uav.backoff_call_steps={})",
            trained_on.uav.backoff_call_steps,
            roundup_env::N_ACTIONS + calls(&trained_on) as usize,
            scenario.id,
            scenario.uav.backoff_call_steps,
            trained_on.uav.backoff_call_steps
        );
    }
    // The diagnostic back-off (`--unpin-after`) plays over the learner's held decision.
    let mut unpin = (a.unpin_after > 0)
        .then(|| {
            roundup_env::unpin::UnpinBackoff::for_scenario(
                &scenario,
                a.unpin_after,
                a.unpin_steps,
                a.unpin_reach,
            )
        })
        .transpose()?;
    let k = run_cfg.action_repeat.max(1);
    let exploring = a.epsilon > 0.0;
    let mut decision = vec![0u8; scenario.uavs];
    // With --epsilon: how often the exploring action differs from the greedy one, over all
    // UAV decisions and over those of UAVs within the targets' perception range of a pinned
    // target (is the policy's own noise any use where the teams deadlock?).
    let mut greedy = vec![0u8; scenario.uavs];
    let mut noise = NoiseCount::default();
    let (margin, reach) = (
        roundup_env::backoff::pin_margin(&scenario),
        scenario.target.perception_range,
    );
    let ev = roundup_learn::eval::evaluate_policy(
        &scenario,
        a.episodes,
        targets.as_deref(),
        &mut |env, rng, out| {
            if env.t() % k == 0 {
                if exploring {
                    // A copy of the stream, so the diagnostic leaves the episodes unchanged.
                    learner.act(env.obs(), env.comm(), 0.0, &mut rng.clone(), &mut greedy);
                }
                match a.noise {
                    EvalNoise::Policy => {
                        learner.act(env.obs(), env.comm(), a.epsilon, rng, &mut decision)
                    }
                    EvalNoise::Uniform => {
                        learner.act(env.obs(), env.comm(), 0.0, rng, &mut decision);
                        if exploring {
                            uniform_dither(a.epsilon, env.n_actions(), rng, &mut decision);
                        }
                    }
                }
                if exploring {
                    noise.count(env, &greedy, &decision, margin, reach);
                }
            }
            out.copy_from_slice(&decision);
            if let Some(u) = unpin.as_mut() {
                if env.t() == 0 {
                    u.reset(env);
                }
                u.apply(env, out);
            }
        },
    )?;
    let unpin_overrides = unpin.as_ref().map(|u| u.overrides());
    outln!("run           {}", a.run.display());
    outln!("scenario      {}", scenario.id);
    if exploring {
        outln!(
            "policy        exploring, epsilon {}, {} noise (not greedy)",
            a.epsilon,
            a.noise.name()
        );
    }
    outln!("success_rate  {:.3}", ev.success_rate);
    outln!("mean_steps    {}", or_dash(ev.mean_steps, 1));
    outln!("mean_return   {:.2}", ev.mean_return);
    outln!("captured      {:.2} targets per episode", ev.mean_captured);
    outln!(
        "pinned        {:.3} of episodes end with an active target pressed against a wall",
        ev.pinned_at_end
    );
    outln!(
        "pinned ever   {:.3} of episodes hold a target at a wall for {} steps in a row; of those, {} end with every target rounded up",
        ev.pinned_ever,
        roundup_learn::eval::PIN_HOLD_STEPS,
        or_dash(ev.freed_after_pin, 3)
    );
    outln!(
        "lost          {} of the UAVs, in episodes that time out, see no target left to catch at the end",
        or_dash(ev.lost_at_end, 3)
    );
    if calls(&scenario) {
        outln!(
            "backoff calls {:.1} UAV-steps per episode moved by called back-offs",
            ev.backoff_moves
        );
    }
    if let Some(n) = unpin_overrides {
        outln!(
            "unpin         after {} pinned steps, {} steps back within {}: {n} UAV-steps overridden ({:.1} per episode)",
            a.unpin_after,
            a.unpin_steps,
            a.unpin_reach,
            n as f64 / a.episodes as f64
        );
    }
    if exploring {
        outln!(
            "noise         the exploring action differs from the greedy one in {:.1} % of UAV decisions, {:.1} % of those within {} of a pinned target ({} decisions)",
            100.0 * noise.share(),
            100.0 * noise.share_pinned(),
            reach,
            noise.pinned
        );
    }
    let mut compare = serde_json::Value::Null;
    if a.against_heuristic {
        if targets.is_some() {
            bail!("--against-heuristic needs scripted targets");
        }
        let k = run_cfg.action_repeat.max(1);
        let mut rng = roundup_env::rng::stream(0, roundup_env::rng::Stream::Policy);
        let learned = roundup_learn::eval::discounted_returns(
            &scenario,
            a.episodes,
            run_cfg.gamma,
            &mut |env, _, out| {
                if env.t() % k == 0 {
                    learner.act(env.obs(), env.comm(), 0.0, &mut rng, out);
                }
            },
        )?;
        let mut team = roundup_env::scripted::HeuristicTeam::new();
        let heuristic = roundup_learn::eval::discounted_returns(
            &scenario,
            a.episodes,
            run_cfg.gamma,
            &mut |env, first, out| {
                if first {
                    roundup_env::scripted::Team::reset(&mut team, env);
                }
                roundup_env::scripted::Team::act(&mut team, env, out);
            },
        )?;
        outln!(
            "\ndiscounted returns per UAV, gamma = {} (same {} episodes)",
            run_cfg.gamma,
            a.episodes
        );
        outln!("                    learner    heuristic");
        outln!(
            "success_rate        {:<10.3} {:.3}",
            learned.success_rate,
            heuristic.success_rate
        );
        outln!(
            "return from start   {:<10.2} {:.2}",
            learned.return_from_start,
            heuristic.return_from_start
        );
        outln!(
            "return to go (mean) {:<10.2} {:.2}",
            learned.return_to_go,
            heuristic.return_to_go
        );
        for ((name, l), (_, h)) in learned
            .components_per_step
            .iter()
            .zip(&heuristic.components_per_step)
        {
            outln!("  {name:<6} per step  {l:<10.3} {h:.3}");
        }
        compare = serde_json::json!({"learner": learned, "heuristic": heuristic});
    }
    if a.json {
        outln!(
            "{}",
            serde_json::json!({"run": a.run, "scenario": scenario.id, "episodes": ev.episodes, "epsilon": a.epsilon, "noise": a.noise.name(), "success_rate": ev.success_rate, "mean_steps": ev.mean_steps, "mean_return": ev.mean_return, "mean_captured": ev.mean_captured, "pinned_at_end": ev.pinned_at_end, "pinned_ever": ev.pinned_ever, "freed_after_pin": ev.freed_after_pin, "lost_at_end": ev.lost_at_end, "backoff_moves": ev.backoff_moves, "unpin_overrides": unpin_overrides, "noise_differs": exploring.then(|| noise.share()), "noise_differs_pinned": exploring.then(|| noise.share_pinned()), "against_heuristic": compare})
        );
    }
    Ok(())
}

/// Counts of exploring decisions that differ from the greedy ones (`roundup eval --epsilon`).
#[derive(Default)]
struct NoiseCount {
    /// UAV decisions.
    all: usize,
    /// Those whose exploring action differs from the greedy one.
    differ: usize,
    /// UAV decisions within reach of an active pinned target.
    pinned: usize,
    /// Those whose exploring action differs from the greedy one.
    differ_pinned: usize,
}

impl NoiseCount {
    fn count(
        &mut self,
        env: &roundup_env::RoundupEnv,
        greedy: &[u8],
        taken: &[u8],
        margin: f64,
        reach: f64,
    ) {
        let wall = env.config().world.half_width;
        for (i, p) in env.uav_pos().iter().enumerate() {
            let differs = greedy[i] != taken[i];
            let near_pinned = env.target_pos().iter().zip(env.active()).any(|(q, &on)| {
                on && roundup_env::backoff::is_pinned(*q, wall, margin)
                    && (p[0] - q[0]).hypot(p[1] - q[1]) <= reach
            });
            self.all += 1;
            self.differ += differs as usize;
            self.pinned += near_pinned as usize;
            self.differ_pinned += (near_pinned && differs) as usize;
        }
    }

    fn share(&self) -> f64 {
        self.differ as f64 / self.all.max(1) as f64
    }

    fn share_pinned(&self) -> f64 {
        self.differ_pinned as f64 / self.pinned.max(1) as f64
    }
}

/// The noise of an exploring evaluation (`roundup eval --noise`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum EvalNoise {
    /// The learner's own exploring policy at `--epsilon`.
    Policy,
    /// The greedy action, replaced by a uniformly random one with probability `--epsilon`.
    Uniform,
}

impl EvalNoise {
    /// The name `--noise` takes (clap's, so the two cannot drift apart).
    fn name(self) -> String {
        self.to_possible_value()
            .map(|v| v.get_name().to_string())
            .unwrap_or_default()
    }
}

/// Replaces each action by a uniformly random one of `n_actions` with probability `epsilon`.
fn uniform_dither(epsilon: f64, n_actions: usize, rng: &mut impl rand::RngExt, out: &mut [u8]) {
    for a in out.iter_mut() {
        if rng.random::<f64>() < epsilon {
            *a = rng.random_range(0..n_actions) as u8;
        }
    }
}

/// A figure that may be missing, with `digits` decimals, or "–".
fn or_dash(x: Option<f64>, digits: usize) -> String {
    x.map(|v| format!("{v:.digits$}")).unwrap_or("–".into())
}
