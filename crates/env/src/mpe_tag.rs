//! MPE `simple_tag` (predator–prey), reproducing the `mpe2` 1.1.1 Python package exactly:
//! physics (`mpe2/_mpe_utils/core.py`), rewards and observations
//! (`mpe2/simple_tag/simple_tag.py`), action decoding (`simple_env.py`).
//!
//! It runs on the same physics core as the roundup world ([`crate::physics`]), so the
//! parity test against `mpe2` (`scripts/mpe_parity.py`, `tests/mpe_parity.rs`) checks the
//! contacts and the integrator against an implementation nobody here wrote.
//!
//! Differences, all deliberate: positions at reset come from this crate's ChaCha streams
//! (numpy's PCG64 stream is not reproduced; parity sets the initial state from outside);
//! coincident bodies get a finite contact force where `mpe2` produces NaN.

use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::error::{invalid, EnvError, Result};
use crate::physics::{action_direction, add_contact_forces, integrate_mpe, Bodies, SweepAndPrune};
use crate::rng::{stream, uniform, Stream};

/// Parameters of `simple_tag_v3.env(...)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MpeTagConfig {
    /// `num_adversaries` (3).
    pub adversaries: usize,
    /// `num_good` (1).
    pub good: usize,
    /// `num_obstacles` (2).
    pub obstacles: usize,
    /// `max_cycles` (25): the episode is truncated after this many steps.
    pub max_cycles: usize,
}

impl Default for MpeTagConfig {
    fn default() -> Self {
        Self {
            adversaries: 3,
            good: 1,
            obstacles: 2,
            max_cycles: 25,
        }
    }
}

impl MpeTagConfig {
    /// Checks the counts; the error names the field.
    pub fn validate(&self) -> Result<()> {
        if self.adversaries < 1 || self.adversaries > 4096 {
            return Err(invalid(
                "adversaries",
                self.adversaries,
                "an integer in [1, 4096]",
            ));
        }
        if self.good < 1 || self.good > 4096 {
            return Err(invalid("good", self.good, "an integer in [1, 4096]"));
        }
        if self.obstacles > 4096 {
            return Err(invalid(
                "obstacles",
                self.obstacles,
                "an integer in [0, 4096]",
            ));
        }
        if self.max_cycles < 1 {
            return Err(invalid("max_cycles", self.max_cycles, "an integer >= 1"));
        }
        Ok(())
    }
}

/// `mpe2` world constants for `simple_tag`.
pub mod consts {
    /// World dt.
    pub const DT: f64 = 0.1;
    /// World damping.
    pub const DAMPING: f64 = 0.25;
    /// Contact stiffness.
    pub const CONTACT_FORCE: f64 = 100.0;
    /// Contact margin k.
    pub const CONTACT_MARGIN: f64 = 1e-3;
    /// Adversary size / accel / max speed.
    pub const ADV: (f64, f64, f64) = (0.075, 3.0, 1.0);
    /// Good agent size / accel / max speed.
    pub const GOOD: (f64, f64, f64) = (0.05, 4.0, 1.3);
    /// Landmark size.
    pub const LANDMARK: f64 = 0.2;
}

/// MPE's `bound()` penalty on one coordinate's absolute value.
pub fn bound(x: f64) -> f64 {
    if x < 0.9 {
        0.0
    } else if x < 1.0 {
        (x - 0.9) * 10.0
    } else {
        (2.0 * x - 2.0).exp().min(10.0)
    }
}

/// The `simple_tag` world. Agents are ordered adversaries first, then good agents (as mpe2).
#[derive(Debug, Clone)]
pub struct MpeTag {
    cfg: MpeTagConfig,
    bodies: Bodies,
    accel: Vec<f64>,
    max_speed: Vec<f64>,
    sweep: SweepAndPrune,
    collide_sweep: SweepAndPrune,
    t: usize,
    rewards: Vec<f64>,
    obs: Vec<f32>,
    obs_offsets: Vec<usize>,
    rng: ChaCha8Rng,
}

