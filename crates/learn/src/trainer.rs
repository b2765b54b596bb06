//! The training loop shared by the value-based algorithms (spec §4.5, A40), and greedy
//! evaluation.
//!
//! rollout (ε-greedy) → replay → one update every `train_every` steps after `warmup` →
//! hard target copy every `target_update_episodes` → greedy evaluation every `eval_every`
//! episodes on fixed evaluation seeds → a final greedy evaluation. Metrics go to the run
//! directory (`metrics.csv`, `eval.jsonl`, `summary.json`); weights to `model.safetensors`.

use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::prelude::*;
use roundup_env::rng::{mix_seed, stream, Stream};
use roundup_env::{RoundupEnv, ScenarioConfig};
use serde::{Deserialize, Serialize};

use crate::config::TrainConfig;
use crate::error::Result;
use crate::learner::{build, Learner};
use crate::metrics::Metrics;
use crate::replay::{Batch, ReplayBuffer, TransitionRef};
use crate::run::RunDir;

/// Evaluation episodes use seeds `mix(EVAL_SEED, e)`, the same for every run and algorithm,
/// and disjoint in practice from training seeds.
pub const EVAL_SEED: u64 = 0x00E7_A15E_ED00_0001;

/// Result of a greedy evaluation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EvalResult {
    /// Episodes played.
    pub episodes: usize,
    /// Fraction with every target rounded up.
    pub success_rate: f64,
    /// Mean steps over successful episodes (NaN, serialised as null, if none).
    pub mean_steps: Option<f64>,
    /// Mean over episodes of the summed mean-per-UAV reward.
    pub mean_return: f64,
}

/// What a finished run reports (also written to `summary.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunSummary {
    /// Algorithm name.
    pub algo: String,
    /// Scenario id.
    pub scenario: String,
    /// Master seed.
    pub seed: u64,
    /// Training episodes.
    pub episodes: usize,
    /// Final greedy evaluation.
    pub final_eval: EvalResult,
    /// Training success rate over the last 100 episodes.
    pub train_success_last100: f64,
    /// Environment steps taken in training.
    pub env_steps: u64,
    /// Gradient updates taken.
    pub updates: u64,
    /// Wall-clock seconds of the whole run (training and evaluations).
    pub wall_s: f64,
    /// The run directory.
    pub run_dir: PathBuf,
}

/// Progress reported after every training episode (for a progress bar; the library prints
/// nothing itself).
#[derive(Debug, Clone, Copy)]
pub struct Progress {
    /// Episodes done.
    pub episode: usize,
    /// Episodes in total.
    pub episodes: usize,
    /// Training success rate, 100-episode moving average.
    pub success_rate: f64,
    /// Environment steps per second so far.
    pub sps: f64,
}

/// Greedy evaluation of `learner` on `episodes` fixed-seed episodes.
pub fn evaluate(
    learner: &dyn Learner,
    scenario: &ScenarioConfig,
    episodes: usize,
) -> Result<EvalResult> {
    let mut env = RoundupEnv::new(scenario.clone())?;
    let n = env.n_uavs();
    let mut actions = vec![0u8; n];
    // ε = 0: the exploration stream is drawn but never used.
    let mut rng = stream(EVAL_SEED, Stream::Policy);
    let (mut wins, mut steps, mut ret) = (0usize, 0usize, 0.0);
    for e in 0..episodes {
        env.reset(mix_seed(EVAL_SEED, e as u64))?;
        loop {
            learner.act(env.obs(), env.comm(), 0.0, &mut rng, &mut actions);
            let out = env.step(&actions)?;
            ret += env.rewards().iter().map(|&r| r as f64).sum::<f64>() / n as f64;
            if out.done() {
                if out.terminal {
                    wins += 1;
                    steps += env.t();
                }
                break;
            }
        }
    }
    Ok(EvalResult {
        episodes,
        success_rate: wins as f64 / episodes.max(1) as f64,
        mean_steps: (wins > 0).then(|| steps as f64 / wins as f64),
        mean_return: ret / episodes.max(1) as f64,
    })
}

