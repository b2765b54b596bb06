//! Greedy evaluation on fixed evaluation seeds (spec A40), the same for every run and
//! algorithm.

use rand_chacha::ChaCha8Rng;
use roundup_env::backoff::is_pinned;
use roundup_env::rng::{mix_seed, stream, Stream};
use roundup_env::{RoundupEnv, ScenarioConfig};

use serde::{Deserialize, Serialize};

use crate::error::Result;
use crate::learner::Learner;
use crate::run::EvalResult;

/// Evaluation episodes use seeds `mix(EVAL_SEED, e)`, the same for every run and algorithm,
/// and disjoint in practice from training seeds.
pub const EVAL_SEED: u64 = 0x00E7_A15E_ED00_0001;

/// Steps a target must stay against a wall for the episode to count as one with a pin
/// (`EvalResult::pinned_ever`): as long as the scripted back-off of `roundup eval
/// --unpin-after` waits by default.
pub const PIN_HOLD_STEPS: usize = 10;

/// How close to a wall a target counts as at it, for [`PinWatch`]: the walls stop a target
/// at the half width, so only float noise separates it from the wall.
const AT_WALL_MARGIN: f64 = 1e-9;

/// The share of UAVs that see none of the active targets, from the env's visibility
/// (`RoundupEnv::visible`, row-major `[N, K]`: active and within R_det): the UAVs that have
/// lost the targets left to catch. 0 when no target is active.
pub fn lost_share(visible: &[u8], active: &[bool]) -> f64 {
    let k = active.len();
    if k == 0 || visible.is_empty() || !active.iter().any(|&a| a) {
        return 0.0;
    }
    let rows = visible.chunks(k);
    let n = rows.len();
    rows.filter(|row| row.iter().all(|&v| v == 0)).count() as f64 / n as f64
}

/// Watches one episode for a pin: an active target at a wall (a coordinate at ±half width)
/// for [`PIN_HOLD_STEPS`] consecutive steps.
#[derive(Debug, Clone)]
pub struct PinWatch {
    half_width: f64,
    held: Vec<usize>,
    pinned: bool,
}

impl PinWatch {
    /// A watch for `targets` targets in an arena of half width `half_width`.
    pub fn new(targets: usize, half_width: f64) -> Self {
        Self {
            half_width,
            held: vec![0; targets],
            pinned: false,
        }
    }

    /// Forgets the episode before.
    pub fn reset(&mut self) {
        self.held.iter_mut().for_each(|h| *h = 0);
        self.pinned = false;
    }

    /// Whether a target at `p` is against a wall (a coordinate at ±half width).
    pub fn at_wall(&self, p: [f64; 2]) -> bool {
        is_pinned(p, self.half_width, AT_WALL_MARGIN)
    }

    /// Takes the targets' positions and active flags after a step.
    pub fn observe(&mut self, positions: &[[f64; 2]], active: &[bool]) {
        let half_width = self.half_width;
        for ((h, &p), &a) in self.held.iter_mut().zip(positions).zip(active) {
            *h = if a && is_pinned(p, half_width, AT_WALL_MARGIN) {
                *h + 1
            } else {
                0
            };
            self.pinned |= *h >= PIN_HOLD_STEPS;
        }
    }

    /// Whether a target has been pinned for [`PIN_HOLD_STEPS`] steps in this episode.
    pub fn pinned(&self) -> bool {
        self.pinned
    }
}

/// Greedy evaluation of `learner` on `episodes` fixed-seed episodes.
pub fn evaluate(
    learner: &dyn Learner,
    scenario: &ScenarioConfig,
    episodes: usize,
) -> Result<EvalResult> {
    evaluate_with(learner, None, scenario, episodes)
}

/// Greedy evaluation with learned targets (greedy too) when `targets` is given.
pub fn evaluate_with(
    learner: &dyn Learner,
    targets: Option<&dyn Learner>,
    scenario: &ScenarioConfig,
    episodes: usize,
) -> Result<EvalResult> {
    evaluate_repeat(learner, targets, scenario, episodes, 1)
}