impl MpeTag {
    /// Builds the world (`make_world`); call [`Self::reset`] or [`Self::set_state`] next.
    pub fn new(cfg: MpeTagConfig) -> Result<Self> {
        cfg.validate()?;
        let mut bodies = Bodies::default();
        let mut accel = vec![];
        let mut max_speed = vec![];
        for i in 0..cfg.adversaries + cfg.good {
            let (size, a, v) = if i < cfg.adversaries {
                consts::ADV
            } else {
                consts::GOOD
            };
            bodies.push([0.0, 0.0], size, true);
            accel.push(a);
            max_speed.push(v);
        }
        for _ in 0..cfg.obstacles {
            bodies.push([0.0, 0.0], consts::LANDMARK, false);
        }
        let n = cfg.adversaries + cfg.good;
        let mut obs_offsets = vec![0];
        for i in 0..n {
            let d = Self::obs_dim_of(&cfg, i);
            obs_offsets.push(obs_offsets[i] + d);
        }
        Ok(Self {
            bodies,
            accel,
            max_speed,
            sweep: SweepAndPrune::default(),
            collide_sweep: SweepAndPrune::default(),
            t: 0,
            rewards: vec![0.0; n],
            obs: vec![0.0; obs_offsets[n]],
            obs_offsets,
            rng: stream(0, Stream::Reset),
            cfg,
        })
    }

    fn obs_dim_of(cfg: &MpeTagConfig, i: usize) -> usize {
        let n = cfg.adversaries + cfg.good;
        let other_good = if i < cfg.adversaries {
            cfg.good
        } else {
            cfg.good - 1
        };
        4 + 2 * cfg.obstacles + 2 * (n - 1) + 2 * other_good
    }

    /// Number of agents (adversaries + good).
    pub fn n_agents(&self) -> usize {
        self.cfg.adversaries + self.cfg.good
    }

    /// Observation length of agent `i` (adversaries: 4 + 2M + 2(n−1) + 2G; good: one velocity less).
    pub fn obs_dim(&self, i: usize) -> usize {
        self.obs_offsets[i + 1] - self.obs_offsets[i]
    }

    /// `reset_world` with this crate's random stream: agents uniform in [−1, 1]², landmarks in
    /// [−0.9, 0.9]², all at rest.
    pub fn reset(&mut self, seed: u64) {
        self.rng = stream(seed, Stream::Reset);
        let n = self.n_agents();
        for i in 0..self.bodies.len() {
            let h = if i < n { 1.0 } else { 0.9 };
            self.bodies.pos[i] = [uniform(&mut self.rng, -h, h), uniform(&mut self.rng, -h, h)];
            self.bodies.vel[i] = [0.0, 0.0];
        }
        self.t = 0;
        self.rewards.iter_mut().for_each(|r| *r = 0.0);
        self.observe();
    }

    /// Sets positions and velocities of agents (in order) and landmark positions.
    pub fn set_state(
        &mut self,
        agent_pos: &[[f64; 2]],
        agent_vel: &[[f64; 2]],
        landmark_pos: &[[f64; 2]],
    ) -> Result<()> {
        let n = self.n_agents();
        if agent_pos.len() != n || agent_vel.len() != n {
            return Err(invalid(
                "agent_pos/agent_vel",
                agent_pos.len(),
                &format!("exactly {n} entries"),
            ));
        }
        if landmark_pos.len() != self.cfg.obstacles {
            return Err(invalid(
                "landmark_pos",
                landmark_pos.len(),
                &format!("exactly {} entries", self.cfg.obstacles),
            ));
        }
        self.bodies.pos[..n].copy_from_slice(agent_pos);
        self.bodies.vel[..n].copy_from_slice(agent_vel);
        self.bodies.pos[n..].copy_from_slice(landmark_pos);
        self.t = 0;
        self.observe();
        Ok(())
    }

