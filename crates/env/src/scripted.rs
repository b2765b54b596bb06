//! Scripted UAV teams: `random` and the classical predesigned `heuristic` (spec §4.8).
//!
//! The heuristic is a centralised encirclement controller (it reads the true world state,
//! as predesigned controllers in the roundup literature do):
//! 1. **Balanced assignment**: UAVs are split over the active targets in groups of
//!    ⌊N/K⌋ or ⌈N/K⌉, minimising the summed UAV–target distance (exact enumeration for
//!    small teams, greedy for large ones). The assignment is sticky: it changes only when a
//!    target is rounded up or when a new one is clearly cheaper.
//! 2. **Wide ring, then contract**: each group takes evenly spaced slots on a ring around
//!    its target (one slot opposite the group's centroid, blocking the flight direction),
//!    first at a wide radius outside the target's perception range, approaching around the
//!    ring rather than through it; once every member is near its slot, the ring contracts
//!    to the capture radius while tracking the target's motion. Walls and obstacles fill
//!    gaps: slots that fall outside the arena or inside an obstacle are pulled back.
//! 3. **Action choice**: the discrete action whose next velocity (with damping) is closest to
//!    the desired velocity, with obstacle and neighbour repulsion added.

use rand_chacha::ChaCha8Rng;

use crate::env::{RoundupEnv, N_ACTIONS};
use crate::physics::action_direction;
use crate::rng::{stream, Stream};

/// A scripted UAV team.
pub trait Team {
    /// Called after every `reset`.
    fn reset(&mut self, env: &RoundupEnv);
    /// Writes one action per UAV into `out`.
    fn act(&mut self, env: &RoundupEnv, out: &mut [u8]);
}

/// Uniformly random actions.
#[derive(Debug, Clone)]
pub struct RandomTeam {
    rng: ChaCha8Rng,
}

impl RandomTeam {
    /// A random team drawing from its own stream of `seed`.
    pub fn new(seed: u64) -> Self {
        Self {
            rng: stream(seed, Stream::Policy),
        }
    }
}

impl Team for RandomTeam {
    fn reset(&mut self, env: &RoundupEnv) {
        self.rng = stream(env.seed(), Stream::Policy);
    }
    fn act(&mut self, env: &RoundupEnv, out: &mut [u8]) {
        env.random_actions(&mut self.rng, out);
    }
}

/// Tunable constants of the heuristic controller (defaults calibrated, see docs/env.md).
#[derive(Debug, Clone, PartialEq)]
pub struct HeuristicParams {
    /// Wide ring radius = target perception range + this margin.
    pub wide_margin: f64,
    /// Final ring radius (must be below r_round).
    pub tight_radius: f64,
    /// Members count as "in position" within this distance of their slot.
    pub slot_tolerance: f64,
    /// Ring contraction per step once in position.
    pub contract_rate: f64,
    /// Seconds of target-motion lead used to place the ring.
    pub lead: f64,
    /// Proportional gain from slot error to desired speed.
    pub gain: f64,
    /// Relative cost improvement needed to change the assignment.
    pub reassign_margin: f64,
}

impl Default for HeuristicParams {
    fn default() -> Self {
        Self {
            wide_margin: 0.25,
            tight_radius: 0.3,
            slot_tolerance: 0.2,
            contract_rate: 0.06,
            lead: 0.3,
            gain: 3.0,
            reassign_margin: 0.15,
        }
    }
}

/// The predesigned encirclement controller (module doc).
#[derive(Debug, Clone, Default)]
pub struct HeuristicTeam {
    /// Controller constants.
    pub params: HeuristicParams,
    assign: Vec<usize>,
    active_key: Vec<bool>,
    ring: Vec<f64>,
}