/// Greedy evaluation of a learner that decides every `action_repeat` steps (the run's
/// `action_repeat`; 1 = every step).
pub fn evaluate_repeat(
    learner: &dyn Learner,
    targets: Option<&dyn Learner>,
    scenario: &ScenarioConfig,
    episodes: usize,
    action_repeat: usize,
) -> Result<EvalResult> {
    evaluate_policy(scenario, episodes, targets, &mut |env, rng, actions| {
        if env.t() % action_repeat.max(1) == 0 {
            learner.act(env.obs(), env.comm(), 0.0, rng, actions);
        }
    })
}

/// Greedy evaluation of any UAV policy `act(env, rng, actions)` on the fixed evaluation
/// episodes, against the scenario's targets or greedy learned ones. `rng` is the one
/// evaluation stream, shared with the learned targets (drawn, never used at ε = 0).
pub fn evaluate_policy(
    scenario: &ScenarioConfig,
    episodes: usize,
    targets: Option<&dyn Learner>,
    act: &mut dyn FnMut(&RoundupEnv, &mut ChaCha8Rng, &mut [u8]),
) -> Result<EvalResult> {
    let mut env = RoundupEnv::new(scenario.clone())?;
    let (n, k) = (env.n_uavs(), env.n_targets());
    let mut actions = vec![0u8; n];
    let mut target_actions = vec![0u8; k];
    let no_comm = vec![0u8; k * k];
    let mut rng = stream(EVAL_SEED, Stream::Policy);
    let (mut wins, mut steps, mut ret, mut captured) = (0usize, 0usize, 0.0, 0usize);
    let (mut pinned, mut backoff_moves) = (0usize, 0usize);
    let (mut pinned_ever, mut freed) = (0usize, 0usize);
    let (mut lost, mut timeouts) = (0.0, 0usize);
    let mut watch = PinWatch::new(k, scenario.world.half_width);
    for e in 0..episodes {
        env.reset(mix_seed(EVAL_SEED, e as u64))?;
        watch.reset();
        loop {
            act(&env, &mut rng, &mut actions);
            let out = match targets {
                Some(t) => {
                    t.act(
                        env.target_obs(),
                        &no_comm,
                        0.0,
                        &mut rng,
                        &mut target_actions,
                    );
                    env.step_with_targets(&actions, &target_actions)?
                }
                None => env.step(&actions)?,
            };
            ret += env.rewards().iter().map(|&r| r as f64).sum::<f64>() / n as f64;
            watch.observe(env.target_pos(), env.active());
            if out.done() {
                pinned_ever += watch.pinned() as usize;
                freed += (watch.pinned() && out.terminal) as usize;
                captured += env.captured_at().iter().filter(|c| c.is_some()).count();
                backoff_moves += env.backoff_moves();
                if out.terminal {
                    wins += 1;
                    steps += env.t();
                } else {
                    let at_wall = env
                        .target_pos()
                        .iter()
                        .zip(env.active())
                        .any(|(&p, &a)| a && watch.at_wall(p));
                    pinned += at_wall as usize;
                    timeouts += 1;
                    lost += lost_share(env.visible(), env.active());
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
        mean_captured: captured as f64 / episodes.max(1) as f64,
        pinned_at_end: pinned as f64 / episodes.max(1) as f64,
        backoff_moves: backoff_moves as f64 / episodes.max(1) as f64,
        pinned_ever: pinned_ever as f64 / episodes.max(1) as f64,
        freed_after_pin: (pinned_ever > 0).then(|| freed as f64 / pinned_ever as f64),
        lost_at_end: (timeouts > 0).then(|| lost / timeouts as f64),
    })
}

/// Discounted returns of a team on the evaluation episodes: what the learners optimise,
/// measured for any policy (a trained learner or a scripted team) on the same episodes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReturnStats {
    /// Episodes played.
    pub episodes: usize,
    /// Fraction with every target rounded up.
    pub success_rate: f64,
    /// γ of the returns.
    pub gamma: f64,
    /// Mean over episodes of the discounted return from the first step, per UAV.
    pub return_from_start: f64,
    /// Mean over every step of every episode of the discounted return-to-go, per UAV.
    pub return_to_go: f64,
    /// Mean per step and UAV of each reward component ([`roundup_env::reward::COMPONENT_NAMES`]),
    /// weighted as in the reward.
    pub components_per_step: Vec<(String, f64)>,
}

/// Plays `episodes` evaluation episodes with `act(env, first_step, actions)` and measures the
/// discounted per-UAV returns with `gamma`.
pub fn discounted_returns(
    scenario: &ScenarioConfig,
    episodes: usize,
    gamma: f64,
    act: &mut dyn FnMut(&RoundupEnv, bool, &mut [u8]),
) -> Result<ReturnStats> {
    let mut env = RoundupEnv::new(scenario.clone())?;
    let n = env.n_uavs();
    let r = scenario.reward.clone();
    let mut actions = vec![0u8; n];
    let (mut wins, mut g0, mut gsum, mut steps) = (0usize, 0.0, 0.0, 0usize);
    let mut comps = [0.0f64; roundup_env::reward::N_COMPONENTS];
    let mut rewards: Vec<f64> = Vec::new();
    for e in 0..episodes {
        env.reset(mix_seed(EVAL_SEED, e as u64))?;
        rewards.clear();
        let mut first = true;
        loop {
            act(&env, first, &mut actions);
            first = false;
            let out = env.step(&actions)?;
            rewards.push(env.rewards().iter().map(|&x| x as f64).sum::<f64>() / n as f64);
            for c in env.components() {
                for (s, v) in comps.iter_mut().zip(c.weighted(r.w_round, r.w_succ)) {
                    *s += v / n as f64;
                }
            }
            if out.done() {
                wins += out.terminal as usize;
                break;
            }
        }
        let mut g = 0.0;
        for &x in rewards.iter().rev() {
            g = x + gamma * g;
            gsum += g;
        }
        g0 += g;
        steps += rewards.len();
    }
    Ok(ReturnStats {
        episodes,
        success_rate: wins as f64 / episodes.max(1) as f64,
        gamma,
        return_from_start: g0 / episodes.max(1) as f64,
        return_to_go: gsum / steps.max(1) as f64,
        components_per_step: roundup_env::reward::COMPONENT_NAMES
            .iter()
            .zip(comps)
            .map(|(k, v)| (k.to_string(), v / steps.max(1) as f64))
            .collect(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pin_counts_after_ten_steps_at_a_wall_and_a_step_off_it_restarts_the_count() {
        let mut w = PinWatch::new(2, 2.0);
        let (at_wall, inside) = ([2.0, 0.3], [1.5, 0.3]);
        for _ in 0..PIN_HOLD_STEPS - 1 {
            w.observe(&[at_wall, inside], &[true, true]);
        }
        assert!(!w.pinned(), "nine steps at the wall are not a pin");
        w.observe(&[inside, inside], &[true, true]);
        for _ in 0..PIN_HOLD_STEPS - 1 {
            w.observe(&[at_wall, inside], &[true, true]);
        }
        assert!(!w.pinned(), "a step off the wall restarts the count");
        w.observe(&[at_wall, inside], &[true, true]);
        assert!(w.pinned(), "ten steps in a row are a pin");
        w.observe(&[inside, inside], &[true, true]);
        assert!(w.pinned(), "a pin, once seen, stays seen for the episode");
        w.reset();
        assert!(!w.pinned());
    }

    #[test]
    fn a_uav_is_lost_when_no_active_target_is_within_its_detection_range() {
        // UAVs at x = 0, 1, 3, -3; targets at x = 1.2 and -1.5; R_det 1.5.
        let both = [1, 1, 1, 0, 0, 0, 0, 1];
        // the second target is rounded up: the env's visibility drops its column
        let first = [1, 0, 1, 0, 0, 0, 0, 0];
        assert_eq!(
            lost_share(&first, &[true, false]),
            0.5,
            "the UAVs at ±3 see nothing active"
        );
        assert_eq!(lost_share(&both, &[true, true]), 0.25);
        assert_eq!(lost_share(&[0; 8], &[false, false]), 0.0);
    }

    #[test]
    fn a_rounded_up_target_at_a_wall_is_not_a_pin() {
        let mut w = PinWatch::new(1, 2.0);
        for _ in 0..3 * PIN_HOLD_STEPS {
            w.observe(&[[0.1, -2.0]], &[false]);
        }
        assert!(!w.pinned());
    }
}
