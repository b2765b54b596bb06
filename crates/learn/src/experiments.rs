//! The learnability study's switches in the training loop, gathered behind one hook so that
//! the loop itself ([`crate::trainer`]) reads as the paper's: none of them is in the paper,
//! and results/learnability.md measured each (most refuted: teacher episodes, guided starts,
//! the scripted joint back-off in training). All are off by default.
//!
//! * **Teacher episodes** (`teacher_every`, `teacher_until`): every k-th training episode is
//!   played by the scripted heuristic, its transitions stored as any other.
//! * **Guided starts** (`guide_episodes`, `guide_steps`; Jump-Start RL): the heuristic plays a
//!   random head start of each early episode, shrinking to 0 over `guide_episodes`.
//! * **Joint back-off** (`unpin_episodes`, `unpin_after`, `unpin_steps`, `unpin_reach`): in a
//!   shrinking share of the early episodes, the UAVs near a target pinned at a wall back off
//!   together (`roundup_env::unpin`).
//!
//! Every draw is a function of (seed, episode) on its own salted stream, so a resumed run
//! draws the same and no other stream moves.

use rand::RngExt;
use roundup_env::rng::{mix_seed, stream, Stream};
use roundup_env::scripted::{HeuristicTeam, Team};
use roundup_env::unpin::UnpinBackoff;
use roundup_env::{RoundupEnv, ScenarioConfig};

use crate::config::TrainConfig;
use crate::error::Result;
use crate::metrics::Metrics;

/// Salt of the guided-start draws' seeds (`guide_episodes`), apart from every other stream.
const GUIDE_SALT: u64 = 0x6775_6964_655f_7374;

/// Salt of the joint back-off draws (`unpin_episodes`), apart from every other stream.
const UNPIN_SALT: u64 = 0x756e_7069_6e5f_6261;

/// The experimental switches' state over a run.
pub(crate) struct Experiments {
    teacher: HeuristicTeam,
    unpin: Option<UnpinBackoff>,
}

/// What the switches do in one training episode.
pub(crate) struct EpisodePlan {
    /// The heuristic plays the whole episode (a teacher episode).
    pub(crate) teaching: bool,
    /// The heuristic plays the first this many steps (a guided start).
    head_start: usize,
    /// The joint back-off is on in this episode.
    unpinning: bool,
    /// The back-off's override count before the episode.
    overrides_before: usize,
}

impl Experiments {
    /// The switches of `cfg` for `scenario`.
    pub(crate) fn new(cfg: &TrainConfig, scenario: &ScenarioConfig) -> Result<Self> {
        let unpin = if cfg.unpin_episodes > 0 {
            Some(UnpinBackoff::for_scenario(
                scenario,
                cfg.unpin_after,
                cfg.unpin_steps,
                cfg.unpin_reach,
            )?)
        } else {
            None
        };
        Ok(Self {
            teacher: HeuristicTeam::new(),
            unpin,
        })
    }

    /// Draws what the switches do in training episode `episode` (0-based) of `env`, just
    /// reset, and resets the scripted parts that play in it.
    pub(crate) fn begin_episode(
        &mut self,
        cfg: &TrainConfig,
        env: &RoundupEnv,
        episode: usize,
    ) -> EpisodePlan {
        let draw = |salt: u64| {
            stream(mix_seed(cfg.seed ^ salt, episode as u64), Stream::Policy).random::<f64>()
        };
        let teaching = cfg.is_teacher_episode(episode);
        let head_start = if cfg.guide_episodes > 0 {
            cfg.guide_head_start(episode, draw(GUIDE_SALT))
        } else {
            0
        };
        if teaching || head_start > 0 {
            Team::reset(&mut self.teacher, env);
        }
        let mut plan = EpisodePlan {
            teaching,
            head_start,
            unpinning: false,
            overrides_before: 0,
        };
        if let Some(u) = self.unpin.as_mut() {
            if cfg.is_unpin_episode(episode, draw(UNPIN_SALT)) {
                plan.unpinning = true;
                plan.overrides_before = u.overrides();
                u.reset(env);
            }
        }
        plan
    }

    /// Writes the heuristic's actions where `plan` has it play this step and returns true;
    /// false where the learner acts.
    pub(crate) fn act(&mut self, plan: &EpisodePlan, env: &RoundupEnv, actions: &mut [u8]) -> bool {
        if plan.teaching || env.t() < plan.head_start {
            Team::act(&mut self.teacher, env, actions);
            true
        } else {
            false
        }
    }

    /// Overrides the chosen actions where the joint back-off is on.
    pub(crate) fn override_actions(
        &mut self,
        plan: &EpisodePlan,
        env: &RoundupEnv,
        actions: &mut [u8],
    ) {
        if let Some(u) = self.unpin.as_mut().filter(|_| plan.unpinning) {
            u.apply(env, actions);
        }
    }

    /// The switches' charts of the episode just played (only those that are on).
    pub(crate) fn log(
        &self,
        cfg: &TrainConfig,
        plan: &EpisodePlan,
        env: &RoundupEnv,
        m: &mut Metrics,
    ) {
        if cfg.teacher_every > 0 {
            m.set("charts/teacher", plan.teaching as u8 as f64);
        }
        if cfg.guide_episodes > 0 {
            m.set("charts/guide_steps", plan.head_start.min(env.t()) as f64);
        }
        if cfg.unpin_episodes > 0 {
            let overridden = match self.unpin.as_ref().filter(|_| plan.unpinning) {
                Some(u) => u.overrides() - plan.overrides_before,
                None => 0,
            };
            m.set("charts/unpin_overrides", overridden as f64);
        }
    }
}