    /// One step with discrete actions (0 no-op, 1 −x, 2 +x, 3 −y, 4 +y). Returns `truncated`.
    pub fn step_discrete(&mut self, actions: &[u8]) -> Result<bool> {
        let n = self.n_agents();
        if actions.len() != n {
            return Err(EnvError::InvalidAction {
                who: "agent",
                detail: format!("expected {n} actions, got {}", actions.len()),
            });
        }
        for (i, &a) in actions.iter().enumerate() {
            if a > 4 {
                return Err(EnvError::InvalidAction {
                    who: "agent",
                    detail: format!("action[{i}] = {a}, allowed 0..5"),
                });
            }
            let d = action_direction(a);
            self.bodies.force[i] = [d[0] * self.accel[i], d[1] * self.accel[i]];
        }
        Ok(self.advance())
    }

    /// One step with continuous actions in [0, 1]⁵ (clipped, as mpe2's ClipOutOfBoundsWrapper):
    /// `u = [a2 − a1, a4 − a3]·accel`, the differences taken in float32 as mpe2 does. Returns `truncated`.
    pub fn step_continuous(&mut self, actions: &[[f64; 5]]) -> Result<bool> {
        let n = self.n_agents();
        if actions.len() != n {
            return Err(EnvError::InvalidAction {
                who: "agent",
                detail: format!("expected {n} actions, got {}", actions.len()),
            });
        }
        for (i, a) in actions.iter().enumerate() {
            if a.iter().any(|x| !x.is_finite()) {
                return Err(EnvError::InvalidAction {
                    who: "agent",
                    detail: format!("action[{i}] is not finite"),
                });
            }
            // mpe2's Box action space is float32 and `a[2] - a[1]` is taken in float32 before
            // it is added to the float64 force: do the same, bit for bit.
            let c = |x: f64| (x as f32).clamp(0.0, 1.0);
            let ux = (c(a[2]) - c(a[1])) as f64;
            let uy = (c(a[4]) - c(a[3])) as f64;
            self.bodies.force[i] = [ux * self.accel[i], uy * self.accel[i]];
        }
        Ok(self.advance())
    }

    fn advance(&mut self) -> bool {
        let n = self.n_agents();
        for f in &mut self.bodies.force[n..] {
            *f = [0.0, 0.0];
        }
        add_contact_forces(
            &mut self.bodies,
            &mut self.sweep,
            consts::CONTACT_MARGIN,
            consts::CONTACT_FORCE,
        );
        for i in 0..n {
            let f = self.bodies.force[i];
            integrate_mpe(
                &mut self.bodies.pos[i],
                &mut self.bodies.vel[i],
                f,
                consts::DT,
                consts::DAMPING,
                self.max_speed[i],
            );
        }
        self.compute_rewards();
        self.observe();
        self.t += 1;
        self.t >= self.cfg.max_cycles
    }

    /// Rewards on post-step positions: good agents −10 per touching adversary and −bound per
    /// axis; every adversary +10 per touching (good, adversary) pair.
    fn compute_rewards(&mut self) {
        let a = self.cfg.adversaries;
        let n = self.n_agents();
        let mut touching = 0usize;
        self.rewards.iter_mut().for_each(|r| *r = 0.0);
        let rewards = &mut self.rewards;
        let radius = &self.bodies.radius;
        // is_collision: dist < size_i + size_j, between an adversary and a good agent.
        let mut hit = |i: usize, j: usize, d2: f64| {
            if (i < a) != (j < a) && d2.sqrt() < radius[i] + radius[j] {
                touching += 1;
                rewards[if i < a { j } else { i }] -= 10.0;
            }
        };
        let pos = &self.bodies.pos[..n];
        if n <= crate::physics::CONTACT_SCAN_MAX {
            for i in 0..a {
                for j in a..n {
                    let d2 = (pos[i][0] - pos[j][0]).powi(2) + (pos[i][1] - pos[j][1]).powi(2);
                    hit(i, j, d2);
                }
            }
        } else {
            let cutoff = consts::ADV.0 + consts::GOOD.0;
            self.collide_sweep
                .for_each_pair(pos, cutoff, |_| true, |i, j, _, _, d2| hit(i, j, d2));
        }
        for i in 0..n {
            if i < a {
                self.rewards[i] = 10.0 * touching as f64;
            } else {
                let p = self.bodies.pos[i];
                self.rewards[i] -= bound(p[0].abs()) + bound(p[1].abs());
            }
        }
    }