impl HeuristicTeam {
    /// A controller with the default constants.
    pub fn new() -> Self {
        Self::default()
    }
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

/// Balanced assignment of `uavs` to `targets` (indices into `targets`), minimising the summed
/// distance. Exact for up to 9 UAVs, greedy beyond.
pub fn balanced_assignment(uavs: &[[f64; 2]], targets: &[[f64; 2]]) -> Vec<usize> {
    let n = uavs.len();
    let k = targets.len();
    let base = n / k;
    let extra = n % k;
    // Capacities: the first `extra` targets (by index) may take one more; any choice of which
    // targets take the extra is allowed in the exact search below.
    let cost = |i: usize, j: usize| dist(uavs[i], targets[j]);
    if n <= 9 {
        let mut search = ExactAssignment {
            base,
            extra,
            cost: (0..n)
                .map(|i| (0..k).map(|j| cost(i, j)).collect())
                .collect(),
            best: (f64::INFINITY, vec![0; n]),
            cur: vec![0; n],
            load: vec![0; k],
        };
        search.run(0, 0.0);
        return search.best.1;
    }
    // Greedy on sorted pairs with capacities base (+1 for the first `extra` filled).
    let mut pairs: Vec<(f64, usize, usize)> = (0..n)
        .flat_map(|i| (0..k).map(move |j| (0.0, i, j)))
        .map(|(_, i, j)| (cost(i, j), i, j))
        .collect();
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut out = vec![usize::MAX; n];
    let mut load = vec![0usize; k];
    let mut over = 0;
    for (_, i, j) in pairs {
        if out[i] != usize::MAX {
            continue;
        }
        if load[j] < base || (load[j] == base && over < extra) {
            if load[j] == base {
                over += 1;
            }
            load[j] += 1;
            out[i] = j;
        }
    }
    out
}

/// Branch-and-bound over balanced assignments (loads `base` or `base + 1`, at most `extra`
/// targets with the larger load).
struct ExactAssignment {
    base: usize,
    extra: usize,
    cost: Vec<Vec<f64>>,
    best: (f64, Vec<usize>),
    cur: Vec<usize>,
    load: Vec<usize>,
}

impl ExactAssignment {
    fn run(&mut self, i: usize, acc: f64) {
        if acc >= self.best.0 {
            return;
        }
        if i == self.cur.len() {
            self.best = (acc, self.cur.clone());
            return;
        }
        let over = self.load.iter().filter(|&&l| l > self.base).count();
        for j in 0..self.load.len() {
            let has_room =
                self.load[j] < self.base || (self.load[j] == self.base && over < self.extra);
            if has_room {
                self.load[j] += 1;
                self.cur[i] = j;
                self.run(i + 1, acc + self.cost[i][j]);
                self.load[j] -= 1;
            }
        }
    }
}

fn assignment_cost(uavs: &[[f64; 2]], targets: &[[f64; 2]], a: &[usize]) -> f64 {
    a.iter()
        .enumerate()
        .map(|(i, &j)| dist(uavs[i], targets[j]))
        .sum()
}

/// Order-preserving matching of `members` to `slots` minimising the summed distance
/// (all permutations up to 6 members, greedy beyond).
fn match_slots(members: &[[f64; 2]], slots: &[[f64; 2]]) -> Vec<usize> {
    let n = members.len();
    if n <= 6 {
        let mut perm: Vec<usize> = (0..n).collect();
        let mut best = (f64::INFINITY, perm.clone());
        permute(&mut perm, 0, &mut |p| {
            let c: f64 = p
                .iter()
                .enumerate()
                .map(|(i, &s)| dist(members[i], slots[s]).powi(2))
                .sum();
            if c < best.0 {
                best = (c, p.to_vec());
            }
        });
        return best.1;
    }
    let mut taken = vec![false; n];
    let mut out = vec![0; n];
    for (i, m) in members.iter().enumerate() {
        let s = (0..n)
            .filter(|&s| !taken[s])
            .min_by(|&a, &b| dist(*m, slots[a]).total_cmp(&dist(*m, slots[b])))
            .unwrap_or(0);
        taken[s] = true;
        out[i] = s;
    }
    out
}

fn permute(p: &mut Vec<usize>, i: usize, f: &mut dyn FnMut(&[usize])) {
    if i == p.len() {
        f(p);
        return;
    }
    for j in i..p.len() {
        p.swap(i, j);
        permute(p, i + 1, f);
        p.swap(i, j);
    }
}

impl Team for HeuristicTeam {
    fn reset(&mut self, env: &RoundupEnv) {
        self.assign.clear();
        self.active_key.clear();
        self.ring =
            vec![env.config().target.perception_range + self.params.wide_margin; env.n_targets()];
    }

