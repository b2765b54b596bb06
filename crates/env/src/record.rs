//! Episode recording (for figures and animations) and episode hashing (for determinism).

use crate::env::RoundupEnv;

/// Positions of everything at every step of one episode.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct EpisodeRecord {
    /// Scenario id.
    pub scenario: String,
    /// Reset seed of the episode.
    pub seed: u64,
    /// Arena half width.
    pub half_width: f64,
    /// UAV radius, target radius, obstacle radius.
    pub radii: [f64; 3],
    /// Roundup radius r_round.
    pub roundup_radius: f64,
    /// `uav[t][i]`: UAV positions at step t (t = 0 is the reset).
    pub uav: Vec<Vec<[f64; 2]>>,
    /// `target[t][j]`: target positions.
    pub target: Vec<Vec<[f64; 2]>>,
    /// `active[t][j]`: whether target j is still active at step t.
    pub active: Vec<Vec<bool>>,
    /// Obstacle centres (static unless drifting; taken at each step).
    pub obstacle: Vec<Vec<[f64; 2]>>,
    /// Per target: the step of its roundup and the UAVs within r_round then.
    pub captures: Vec<Option<(usize, Vec<usize>)>>,
    /// Whether every target was rounded up.
    pub success: bool,
}

impl EpisodeRecord {
    /// Starts a record from an env just after `reset`.
    pub fn start(env: &RoundupEnv) -> Self {
        let c = env.config();
        let mut r = Self {
            scenario: c.id.clone(),
            seed: env.seed(),
            half_width: c.world.half_width,
            radii: [c.uav.radius, c.target.radius, c.obstacle.radius],
            roundup_radius: c.roundup.radius,
            captures: vec![None; env.n_targets()],
            ..Default::default()
        };
        r.push(env);
        r
    }

    /// Appends the env's current positions (call after every step).
    pub fn push(&mut self, env: &RoundupEnv) {
        self.uav.push(env.uav_pos().to_vec());
        self.target.push(env.target_pos().to_vec());
        self.active.push(env.active().to_vec());
        self.obstacle.push(env.obstacle_pos().to_vec());
        let r2 = self.roundup_radius * self.roundup_radius;
        for (j, at) in env.captured_at().iter().enumerate() {
            if let (Some(step), None) = (at, &self.captures[j]) {
                let q = env.target_pos()[j];
                let who = env
                    .uav_pos()
                    .iter()
                    .enumerate()
                    .filter(|(_, p)| (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) <= r2)
                    .map(|(i, _)| i)
                    .collect();
                self.captures[j] = Some((*step, who));
            }
        }
        self.success = env.active().iter().all(|a| !a);
    }

    /// Number of recorded steps (excluding the reset frame).
    pub fn steps(&self) -> usize {
        self.uav.len().saturating_sub(1)
    }
}

/// FNV-1a over bytes: a stable hash for determinism checks.
#[derive(Debug, Clone, Copy)]
pub struct Fnv(u64);

impl Default for Fnv {
    fn default() -> Self {
        Fnv(0xcbf2_9ce4_8422_2325)
    }
}

impl Fnv {
    /// Feeds bytes.
    pub fn bytes(&mut self, b: &[u8]) {
        for &x in b {
            self.0 ^= x as u64;
            self.0 = self.0.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    /// Feeds f32 values by their bit patterns.
    pub fn f32s(&mut self, v: &[f32]) {
        for x in v {
            self.bytes(&x.to_bits().to_le_bytes());
        }
    }
    /// The hash so far.
    pub fn finish(&self) -> u64 {
        self.0
    }
}

/// Hash of everything an env exposes after a reset or step: observations, state, rewards.
pub fn hash_env_outputs(h: &mut Fnv, env: &RoundupEnv) {
    h.f32s(env.obs());
    h.f32s(env.state());
    h.f32s(env.rewards());
}
