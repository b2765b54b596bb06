//! B roundup environments stepped together, with auto-reset and contiguous output
//! buffers (`[B, N, obs_dim]`, `[B, N]`, …), so learners and benchmarks can use thousands.
//!
//! Each environment keeps its own seeded streams: episode `e` of environment `b` is reset
//! from `mix_seed(seed, b·2³² + e)`, so a batch is reproducible whatever the thread count.
//! With `parallel = true`, environments are stepped on the rayon pool.

use rayon::prelude::*;

use crate::config::ScenarioConfig;
use crate::env::{RoundupEnv, StepOutcome};
use crate::error::Result;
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

/// A batch of environments (see the module doc).
pub struct BatchEnv {
    envs: Vec<RoundupEnv>,
    seed: u64,
    episode: Vec<u64>,
    returns: Vec<f64>,
    obs: Vec<f32>,
    state: Vec<f32>,
    rewards: Vec<f32>,
    terminal: Vec<bool>,
    truncated: Vec<bool>,
    ended: Vec<Option<EpisodeEnd>>,
    parallel: bool,
}

impl BatchEnv {
    /// `b` copies of the scenario, reset from `seed`.
    pub fn new(cfg: &ScenarioConfig, b: usize, seed: u64, parallel: bool) -> Result<Self> {
        if b == 0 {
            return Err(crate::error::invalid("envs", b, "an integer >= 1"));
        }
        let proto = RoundupEnv::new(cfg.clone())?;
        let (n, od, sd) = (proto.n_uavs(), proto.obs_dim(), proto.state_dim());
        let mut me = Self {
            envs: vec![proto; b],
            seed,
            episode: vec![0; b],
            returns: vec![0.0; b],
            obs: vec![0.0; b * n * od],
            state: vec![0.0; b * sd],
            rewards: vec![0.0; b * n],
            terminal: vec![false; b],
            truncated: vec![false; b],
            ended: vec![None; b],
            parallel,
        };
        for i in 0..b {
            let s = mix_seed(seed, (i as u64) << 32);
            me.envs[i].reset(s)?;
            me.copy_out(i);
        }
        Ok(me)
    }

    fn copy_out(&mut self, i: usize) {
        let e = &self.envs[i];
        let (no, ns, nr) = (e.obs().len(), e.state().len(), e.rewards().len());
        self.obs[i * no..(i + 1) * no].copy_from_slice(e.obs());
        self.state[i * ns..(i + 1) * ns].copy_from_slice(e.state());
        self.rewards[i * nr..(i + 1) * nr].copy_from_slice(e.rewards());
    }

    /// Steps every environment with `actions` (`[B, N]`, row-major). Finished environments
    /// are reset at once; their episode summary is in [`Self::ended`] until the next step.
    pub fn step(&mut self, actions: &[u8]) -> Result<()> {
        let b = self.envs.len();
        let n = self.envs[0].n_uavs();
        if actions.len() != b * n {
            return Err(crate::error::EnvError::InvalidAction {
                who: "uav",
                detail: format!("expected B·N = {} actions, got {}", b * n, actions.len()),
            });
        }
        let od = self.envs[0].obs_dim();
        let sd = self.envs[0].state_dim();
        let seed = self.seed;
        let work = |(i, (((((env, acts), obs), state), rewards), (ep, ret))): (
            usize,
            (
                (
                    (((&mut RoundupEnv, &[u8]), &mut [f32]), &mut [f32]),
                    &mut [f32],
                ),
                (&mut u64, &mut f64),
            ),
        )|
         -> Result<(StepOutcome, Option<EpisodeEnd>)> {
            let out = env.step(acts)?;
            *ret += env.rewards().iter().map(|&r| r as f64).sum::<f64>() / n as f64;
            rewards.copy_from_slice(env.rewards());
            let mut end = None;
            if out.done() {
                end = Some(EpisodeEnd {
                    success: out.terminal,
                    steps: env.t(),
                    mean_return: *ret,
                });
                *ep += 1;
                *ret = 0.0;
                env.reset(mix_seed(seed, ((i as u64) << 32) + *ep))?;
            }
            obs.copy_from_slice(env.obs());
            state.copy_from_slice(env.state());
            Ok((out, end))
        };
        let parts = self
            .envs
            .iter_mut()
            .zip(actions.chunks(n))
            .zip(self.obs.chunks_mut(n * od))
            .zip(self.state.chunks_mut(sd))
            .zip(self.rewards.chunks_mut(n))
            .zip(self.episode.iter_mut().zip(self.returns.iter_mut()));
        let results: Vec<Result<(StepOutcome, Option<EpisodeEnd>)>> = if self.parallel {
            let parts: Vec<_> = parts.collect();
            parts.into_par_iter().enumerate().map(work).collect()
        } else {
            parts.enumerate().map(work).collect()
        };
        for (i, r) in results.into_iter().enumerate() {
            let (out, end) = r?;
            self.terminal[i] = out.terminal;
            self.truncated[i] = out.truncated;
            self.ended[i] = end;
        }
        Ok(())
    }

    /// Number of environments B.
    pub fn len(&self) -> usize {
        self.envs.len()
    }
    /// Whether the batch is empty (never: B ≥ 1).
    pub fn is_empty(&self) -> bool {
        self.envs.is_empty()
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
    /// The environments themselves (read-only), e.g. for scripted policies.
    pub fn envs(&self) -> &[RoundupEnv] {
        &self.envs
    }
}
