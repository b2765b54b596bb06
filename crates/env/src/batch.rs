//! B roundup environments stepped together, with auto-reset and contiguous output
//! buffers (`[B, N, obs_dim]`, `[B, N]`, …), so learners and benchmarks can use thousands.
//!
//! Each environment keeps its own seeded streams: episode `e` of environment `b` is reset
//! from `mix_seed(seed, b·2³² + e)`, so a batch is reproducible whatever the thread count.
//! With `parallel = true`, environments are stepped on the rayon pool.

use rayon::prelude::*;

use crate::config::ScenarioConfig;
use crate::env::RoundupEnv;
use crate::error::{EnvError, Result};
use crate::rng::mix_seed;

/// Summary of an episode that ended in the last `step`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EpisodeEnd {
    /// All targets rounded up.
    pub success: bool,
    /// Steps the episode lasted.
    pub steps: usize,
    /// Sum over steps of the mean per-UAV reward.
    pub mean_return: f64,
}

/// One environment of the batch and its episode bookkeeping.
#[derive(Debug, Clone)]
struct Slot {
    env: RoundupEnv,
    /// Reset seeds derive from `(seed, index, episode)`.
    seed: u64,
    index: u64,
    episode: u64,
    ret: f64,
    terminal: bool,
    truncated: bool,
    ended: Option<EpisodeEnd>,
}

impl Slot {
    fn reset_seed(&self) -> u64 {
        mix_seed(self.seed, (self.index << 32) + self.episode)
    }

    /// Steps, auto-resets if done, and writes the outputs into this slot's rows.
    fn step(
        &mut self,
        actions: &[u8],
        obs: &mut [f32],
        state: &mut [f32],
        rewards: &mut [f32],
    ) -> Result<()> {
        let out = self.env.step(actions)?;
        let n = rewards.len() as f64;
        self.ret += self.env.rewards().iter().map(|&r| r as f64).sum::<f64>() / n;
        rewards.copy_from_slice(self.env.rewards());
        self.terminal = out.terminal;
        self.truncated = out.truncated;
        self.ended = None;
        if out.done() {
            self.ended = Some(EpisodeEnd {
                success: out.terminal,
                steps: self.env.t(),
                mean_return: self.ret,
            });
            self.episode += 1;
            self.ret = 0.0;
            let s = self.reset_seed();
            self.env.reset(s)?;
        }
        obs.copy_from_slice(self.env.obs());
        state.copy_from_slice(self.env.state());
        Ok(())
    }
}

/// A batch of environments (see the module doc).
pub struct BatchEnv {
    slots: Vec<Slot>,
    n: usize,
    obs: Vec<f32>,
    state: Vec<f32>,
    rewards: Vec<f32>,
    terminal: Vec<bool>,
    truncated: Vec<bool>,
    ended: Vec<Option<EpisodeEnd>>,
    parallel: bool,
}

impl BatchEnv {
    /// A generous estimate of the memory one environment of the batch takes (its slot, its
    /// bodies and buffers, its rows of the batch's observation and state), for the check
    /// made before a batch is allocated.
    pub fn bytes_per_env(cfg: &ScenarioConfig) -> u128 {
        let bodies = (cfg.uavs + cfg.targets + cfg.obstacles) as u128;
        let rows = (cfg.uavs * cfg.obs_dim() + cfg.state_dim()) as u128;
        std::mem::size_of::<Slot>() as u128 + 8 * (3 * rows + 64 * bodies) + 4096
    }

    /// `b` copies of the scenario, reset from `seed` (refused when they cannot fit in memory).
    pub fn new(cfg: &ScenarioConfig, b: usize, seed: u64, parallel: bool) -> Result<Self> {
        if b == 0 {
            return Err(crate::error::invalid("envs", b, "an integer >= 1"));
        }
        let proto = RoundupEnv::new(cfg.clone())?;
        let (n, od, sd) = (proto.n_uavs(), proto.obs_dim(), proto.state_dim());
        crate::limits::check_fits("envs", b, b as u128 * Self::bytes_per_env(cfg))?;
        let mut slots = Vec::with_capacity(b);
        let mut obs = vec![0.0; b * n * od];
        let mut state = vec![0.0; b * sd];
        for i in 0..b {
            let mut slot = Slot {
                env: proto.clone(),
                seed,
                index: i as u64,
                episode: 0,
                ret: 0.0,
                terminal: false,
                truncated: false,
                ended: None,
            };
            let s = slot.reset_seed();
            slot.env.reset(s)?;
            obs[i * n * od..(i + 1) * n * od].copy_from_slice(slot.env.obs());
            state[i * sd..(i + 1) * sd].copy_from_slice(slot.env.state());
            slots.push(slot);
        }
        Ok(Self {
            slots,
            n,
            obs,
            state,
            rewards: vec![0.0; b * n],
            terminal: vec![false; b],
            truncated: vec![false; b],
            ended: vec![None; b],
            parallel,
        })
    }

    /// Steps every environment with `actions` (`[B, N]`, row-major). Finished environments
    /// are reset at once; their episode summary is in [`Self::ended`] until the next step.
    pub fn step(&mut self, actions: &[u8]) -> Result<()> {
        let (b, n) = (self.slots.len(), self.n);
        if actions.len() != b * n {
            return Err(EnvError::InvalidAction {
                who: "uav",
                detail: format!("expected B·N = {} actions, got {}", b * n, actions.len()),
            });
        }
        let od = self.obs.len() / b;
        let sd = self.state.len() / b;
        if self.parallel {
            self.slots
                .par_iter_mut()
                .zip(actions.par_chunks(n))
                .zip(self.obs.par_chunks_mut(od))
                .zip(self.state.par_chunks_mut(sd))
                .zip(self.rewards.par_chunks_mut(n))
                .try_for_each(|((((slot, a), o), s), r)| slot.step(a, o, s, r))?;
        } else {
            self.slots
                .iter_mut()
                .zip(actions.chunks(n))
                .zip(self.obs.chunks_mut(od))
                .zip(self.state.chunks_mut(sd))
                .zip(self.rewards.chunks_mut(n))
                .try_for_each(|((((slot, a), o), s), r)| slot.step(a, o, s, r))?;
        }
        for (i, slot) in self.slots.iter().enumerate() {
            self.terminal[i] = slot.terminal;
            self.truncated[i] = slot.truncated;
            self.ended[i] = slot.ended;
        }
        Ok(())
    }

    /// Number of environments B.
    pub fn len(&self) -> usize {
        self.slots.len()
    }
    /// Whether the batch is empty (never: B ≥ 1).
    pub fn is_empty(&self) -> bool {
        self.slots.is_empty()
    }
    /// Observations `[B, N, obs_dim]` (after auto-reset for finished environments).
    pub fn obs(&self) -> &[f32] {
        &self.obs
    }
    /// Global states `[B, state_dim]`.
    pub fn state(&self) -> &[f32] {
        &self.state
    }
    /// Rewards of the last step `[B, N]`.
    pub fn rewards(&self) -> &[f32] {
        &self.rewards
    }
    /// Terminal flags of the last step `[B]`.
    pub fn terminal(&self) -> &[bool] {
        &self.terminal
    }
    /// Truncation flags of the last step `[B]`.
    pub fn truncated(&self) -> &[bool] {
        &self.truncated
    }
    /// Episodes that ended in the last step, per environment.
    pub fn ended(&self) -> &[Option<EpisodeEnd>] {
        &self.ended
    }
    /// Environment `i` (read-only), e.g. for scripted policies or rendering.
    pub fn env(&self, i: usize) -> &RoundupEnv {
        &self.slots[i].env
    }
}
