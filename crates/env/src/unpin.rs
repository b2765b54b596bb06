//! A diagnostic override that frees targets pinned at a wall (results/learnability.md,
//! "Would backing off free them?").
//!
//! A target of the `simple` escape flees deterministically from every UAV within its
//! perception range, so a team that presses it into a wall keeps it there: no UAV can get
//! behind it, and the roundup test (spec A3) needs the target inside the UAVs' hull. The
//! target leaves the wall only when every UAV within its perception range backs off at once.
//! [`UnpinBackoff`] makes that joint move on top of any team's actions: once an active target
//! has been pinned for `after` steps, every UAV within `reach` of it moves straight away from
//! it for `steps` steps. Played at evaluation time on a trained team, it measures whether the
//! deadlock is one of exploration (the move frees the target and the team rounds it up) or of
//! the task (the target is pinned again).

use crate::backoff::{back_off, is_pinned, pin_margin};
use crate::env::RoundupEnv;
use crate::error::{invalid, Result};

/// Backs the UAVs off targets pinned at a wall; see the module docs.
#[derive(Debug, Clone)]
pub struct UnpinBackoff {
    after: usize,
    steps: usize,
    margin: f64,
    reach: f64,
    pinned_for: Vec<usize>,
    backing: Vec<usize>,
    overrides: usize,
}

impl UnpinBackoff {
    /// Backs off after `after` ≥ 1 pinned steps, for `steps` ≥ 1 steps. A target is pinned
    /// within `margin` > 0 of a wall; UAVs within `reach` > 0 of it back off.
    pub fn new(after: usize, steps: usize, margin: f64, reach: f64) -> Result<Self> {
        if after == 0 {
            return Err(invalid("unpin.after", after, ">= 1 steps"));
        }
        if steps == 0 {
            return Err(invalid("unpin.steps", steps, ">= 1 steps"));
        }
        if !(margin > 0.0 && margin.is_finite()) {
            return Err(invalid("unpin.margin", margin, "> 0 (finite)"));
        }
        if !(reach > 0.0 && reach.is_finite()) {
            return Err(invalid("unpin.reach", reach, "> 0 (finite)"));
        }
        Ok(Self {
            after,
            steps,
            margin,
            reach,
            pinned_for: Vec::new(),
            backing: Vec::new(),
            overrides: 0,
        })
    }

    /// [`UnpinBackoff::new`] with the margin of `scenario`'s pinned test: its
    /// `reward.round_wall_margin`, or 0.05 where that is 0 (off).
    pub fn for_scenario(
        scenario: &crate::ScenarioConfig,
        after: usize,
        steps: usize,
        reach: f64,
    ) -> Result<Self> {
        Self::new(after, steps, pin_margin(scenario), reach)
    }

    /// Forgets the episode; call after every `reset`.
    pub fn reset(&mut self, env: &RoundupEnv) {
        self.pinned_for = vec![0; env.n_targets()];
        self.backing = vec![0; env.n_targets()];
    }

    /// UAV-steps overridden since construction.
    pub fn overrides(&self) -> usize {
        self.overrides
    }

