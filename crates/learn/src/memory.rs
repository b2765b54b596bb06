//! Admission of a run: the memory it is estimated to need, checked before anything is
//! allocated (a run that cannot fit is refused with the estimate, never aborted later).

use roundup_env::ScenarioConfig;

use crate::config::{TargetMode, TrainConfig};
use crate::error::{LearnError, Result};
use crate::replay::ReplayBuffer;

/// The memory a run of `cfg` on `scenario` is estimated to need, in bytes: the replay buffers at
/// capacity (UAVs, and targets when learned) and a generous bound for the networks, their
/// target copies, gradients, Adam moments and a minibatch's activations.
pub fn estimated_memory(cfg: &TrainConfig, scenario: &ScenarioConfig) -> u128 {
    let (n, od, sd) = (scenario.uavs, scenario.obs_dim(), scenario.state_dim());
    let mut replay = cfg.buffer_size as u128 * ReplayBuffer::bytes_per_row(n, od, sd);
    if cfg.targets == TargetMode::Learned {
        replay += cfg.buffer_size as u128
            * ReplayBuffer::bytes_per_row(scenario.targets, scenario.target_obs_dim(), sd);
    }
    let h = [
        cfg.hidden,
        cfg.maddpg.critic_hidden,
        cfg.qmix.hyper,
        cfg.qmix.embed,
        cfg.ncc.cognition_dim,
        cfg.hccl.attention_dim,
        cfg.hccl.lstm_hidden * 2,
        cfg.hccl.gat_dim,
    ]
    .into_iter()
    .max()
    .unwrap_or(1) as u128;
    // The widest input any network reads: the state with every agent's observation and action.
    let width = (sd + n * (od + roundup_env::N_ACTIONS) + 4 * h as usize) as u128;
    let params = 8 * (width * h + h * h);
    // Parameters, target copy, gradient, two Adam moments, spares for autodiff: 8 copies.
    let nets = 8 * 4 * params;
    let activations = 16 * 4 * cfg.batch_size as u128 * n as u128 * (width + h);
    replay + nets + activations
}

/// Bytes of memory available to a new run: `max_memory_mib`, or `MemAvailable` of
/// /proc/meminfo (`None` where neither is known: no check).
fn memory_limit(cfg: &TrainConfig) -> Option<u128> {
    if cfg.max_memory_mib > 0 {
        return Some(cfg.max_memory_mib as u128 * 1024 * 1024);
    }
    roundup_env::limits::available_memory()
}

/// Refuses, before anything is allocated, a run that cannot fit in memory.
pub fn check_memory(cfg: &TrainConfig, scenario: &ScenarioConfig) -> Result<()> {
    // From the sizes alone: building the environment would allocate before the check.
    scenario.validate()?;
    let need = estimated_memory(cfg, scenario);
    if let Some(limit) = memory_limit(cfg) {
        if need > limit {
            let gib = |b: u128| b as f64 / (1u128 << 30) as f64;
            return Err(LearnError::InvalidConfig {
                field: "buffer_size / hidden / scenario size".into(),
                value: format!(
                    "an estimated {:.1} GiB (replay of {} transitions of {} bytes, networks of width up to {})",
                    gib(need),
                    cfg.buffer_size,
                    ReplayBuffer::bytes_per_row(scenario.uavs, scenario.obs_dim(), scenario.state_dim()),
                    [cfg.hidden, cfg.maddpg.critic_hidden].into_iter().max().unwrap_or(0),
                ),
                allowed: format!(
                    "at most {:.1} GiB ({}); lower buffer_size or hidden, or raise max_memory_mib",
                    gib(limit),
                    if cfg.max_memory_mib > 0 { "max_memory_mib" } else { "the memory available on this machine" }
                ),
            });
        }
    }
    Ok(())
}
