//! Helpers shared by the run-directory tests (`resume.rs`, `run_dir_guard.rs`).
#![allow(dead_code)] // each test file uses its own subset

use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use roundup_env::registry::roundup_scenario;
use roundup_env::ScenarioConfig;
use roundup_learn::error::LearnError;
use roundup_learn::trainer::{train, Progress};
use roundup_learn::{cpu_device, Algo, TrainConfig};

/// A run small enough for a test: 25-step episodes, a checkpoint every 2 episodes, a replay
/// smaller than the run (so the ring wraps before the checkpoint).
pub fn tiny(algo: Algo, episodes: usize) -> (TrainConfig, ScenarioConfig) {
    let mut scenario = roundup_scenario("s2-simple-v0").unwrap();
    scenario.max_steps = 25;
    let cfg = TrainConfig {
        algo,
        episodes,
        warmup: 30,
        train_every: 1,
        batch_size: 8,
        buffer_size: 60,
        eval_every: 2,
        eval_episodes: 1,
        final_eval_episodes: 2,
        checkpoint_every: 2,
        target_update_episodes: 2,
        ..Default::default()
    };
    (cfg, scenario)
}

/// A progress callback that never stops the run.
pub fn go(_: Progress) -> ControlFlow<()> {
    ControlFlow::Continue(())
}

/// Trains `cfg` under `root` and stops it after episode `stop` as a kill would; returns the
/// run directory and the episode the interruption reports.
pub fn train_stopped_after(
    cfg: &TrainConfig,
    scenario: &ScenarioConfig,
    root: &Path,
    stop: usize,
) -> (PathBuf, usize) {
    let err = train(cfg, scenario, root, "test", &cpu_device(), &mut |p| {
        if p.episode == stop {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    })
    .unwrap_err();
    let LearnError::Interrupted { run_dir, episode } = err else {
        panic!("{:?}: expected Interrupted, got {err}", cfg.algo)
    };
    (PathBuf::from(run_dir), episode)
}