    fn act(&mut self, env: &RoundupEnv, out: &mut [u8]) {
        let c = env.config();
        let hp = &self.params;
        let uavs = env.uav_pos();
        let vel = env.uav_vel();
        let active: Vec<usize> = (0..env.n_targets()).filter(|&j| env.active()[j]).collect();
        if active.is_empty() {
            out.iter_mut().for_each(|a| *a = 0);
            return;
        }
        let tpos: Vec<[f64; 2]> = active.iter().map(|&j| env.target_pos()[j]).collect();
        // 1. Sticky balanced assignment (indices into `active`).
        let fresh = balanced_assignment(uavs, &tpos);
        if self.active_key != env.active() || self.assign.len() != uavs.len() {
            self.assign = fresh;
            self.active_key = env.active().to_vec();
        } else {
            let old = assignment_cost(uavs, &tpos, &self.assign);
            let new = assignment_cost(uavs, &tpos, &fresh);
            if new < (1.0 - hp.reassign_margin) * old {
                self.assign = fresh;
            }
        }
        let wide = c.target.perception_range + hp.wide_margin;
        let l = c.world.half_width - c.uav.radius;
        let mut desired = vec![[0.0f64; 2]; uavs.len()];
        for (g, &j) in active.iter().enumerate() {
            let members: Vec<usize> = (0..uavs.len()).filter(|&i| self.assign[i] == g).collect();
            if members.is_empty() {
                continue;
            }
            let tv = env.target_vel()[j];
            let q = [tpos[g][0] + tv[0] * hp.lead, tpos[g][1] + tv[1] * hp.lead];
            let centroid = members
                .iter()
                .fold([0.0, 0.0], |a, &i| [a[0] + uavs[i][0], a[1] + uavs[i][1]]);
            let centroid = [
                centroid[0] / members.len() as f64,
                centroid[1] / members.len() as f64,
            ];
            let phi0 = (centroid[1] - q[1]).atan2(centroid[0] - q[0]) + std::f64::consts::PI;
            let rho = self.ring[j];
            let nm = members.len();
            let slots: Vec<[f64; 2]> = (0..nm)
                .map(|m| {
                    let a = phi0 + std::f64::consts::TAU * m as f64 / nm as f64;
                    let mut s = [q[0] + rho * a.cos(), q[1] + rho * a.sin()];
                    s[0] = s[0].clamp(-l, l);
                    s[1] = s[1].clamp(-l, l);
                    for o in env.obstacle_pos() {
                        let d = dist(s, *o);
                        let clear = c.obstacle.radius + c.uav.radius + 0.02;
                        if d < clear && d > 1e-9 {
                            s = [
                                o[0] + (s[0] - o[0]) / d * clear,
                                o[1] + (s[1] - o[1]) / d * clear,
                            ];
                        }
                    }
                    s
                })
                .collect();
            let member_pos: Vec<[f64; 2]> = members.iter().map(|&i| uavs[i]).collect();
            let matching = match_slots(&member_pos, &slots);
            let mut max_err: f64 = 0.0;
            for (mi, &i) in members.iter().enumerate() {
                let slot = slots[matching[mi]];
                max_err = max_err.max(dist(uavs[i], slot));
                // Approach around the ring, not through it: while inside the wide ring and far
                // from the slot in angle, aim at a point further along the ring.
                let p = uavs[i];
                let r = dist(p, q);
                let th = (p[1] - q[1]).atan2(p[0] - q[0]);
                let ts = (slot[1] - q[1]).atan2(slot[0] - q[0]);
                let mut dth = ts - th;
                while dth > std::f64::consts::PI {
                    dth -= std::f64::consts::TAU;
                }
                while dth < -std::f64::consts::PI {
                    dth += std::f64::consts::TAU;
                }
                let aim = if r < wide + 0.15 && dth.abs() > 0.6 {
                    let a = th + dth.signum() * 0.6;
                    let rr = r.max(rho);
                    [q[0] + rr * a.cos(), q[1] + rr * a.sin()]
                } else {
                    slot
                };
                let mut v = [
                    (aim[0] - p[0]) * hp.gain + tv[0],
                    (aim[1] - p[1]) * hp.gain + tv[1],
                ];
                let s = (v[0] * v[0] + v[1] * v[1]).sqrt();
                if s > c.uav.max_speed {
                    v = [v[0] / s * c.uav.max_speed, v[1] / s * c.uav.max_speed];
                }
                desired[i] = v;
            }
            // 2. Contract once everybody is in position; widen again if the ring broke.
            self.ring[j] = if max_err < hp.slot_tolerance + (wide - rho) * 0.5 {
                (rho - hp.contract_rate).max(hp.tight_radius)
            } else if max_err > 2.0 * wide {
                wide
            } else {
                rho
            };
        }
        // 3. Repulsion from obstacles and neighbours, then pick the discrete action.
        let dt = c.world.dt;
        let keep = 1.0 - c.world.damping;
        for i in 0..uavs.len() {
            let p = uavs[i];
            let mut v = desired[i];
            for o in env.obstacle_pos() {
                let d = dist(p, *o);
                let clear = c.obstacle.radius + c.uav.radius + 0.15;
                if d < clear && d > 1e-9 {
                    let push = (clear - d) / 0.15 * 1.5;
                    v[0] += (p[0] - o[0]) / d * push;
                    v[1] += (p[1] - o[1]) / d * push;
                }
            }
            for (k2, q) in uavs.iter().enumerate() {
                if k2 == i {
                    continue;
                }
                let d = dist(p, *q);
                let clear = 2.0 * c.uav.radius + 0.05;
                if d < clear && d > 1e-9 {
                    let push = (clear - d) / clear * 1.0;
                    v[0] += (p[0] - q[0]) / d * push;
                    v[1] += (p[1] - q[1]) / d * push;
                }
            }
            let mut best = (f64::INFINITY, 0u8);
            for a in 0..N_ACTIONS as u8 {
                let dir = action_direction(a);
                let nv = [
                    keep * vel[i][0] + c.uav.accel * dir[0] * dt,
                    keep * vel[i][1] + c.uav.accel * dir[1] * dt,
                ];
                let e = (nv[0] - v[0]).powi(2) + (nv[1] - v[1]).powi(2);
                if e < best.0 {
                    best = (e, a);
                }
            }
            out[i] = best.1;
        }
    }
}

/// The scripted teams by name: `random` or `heuristic`.
pub fn team(name: &str, seed: u64) -> Option<Box<dyn Team + Send>> {
    match name {
        "random" => Some(Box::new(RandomTeam::new(seed))),
        "heuristic" => Some(Box::new(HeuristicTeam::new())),
        _ => None,
    }
}

/// Names accepted by [`team`].
pub const TEAMS: [&str; 2] = ["random", "heuristic"];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn balanced_assignment_gives_three_each() {
        let uavs = [
            [0.0, 0.0],
            [0.1, 0.0],
            [0.2, 0.0],
            [0.3, 0.0],
            [0.4, 0.0],
            [0.5, 0.0],
        ];
        let t = [[0.0, 1.0], [0.0, -1.0]];
        let a = balanced_assignment(&uavs, &t);
        assert_eq!(a.iter().filter(|&&j| j == 0).count(), 3);
        assert_eq!(a.iter().filter(|&&j| j == 1).count(), 3);
    }