/// Trains `cfg` on `scenario`, writing a run directory under `out_root`.
pub fn train(
    cfg: &TrainConfig,
    scenario: &ScenarioConfig,
    out_root: &Path,
    command_line: &str,
    device: &Device,
    progress: &mut dyn FnMut(Progress),
) -> Result<RunSummary> {
    cfg.validate()?;
    let t0 = Instant::now();
    let mut run = RunDir::create(out_root, cfg, scenario, command_line)?;
    let mut env = RoundupEnv::new(scenario.clone())?;
    let (n, od, sd) = (env.n_uavs(), env.obs_dim(), env.state_dim());
    let mut learner = build(
        cfg,
        &env,
        device,
        stream(mix_seed(cfg.seed, 1), Stream::Policy),
    );
    let mut buffer = ReplayBuffer::new(cfg.buffer_size, n, od, sd);
    let mut explore = stream(mix_seed(cfg.seed, 2), Stream::Policy);
    let mut sampler = stream(mix_seed(cfg.seed, 3), Stream::Policy);
    let mut batch = Batch::default();
    let mut actions = vec![0u8; n];
    let (mut obs, mut state, mut comm) = (vec![0f32; n * od], vec![0f32; sd], vec![0u8; n * n]);
    let mut recent: VecDeque<bool> = VecDeque::with_capacity(100);
    let mut env_steps: u64 = 0;
    let mut last_update = Metrics::default();
    for episode in 0..cfg.episodes {
        env.reset(mix_seed(cfg.seed, episode as u64))?;
        let eps = cfg.epsilon(episode);
        let (mut ret, mut comps) = (0.0, [0.0; roundup_env::reward::N_COMPONENTS]);
        let success = loop {
            obs.copy_from_slice(env.obs());
            state.copy_from_slice(env.state());
            comm.copy_from_slice(env.comm());
            learner.act(&obs, &comm, eps, &mut explore, &mut actions);
            let out = env.step(&actions)?;
            env_steps += 1;
            ret += env.rewards().iter().map(|&r| r as f64).sum::<f64>() / n as f64;
            for c in env.components() {
                for (s, v) in comps.iter_mut().zip(c.to_array()) {
                    *s += v / n as f64;
                }
            }
            buffer.push(&TransitionRef {
                obs: &obs,
                state: &state,
                comm: &comm,
                actions: &actions,
                rewards: env.rewards(),
                next_obs: env.obs(),
                next_state: env.state(),
                next_comm: env.comm(),
                terminal: out.terminal,
            });
            if buffer.len() >= cfg.warmup && env_steps % cfg.train_every as u64 == 0 {
                buffer.sample_into(&mut sampler, cfg.batch_size, &mut batch);
                last_update = learner.update(&batch);
            }
            if out.done() {
                break out.terminal;
            }
        };
        learner.end_episode(episode + 1);
        if recent.len() == 100 {
            recent.pop_front();
        }
        recent.push_back(success);
        let rate = recent.iter().filter(|&&s| s).count() as f64 / recent.len() as f64;
        let sps = env_steps as f64 / t0.elapsed().as_secs_f64();
        let mut m = last_update.clone();
        m.set("charts/episode_return", ret);
        m.set("charts/episode_steps", env.t() as f64);
        m.set("charts/success", success as u8 as f64);
        m.set(
            "charts/targets_captured",
            env.active().iter().filter(|a| !**a).count() as f64,
        );
        m.set("charts/success_rate", rate);
        m.set("charts/epsilon", eps);
        m.set("charts/sps", sps);
        for (name, v) in roundup_env::reward::COMPONENT_NAMES.iter().zip(comps) {
            m.set(component_metric(name), v);
        }
        run.log(env_steps, episode + 1, &m)?;
        if (episode + 1) % cfg.eval_every == 0 {
            let ev = evaluate(learner.as_ref(), scenario, cfg.eval_episodes)?;
            run.log_eval(env_steps, episode + 1, &ev)?;
        }
        if cfg.checkpoint_every > 0 && (episode + 1) % cfg.checkpoint_every == 0 {
            learner.save(&run.path().join("model.safetensors"))?;
        }
        progress(Progress {
            episode: episode + 1,
            episodes: cfg.episodes,
            success_rate: rate,
            sps,
        });
    }
    learner.save(&run.path().join("model.safetensors"))?;
    let final_eval = evaluate(learner.as_ref(), scenario, cfg.final_eval_episodes)?;
    run.log_eval(env_steps, cfg.episodes, &final_eval)?;
    let summary = RunSummary {
        algo: cfg.algo.name().into(),
        scenario: scenario.id.clone(),
        seed: cfg.seed,
        episodes: cfg.episodes,
        final_eval,
        train_success_last100: recent.iter().filter(|&&s| s).count() as f64
            / recent.len().max(1) as f64,
        env_steps,
        updates: learner.updates(),
        wall_s: t0.elapsed().as_secs_f64(),
        run_dir: run.path().to_path_buf(),
    };
    run.finish(&summary)?;
    Ok(summary)
}

fn component_metric(name: &str) -> &'static str {
    match name {
        "dist" => "rewards/dist",
        "coll" => "rewards/coll",
        "cross" => "rewards/cross",
        "round" => "rewards/round",
        _ => "rewards/succ",
    }
}