    /// Replaces the actions of the UAVs that must back off; the others are left as they are.
    pub fn apply(&mut self, env: &RoundupEnv, actions: &mut [u8]) {
        if self.pinned_for.len() != env.n_targets() {
            self.reset(env);
        }
        let wall = env.config().world.half_width;
        let targets = env.target_pos();
        let mut backing_now = vec![false; targets.len()];
        for (j, (q, &active)) in targets.iter().zip(env.active()).enumerate() {
            if !active {
                self.pinned_for[j] = 0;
                self.backing[j] = 0;
                continue;
            }
            let pinned = is_pinned(*q, wall, self.margin);
            self.pinned_for[j] = if pinned { self.pinned_for[j] + 1 } else { 0 };
            if self.backing[j] == 0 && self.pinned_for[j] >= self.after {
                self.backing[j] = self.steps;
            }
            if self.backing[j] == 0 {
                continue;
            }
            backing_now[j] = true;
            self.backing[j] -= 1;
            if self.backing[j] == 0 {
                self.pinned_for[j] = 0;
            }
        }
        self.overrides += back_off(
            env.uav_pos(),
            targets,
            self.reach,
            |j| backing_now[j],
            |i, a| actions[i] = a,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::registry::roundup_scenario;

    fn env_with(target: [f64; 2], uav: [f64; 2]) -> RoundupEnv {
        env_of(roundup_scenario("s2-simple-v3").unwrap(), target, uav)
    }

    fn env_of(cfg: crate::ScenarioConfig, target: [f64; 2], uav: [f64; 2]) -> RoundupEnv {
        let mut env = RoundupEnv::new(cfg).unwrap();
        env.reset(7).unwrap();
        let n = env.n_uavs();
        let k = env.n_targets();
        let mut uavs = vec![[0.0, -1.5]; n];
        for (i, u) in uavs.iter_mut().enumerate() {
            u[0] = -1.5 + 0.4 * i as f64;
        }
        uavs[0] = uav;
        let mut targets = vec![[-1.0, 1.0]; k];
        targets[0] = target;
        let obstacles = env.obstacle_pos().to_vec();
        env.set_kinematics(
            &uavs,
            &vec![[0.0; 2]; n],
            &targets,
            &vec![[0.0; 2]; k],
            &obstacles,
        )
        .unwrap();
        env
    }

    #[test]
    fn pinned_target_makes_the_near_uav_back_off_after_the_delay() {
        // Target at the right wall, UAV 0 just left of it: backing off means −x (action 1).
        let env = env_with([2.0, 0.0], [1.7, 0.0]);
        let mut unpin = UnpinBackoff::new(3, 5, 0.05, 0.75).unwrap();
        unpin.reset(&env);
        let n = env.n_uavs();
        for step in 0..3 {
            let mut actions = vec![2u8; n];
            unpin.apply(&env, &mut actions);
            let expect = if step < 2 { 2 } else { 1 };
            assert_eq!(actions[0], expect, "step {step}");
            // UAVs far from the target keep their actions.
            assert!(actions[1..].iter().all(|&a| a == 2));
        }
        assert_eq!(unpin.overrides(), 1);
    }

    #[test]
    fn target_off_the_wall_overrides_nothing() {
        let env = env_with([0.5, 0.0], [0.2, 0.0]);
        let mut unpin = UnpinBackoff::new(1, 5, 0.05, 0.75).unwrap();
        unpin.reset(&env);
        let mut actions = vec![4u8; env.n_uavs()];
        for _ in 0..10 {
            unpin.apply(&env, &mut actions);
        }
        assert!(actions.iter().all(|&a| a == 4));
        assert_eq!(unpin.overrides(), 0);
    }

    #[test]
    fn backing_off_lasts_its_steps_then_waits_again() {
        let env = env_with([0.0, -2.0], [0.0, -1.8]);
        let mut unpin = UnpinBackoff::new(2, 3, 0.05, 0.75).unwrap();
        unpin.reset(&env);
        let n = env.n_uavs();
        let mut backed = Vec::new();
        for _ in 0..10 {
            let mut actions = vec![0u8; n];
            unpin.apply(&env, &mut actions);
            backed.push(actions[0] == 4); // away from the bottom wall is +y
        }
        // Waits 1 step, backs off 3 (steps 2–4), waits again 1, backs off 3 (steps 6–8), ...
        assert_eq!(
            backed,
            [false, true, true, true, false, true, true, true, false, true]
        );
    }

    #[test]
    fn the_scenario_margin_says_which_targets_are_pinned() {
        // 0.2 off the right wall: pinned under a margin of 0.3, not under the default 0.05.
        let env = env_with([1.8, 0.0], [1.5, 0.0]);
        let wide = env
            .config()
            .with_overrides(&["reward.round_wall_margin=0.3".to_string()])
            .unwrap();
        for (scenario, expect) in [(wide, 1u8), (env.config().clone(), 2u8)] {
            let mut unpin = UnpinBackoff::for_scenario(&scenario, 1, 5, 0.75).unwrap();
            unpin.reset(&env);
            let mut actions = vec![2u8; env.n_uavs()];
            unpin.apply(&env, &mut actions);
            assert_eq!(actions[0], expect);
        }
    }

    #[test]
    fn bad_parameters_name_the_field() {
        let e = UnpinBackoff::new(0, 5, 0.05, 0.75).unwrap_err().to_string();
        assert!(e.contains("unpin.after"), "{e}");
        let e = UnpinBackoff::new(1, 5, 0.0, 0.75).unwrap_err().to_string();
        assert!(e.contains("unpin.margin"), "{e}");
    }
    fn calling_env(target: [f64; 2], uav: [f64; 2], steps: usize) -> RoundupEnv {
        let cfg = roundup_scenario("s2-simple-v3")
            .unwrap()
            .with_overrides(&[format!("uav.backoff_call_steps={steps}")])
            .unwrap();
        env_of(cfg, target, uav)
    }

    #[test]
    fn a_call_at_a_pinned_target_backs_off_every_uav_within_reach_for_its_steps() {
        // Target at the right wall, UAV 0 just left of it: backing off is −x (action 1).
        let mut env = calling_env([2.0, 0.0], [1.7, 0.0], 3);
        let n = env.n_uavs();
        assert_eq!(env.n_actions(), crate::N_ACTIONS + 1);
        let mut actions = vec![2u8; n];
        actions[0] = crate::env::CALL_BACKOFF;
        let mut backed = Vec::new();
        for _ in 0..5 {
            env.step(&actions).unwrap();
            backed.push(env.taken_actions()[0]);
            actions[0] = 2; // pushes toward the wall unless moved
        }
        // The call is credited as a call, the two held steps with the move they made.
        assert_eq!(backed, [crate::env::CALL_BACKOFF, 1, 1, 2, 2]);
        assert_eq!(env.backoff_moves(), 3);
        // UAVs out of reach were never moved.
        assert_eq!(env.taken_actions()[1..], vec![2u8; n - 1][..]);
    }

    #[test]
    fn a_call_without_a_pinned_target_in_reach_is_a_no_op() {
        let mut env = calling_env([0.5, 0.0], [0.2, 0.0], 5);
        let mut actions = vec![0u8; env.n_uavs()];
        actions[0] = crate::env::CALL_BACKOFF;
        let before = env.uav_pos()[0];
        env.step(&actions).unwrap();
        assert_eq!(env.backoff_moves(), 0);
        assert_eq!(env.taken_actions()[0], crate::env::CALL_BACKOFF);
        // No force but the noise moved it: far less than a move action would.
        let after = env.uav_pos()[0];
        assert!(
            (after[0] - before[0]).abs() < 0.01,
            "{before:?} -> {after:?}"
        );
    }

    #[test]
    fn the_call_action_is_refused_where_it_is_off_and_its_reach_is_bounded() {
        let mut env = env_with([2.0, 0.0], [1.7, 0.0]);
        let mut actions = vec![0u8; env.n_uavs()];
        actions[0] = crate::env::CALL_BACKOFF;
        let e = env.step(&actions).unwrap_err().to_string();
        assert!(e.contains("allowed 0..5"), "{e}");
        let e = env
            .config()
            .with_overrides(&[
                "uav.backoff_call_steps=10".to_string(),
                "uav.backoff_call_reach=0.9".to_string(),
            ])
            .and_then(|c| c.validate())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("uav.backoff_call_reach") && e.contains("0.75"),
            "{e}"
        );
    }
}