    #[test]
    fn greedy_assignment_is_balanced_for_large_teams() {
        let uavs: Vec<[f64; 2]> = (0..20).map(|i| [i as f64 * 0.1, 0.0]).collect();
        let t = [[0.0, 1.0], [1.0, -1.0], [2.0, 0.0]];
        let a = balanced_assignment(&uavs, &t);
        let mut loads = [0; 3];
        a.iter().for_each(|&j| loads[j] += 1);
        loads.sort();
        assert_eq!(loads, [6, 7, 7]);
    }
}

/// Outcome of one scripted episode.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeSummary {
    /// Reset seed.
    pub seed: u64,
    /// All targets rounded up before the time limit.
    pub success: bool,
    /// Steps taken.
    pub steps: usize,
    /// Sum over steps of the mean per-UAV reward.
    pub mean_return: f64,
    /// Sums over steps of the mean per-UAV reward components (see [`crate::reward::COMPONENT_NAMES`]).
    pub components: [f64; crate::reward::N_COMPONENTS],
}

/// Plays one episode of `team` from `seed`, optionally recording it for rendering.
pub fn run_episode(
    env: &mut RoundupEnv,
    team: &mut dyn Team,
    seed: u64,
    mut record: Option<&mut crate::record::EpisodeRecord>,
) -> crate::error::Result<EpisodeSummary> {
    env.reset(seed)?;
    team.reset(env);
    if let Some(r) = record.as_deref_mut() {
        *r = crate::record::EpisodeRecord::start(env);
    }
    let n = env.n_uavs();
    let mut actions = vec![0u8; n];
    let mut ret = 0.0;
    let mut comps = [0.0; crate::reward::N_COMPONENTS];
    loop {
        team.act(env, &mut actions);
        let out = env.step(&actions)?;
        ret += env.rewards().iter().map(|&r| r as f64).sum::<f64>() / n as f64;
        for c in env.components() {
            for (s, v) in comps.iter_mut().zip(c.to_array()) {
                *s += v / n as f64;
            }
        }
        if let Some(r) = record.as_deref_mut() {
            r.push(env);
        }
        if out.done() {
            return Ok(EpisodeSummary {
                seed,
                success: out.terminal,
                steps: env.t(),
                mean_return: ret,
                components: comps,
            });
        }
    }
}