    /// `[self_vel, self_pos, landmark_rel_pos…, other_rel_pos…, other_good_vel…]`, as float32.
    fn observe(&mut self) {
        let n = self.n_agents();
        let a = self.cfg.adversaries;
        let pos = &self.bodies.pos;
        let vel = &self.bodies.vel;
        for i in 0..n {
            let o = &mut self.obs[self.obs_offsets[i]..self.obs_offsets[i + 1]];
            let p = pos[i];
            let (head, rest) = o.split_at_mut(4);
            head.copy_from_slice(&[vel[i][0] as f32, vel[i][1] as f32, p[0] as f32, p[1] as f32]);
            let (landmarks, rest) = rest.split_at_mut(2 * (pos.len() - n));
            for (slot, l) in landmarks.chunks_exact_mut(2).zip(&pos[n..]) {
                slot[0] = (l[0] - p[0]) as f32;
                slot[1] = (l[1] - p[1]) as f32;
            }
            let (others, good_vel) = rest.split_at_mut(2 * (n - 1));
            let other_pos = pos[..i].iter().chain(&pos[i + 1..n]);
            for (slot, q) in others.chunks_exact_mut(2).zip(other_pos) {
                slot[0] = (q[0] - p[0]) as f32;
                slot[1] = (q[1] - p[1]) as f32;
            }
            let goods = (a..n).filter(|&j| j != i).map(|j| vel[j]);
            for (slot, v) in good_vel.chunks_exact_mut(2).zip(goods) {
                slot[0] = v[0] as f32;
                slot[1] = v[1] as f32;
            }
        }
    }

    /// Observation of agent `i` after the last reset/step.
    pub fn obs(&self, i: usize) -> &[f32] {
        &self.obs[self.obs_offsets[i]..self.obs_offsets[i + 1]]
    }

    /// All observations, concatenated in agent order (mpe2's `state()`).
    pub fn all_obs(&self) -> &[f32] {
        &self.obs
    }

    /// Rewards of the last step, in agent order.
    pub fn rewards(&self) -> &[f64] {
        &self.rewards
    }

    /// Agent positions then landmark positions.
    pub fn positions(&self) -> &[[f64; 2]] {
        &self.bodies.pos
    }

    /// Agent velocities (landmark entries are zero).
    pub fn velocities(&self) -> &[[f64; 2]] {
        &self.bodies.vel
    }

    /// Steps taken since reset.
    pub fn t(&self) -> usize {
        self.t
    }

    /// The configuration.
    pub fn config(&self) -> &MpeTagConfig {
        &self.cfg
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bound_matches_mpe() {
        assert_eq!(bound(0.5), 0.0);
        assert!((bound(0.95) - 0.5).abs() < 1e-12);
        assert_eq!(bound(1.0), 1.0);
        assert_eq!(bound(3.0), 10.0);
    }

    #[test]
    fn obs_dims_match_mpe_docs() {
        // The mpe2 docstring: observation shapes (14) for good agent, (16) for adversaries at 3/1/2.
        let env = MpeTag::new(MpeTagConfig::default()).unwrap();
        assert_eq!(env.obs_dim(0), 16);
        assert_eq!(env.obs_dim(3), 14);
    }
}
