//! The multi-UAV multi-target roundup environment (paper §5.1, spec §4.1–4.2).
//!
//! One step is a short list of named phases, in this order (private methods in backticks):
//! 0. `RoundupEnv::resolve_calls`: the moves of the step; the same as the actions unless the
//!    scenario has the call action (`uav.backoff_call_steps`, [`crate::backoff`]).
//! 1. `RoundupEnv::apply_actions`: UAV forces `accel·dir(a_i)` plus the noise ε of eq. 35;
//!    target forces from the escape strategy (or from outside).
//! 2. [`crate::physics::add_contact_forces`]: MPE soft contacts between all colliding pairs of
//!    UAVs, active targets and obstacles.
//! 3. `RoundupEnv::integrate`: the double integrator of eq. 35 with walls (spec A6).
//! 4. `RoundupEnv::roundup_check`: which active targets are rounded up (spec A3).
//! 5. `RoundupEnv::compute_rewards`: eqs. 36–41 from the post-step positions and the targets
//!    active before step 4.
//! 6. Rounded-up targets are frozen and deactivated (no observations, rewards or contacts).
//! 7. `RoundupEnv::observe`: observations, global state and masks (spec §4.2).
//!
//! The episode is `terminal` when every target is rounded up and `truncated` at step
//! `max_steps` (a time limit, not a terminal state).

use rand::RngExt;
use rand_chacha::ChaCha8Rng;

use crate::config::{PinProfile, ScenarioConfig, SuccessOn, TargetStrategy};
use crate::error::{EnvError, Result};
use crate::neighbours::Neighbours;
use crate::physics::{
    action_direction, add_contact_forces, integrate_walled, Bodies, SweepAndPrune,
};
use crate::reward::{boundary, enclosure_quality, Components};
use crate::rng::{stream, uniform, NormalStream, Stream};
use crate::roundup::is_rounded_up;
use crate::targets::{escape_force, WALL_ONSET_FRAC};

pub use crate::physics::{CALL_BACKOFF, N_ACTIONS};

/// Maximum rejection-sampling tries per entity at reset.
const PLACEMENT_TRIES: usize = 10_000;

/// What a step reports besides the buffers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct StepOutcome {
    /// All targets are rounded up (a true terminal state).
    pub terminal: bool,
    /// The time limit was reached without success (not terminal for bootstrapping).
    pub truncated: bool,
    /// Targets rounded up in this step.
    pub captured_now: usize,
}

impl StepOutcome {
    /// The episode is over (terminal or truncated).
    pub fn done(&self) -> bool {
        self.terminal || self.truncated
    }
}

/// The roundup environment. All per-step outputs live in buffers owned by the env
/// (no allocation per step); read them through the accessors after `reset`/`step`.
#[derive(Debug, Clone)]
pub struct RoundupEnv {
    cfg: ScenarioConfig,
    n: usize,
    k: usize,
    m: usize,
    obs_dim: usize,
    state_dim: usize,
    /// Bodies: UAVs `[0, n)`, targets `[n, n+k)`, obstacles `[n+k, n+k+m)`.
    bodies: Bodies,
    obstacle_vel: Vec<[f64; 2]>,
    contact_sweep: SweepAndPrune,
    near: Neighbours,
    active: Vec<bool>,
    captured_at: Vec<Option<usize>>,
    heading: Vec<f64>,
    rng_noise: NormalStream,
    rng_target: ChaCha8Rng,
    t: usize,
    finished: bool,
    seed: u64,
    // Outputs.
    obs: Vec<f32>,
    state: Vec<f32>,
    rewards: Vec<f32>,
    components: Vec<Components>,
    comm: Vec<u8>,
    visible: Vec<u8>,
    target_obs: Vec<f32>,
    // Scratch.
    captured_mask: Vec<bool>,
    nearest2: Vec<f64>,
    uav_scratch: Vec<[f64; 2]>,
    angle_scratch: Vec<f64>,
    dist_scratch: Vec<(f64, usize)>,
    /// UAVs within r_round of each target (for `reward.round_min_uavs`).
    round_count: Vec<usize>,
    /// Whether each UAV is near a target that enough UAVs are near.
    round_ok: Vec<bool>,
    /// Whether each target is flanked (`reward.round_ring_radius`).
    ringed: Vec<bool>,
    /// Φ of the enclosure shaping at the current state (0 when shaping is off).
    potential: f64,
    /// Φ_wall of the wall shaping at the current state (0 when it is off).
    wall_potential: f64,
    /// Steps left of each target's called back-off (`uav.backoff_call_steps`).
    backoff_left: Vec<usize>,
    /// The move each UAV made at the last step (a call resolved, a back-off applied).
    moves: Vec<u8>,
    /// Each UAV's action of the last step as a learner should credit it.
    taken: Vec<u8>,
    /// UAV-steps moved by called back-offs in this episode.
    backoff_moves: usize,
}

impl RoundupEnv {
    /// Builds an environment for a validated copy of `cfg`. Call [`Self::reset`] before stepping.
    pub fn new(cfg: ScenarioConfig) -> Result<Self> {
        cfg.validate()?;
        let (n, k, m) = (cfg.uavs, cfg.targets, cfg.obstacles);
        let mut bodies = Bodies::default();
        for _ in 0..n {
            bodies.push([0.0, 0.0], cfg.uav.radius, true);
        }
        for _ in 0..k {
            bodies.push([0.0, 0.0], cfg.target.radius, true);
        }
        for _ in 0..m {
            bodies.push([0.0, 0.0], cfg.obstacle.radius, false);
        }
        let obs_dim = cfg.obs_dim();
        let state_dim = cfg.state_dim();
        let target_obs_dim = cfg.target_obs_dim();
        Ok(Self {
            n,
            k,
            m,
            obs_dim,
            state_dim,
            bodies,
            obstacle_vel: vec![[0.0, 0.0]; m],
            contact_sweep: SweepAndPrune::default(),
            near: Neighbours::default(),
            nearest2: vec![f64::INFINITY; n],
            active: vec![true; k],
            captured_at: vec![None; k],
            heading: vec![0.0; k],
            rng_noise: NormalStream::new(stream(0, Stream::UavNoise)),
            rng_target: stream(0, Stream::Target),
            t: 0,
            finished: true,
            seed: 0,
            obs: vec![0.0; n * obs_dim],
            state: vec![0.0; state_dim],
            rewards: vec![0.0; n],
            components: vec![Components::default(); n],
            comm: vec![0; n * n],
            visible: vec![0; n * k],
            target_obs: vec![0.0; k * target_obs_dim],
            captured_mask: vec![false; k],
            uav_scratch: Vec::with_capacity(n),
            angle_scratch: Vec::with_capacity(n),
            dist_scratch: Vec::with_capacity(n),
            round_count: vec![0; k],
            round_ok: vec![true; n],
            ringed: vec![false; k],
            potential: 0.0,
            wall_potential: 0.0,
            backoff_left: vec![0; k],
            moves: vec![0; n],
            taken: vec![0; n],
            backoff_moves: 0,
            cfg,
        })
    }

    /// Starts a new episode from `seed`: the same seed gives the same episode, bit for bit.
    pub fn reset(&mut self, seed: u64) -> Result<()> {
        self.seed = seed;
        let mut rng = stream(seed, Stream::Reset);
        self.rng_noise = NormalStream::new(stream(seed, Stream::UavNoise));
        self.rng_target = stream(seed, Stream::Target);
        self.place(&mut rng)?;
        self.t = 0;
        self.finished = false;
        self.backoff_left.iter_mut().for_each(|b| *b = 0);
        self.moves.iter_mut().for_each(|a| *a = 0);
        self.taken.iter_mut().for_each(|a| *a = 0);
        self.backoff_moves = 0;
        self.active.iter_mut().for_each(|a| *a = true);
        self.captured_at.iter_mut().for_each(|c| *c = None);
        for j in 0..self.k {
            self.bodies.collide[self.n + j] = true;
            self.heading[j] = uniform(&mut rng, -std::f64::consts::PI, std::f64::consts::PI);
        }
        self.rewards.iter_mut().for_each(|r| *r = 0.0);
        self.components
            .iter_mut()
            .for_each(|c| *c = Components::default());
        self.refresh_neighbours();
        self.captured_mask.iter_mut().for_each(|c| *c = false);
        self.potential = self.enclosure_potential();
        self.wall_potential = self.wall_potential();
        self.observe();
        Ok(())
    }

    /// Φ_wall(s) of the wall shaping: −Σ over targets active and not rounded up at this step
    /// of how far past the walls' onset each of its coordinates is (0 at 80 % of the half
    /// width, where the walls start pushing a target back, 1 at the wall); 0 when
    /// `reward.wall_shaping_weight` is 0.
    fn wall_potential(&self) -> f64 {
        if self.cfg.reward.wall_shaping_weight == 0.0 {
            return 0.0;
        }
        let l = self.cfg.world.half_width;
        let onset = WALL_ONSET_FRAC * l;
        let mut phi = 0.0;
        for j in 0..self.k {
            if self.active[j] && !self.captured_mask[j] {
                let p = self.bodies.pos[self.n + j];
                for x in p {
                    phi -= ((x.abs() - onset) / (l - onset)).clamp(0.0, 1.0);
                }
            }
        }
        phi
    }

    /// Φ(s) of the enclosure shaping: −Σ over targets active and not rounded up at this
    /// step of (1 − enclosure quality); 0 when `reward.enclose_weight` is 0.
    fn enclosure_potential(&mut self) -> f64 {
        if self.cfg.reward.enclose_weight == 0.0 {
            return 0.0;
        }
        let n = self.n;
        let mut phi = 0.0;
        for j in 0..self.k {
            if self.active[j] && !self.captured_mask[j] {
                let q = enclosure_quality(
                    self.bodies.pos[n + j],
                    &self.bodies.pos[..n],
                    self.cfg.roundup.min_uavs,
                    self.cfg.roundup.radius,
                    &mut self.dist_scratch,
                    &mut self.angle_scratch,
                );
                phi -= 1.0 - q;
            }
        }
        phi
    }

    /// Rejection sampling of the initial positions (spec §4.1.2).
    fn place(&mut self, rng: &mut ChaCha8Rng) -> Result<()> {
        let (n, k, m) = (self.n, self.k, self.m);
        let c = &self.cfg;
        let ob = &c.obstacle;
        let sp = &c.spawn;
        let far = |p: [f64; 2], q: [f64; 2], d: f64| {
            (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) >= d * d
        };
        for o in 0..m {
            let mut placed = false;
            for _ in 0..PLACEMENT_TRIES {
                let p = [
                    uniform(rng, -ob.spawn_half, ob.spawn_half),
                    uniform(rng, -ob.spawn_half, ob.spawn_half),
                ];
                if (0..o).all(|q| far(p, self.bodies.pos[n + k + q], ob.min_separation)) {
                    self.bodies.pos[n + k + o] = p;
                    placed = true;
                    break;
                }
            }
            if !placed {
                return Err(EnvError::Placement {
                    what: "obstacles",
                    tries: PLACEMENT_TRIES,
                });
            }
            self.obstacle_vel[o] = if ob.moving {
                let a = uniform(rng, 0.0, std::f64::consts::TAU);
                [ob.speed * a.cos(), ob.speed * a.sin()]
            } else {
                [0.0, 0.0]
            };
        }
        let obstacle_clear = ob.radius + sp.obstacle_clearance;
        // Targets first, then UAVs (UAVs must keep clear of the targets).
        for idx in (n..n + k).chain(0..n) {
            let is_target = idx >= n;
            let mut placed = false;
            for _ in 0..PLACEMENT_TRIES {
                let p = [
                    uniform(rng, -sp.half, sp.half),
                    uniform(rng, -sp.half, sp.half),
                ];
                let clear_obstacles =
                    (0..m).all(|q| far(p, self.bodies.pos[n + k + q], obstacle_clear));
                let ok = clear_obstacles
                    && if is_target {
                        (n..idx).all(|q| far(p, self.bodies.pos[q], sp.target_target))
                    } else {
                        (n..n + k).all(|q| far(p, self.bodies.pos[q], sp.uav_target))
                            && (0..idx).all(|q| far(p, self.bodies.pos[q], sp.uav_uav))
                    };
                if ok {
                    self.bodies.pos[idx] = p;
                    placed = true;
                    break;
                }
            }
            if !placed {
                return Err(EnvError::Placement {
                    what: if is_target { "targets" } else { "uavs" },
                    tries: PLACEMENT_TRIES,
                });
            }
        }
        for v in self.bodies.vel.iter_mut() {
            *v = [0.0, 0.0];
        }
        Ok(())
    }

    /// Advances one step with the scripted target strategy. `uav_actions[i]` ∈
    /// 0..[`Self::n_actions`].
    pub fn step(&mut self, uav_actions: &[u8]) -> Result<StepOutcome> {
        if self.cfg.target.strategy == TargetStrategy::External {
            return Err(EnvError::InvalidAction {
                who: "target",
                detail: "the scenario's target strategy is `external`: use step_with_targets"
                    .into(),
            });
        }
        self.step_inner(uav_actions, None)
    }

    /// Advances one step with the targets driven by `target_actions[j]` ∈ 0..5
    /// (entries of rounded-up targets are ignored).
    pub fn step_with_targets(
        &mut self,
        uav_actions: &[u8],
        target_actions: &[u8],
    ) -> Result<StepOutcome> {
        check_actions("target", target_actions, self.k, N_ACTIONS)?;
        self.step_inner(uav_actions, Some(target_actions))
    }

    fn step_inner(
        &mut self,
        uav_actions: &[u8],
        target_actions: Option<&[u8]>,
    ) -> Result<StepOutcome> {
        if self.finished {
            return Err(EnvError::EpisodeOver);
        }
        check_actions("uav", uav_actions, self.n, self.n_actions())?;
        self.resolve_calls(uav_actions);
        self.apply_actions(target_actions);
        add_contact_forces(
            &mut self.bodies,
            &mut self.contact_sweep,
            self.cfg.world.contact_margin,
            self.cfg.world.contact_force,
        );
        self.integrate();
        self.refresh_neighbours();
        let captured_now = self.roundup_check();
        let all_captured = self
            .active
            .iter()
            .zip(&self.captured_mask)
            .all(|(a, c)| !a || *c);
        self.compute_rewards(all_captured, captured_now);
        for j in 0..self.k {
            if self.captured_mask[j] {
                self.active[j] = false;
                self.captured_at[j] = Some(self.t + 1);
                self.bodies.collide[self.n + j] = false;
                self.bodies.vel[self.n + j] = [0.0, 0.0];
            }
        }
        self.t += 1;
        let terminal = all_captured;
        let truncated = !terminal && self.t >= self.cfg.max_steps;
        self.finished = terminal || truncated;
        self.observe();
        Ok(StepOutcome {
            terminal,
            truncated,
            captured_now,
        })
    }

    /// Phase 0: the moves of this step (`moves`) and what each UAV is credited with
    /// (`taken`). Without `uav.backoff_call_steps` both are the actions. With it, a
    /// [`CALL_BACKOFF`] starts a back-off of every active target within
    /// `uav.backoff_call_reach` of the caller that is pinned at a wall and not backed off
    /// already; while a target's back-off lasts, every UAV within the reach of it moves straight
    /// away from it (module `backoff`), and is credited with that move unless it called at this
    /// step. A call that starts nothing is a no-op.
    fn resolve_calls(&mut self, uav_actions: &[u8]) {
        let (uavs, rest) = self.bodies.pos.split_at(self.n);
        self.backoff_moves += crate::backoff::resolve_calls(
            &self.cfg,
            uavs,
            &rest[..self.k],
            &self.active,
            uav_actions,
            &mut crate::backoff::CallState {
                left: &mut self.backoff_left,
                moves: &mut self.moves,
                taken: &mut self.taken,
            },
        );
    }

    /// Phase 1: action forces (with the noise ε of eq. 35 on UAVs) and target escape forces.
    fn apply_actions(&mut self, target_actions: Option<&[u8]>) {
        let (n, k, m) = (self.n, self.k, self.m);
        let accel_u = self.cfg.uav.accel;
        let noise = self.cfg.uav.noise_std;
        for (i, &a) in self.moves.iter().enumerate() {
            let d = action_direction(a);
            let mut f = [accel_u * d[0], accel_u * d[1]];
            if noise > 0.0 {
                f[0] += noise * self.rng_noise.sample();
                f[1] += noise * self.rng_noise.sample();
            }
            self.bodies.force[i] = f;
        }
        if target_actions.is_none() {
            // Which UAVs each target perceives (pre-step positions).
            let rt = self.cfg.target.perception_range;
            self.near
                .gather(&self.bodies.pos[..n + k], n, &self.active, rt, 0.0);
        }
        let (uavs, rest) = self.bodies.pos.split_at(n);
        let obstacles = &rest[k..k + m];
        for j in 0..k {
            self.bodies.force[n + j] = if !self.active[j] {
                [0.0, 0.0]
            } else if let Some(ta) = target_actions {
                let d = action_direction(ta[j]);
                [self.cfg.target.accel * d[0], self.cfg.target.accel * d[1]]
            } else {
                let seen = self.near.of_target(j).iter().map(|p| uavs[p.0 as usize]);
                escape_force(
                    &self.cfg,
                    rest[j],
                    seen,
                    obstacles,
                    &mut self.heading[j],
                    &mut self.rng_target,
                )
            };
        }
        for o in 0..m {
            self.bodies.force[n + k + o] = [0.0, 0.0];
        }
    }

    /// Phase 3: integrate UAVs and active targets; drift moving obstacles.
    fn integrate(&mut self) {
        let w = &self.cfg.world;
        let (n, k) = (self.n, self.k);
        for i in 0..n + k {
            if i >= n && !self.active[i - n] {
                continue;
            }
            let vmax = if i < n {
                self.cfg.uav.max_speed
            } else {
                self.cfg.target.max_speed
            };
            let f = self.bodies.force[i];
            integrate_walled(
                &mut self.bodies.pos[i],
                &mut self.bodies.vel[i],
                f,
                w.dt,
                w.damping,
                vmax,
                w.half_width,
            );
        }
        if self.cfg.obstacle.moving {
            let lim = self.cfg.obstacle.spawn_half;
            for o in 0..self.m {
                let p = &mut self.bodies.pos[n + k + o];
                let v = &mut self.obstacle_vel[o];
                for a in 0..2 {
                    p[a] += v[a] * w.dt;
                    if p[a].abs() > lim {
                        p[a] = p[a].clamp(-lim, lim);
                        v[a] = -v[a];
                    }
                }
            }
        }
    }

    /// Phase 4: marks in `captured_mask` the active targets rounded up now (spec A3).
    fn roundup_check(&mut self) -> usize {
        let n = self.n;
        let mut count = 0;
        for j in 0..self.k {
            let hit = self.active[j] && {
                let pos = &self.bodies.pos;
                self.uav_scratch.clear();
                self.uav_scratch
                    .extend(self.near.of_target(j).iter().map(|p| pos[p.0 as usize]));
                is_rounded_up(
                    pos[n + j],
                    &self.uav_scratch,
                    self.cfg.roundup.radius,
                    self.cfg.roundup.min_uavs,
                    &mut self.angle_scratch,
                )
            };
            self.captured_mask[j] = hit;
            count += hit as usize;
        }
        count
    }

    /// Phase 5: eqs. 36–41 for every UAV (spec §4.1.3 step 6).
    fn compute_rewards(&mut self, all_captured: bool, captured_now: usize) {
        let phi_next = self.enclosure_potential();
        let shape = self.cfg.reward.enclose_weight
            * (self.cfg.reward.shaping_gamma * phi_next - self.potential);
        self.potential = phi_next;
        // The wall shaping is added only when on, so that runs without it keep their bits.
        let shape = if self.cfg.reward.wall_shaping_weight == 0.0 {
            shape
        } else {
            let wall_next = self.wall_potential();
            let wall = self.cfg.reward.wall_shaping_weight
                * (self.cfg.reward.shaping_gamma * wall_next - self.wall_potential);
            self.wall_potential = wall_next;
            shape + wall
        };
        let (n, k, m) = (self.n, self.k, self.m);
        let r = &self.cfg.reward;
        let round_r2 = self.cfg.roundup.radius * self.cfg.roundup.radius;
        let pos = &self.bodies.pos;
        // Nearest active target: from the neighbour pairs, scanning all targets only for a
        // UAV that has none within the neighbour cutoff.
        self.nearest2.iter_mut().for_each(|d| *d = f64::INFINITY);
        for &(i, _, d2) in self.near.uav_target() {
            let d = &mut self.nearest2[i as usize];
            *d = d.min(d2);
        }
        // With `round_min_uavs`, R_round needs company: enough UAVs near the same target.
        let min_near = r.round_min_uavs;
        if min_near > 1 {
            self.round_count.iter_mut().for_each(|c| *c = 0);
            self.round_ok.iter_mut().for_each(|o| *o = false);
            for &(_, j, d2) in self.near.uav_target() {
                if d2 <= round_r2 {
                    self.round_count[j as usize] += 1;
                }
            }
            for &(i, j, d2) in self.near.uav_target() {
                if d2 <= round_r2 && self.round_count[j as usize] >= min_near {
                    self.round_ok[i as usize] = true;
                }
            }
        }
        // With `round_ring_radius`, R_round needs a flanked target: the UAVs within the ring
        // radius leave no bearing gap wider than `round_ring_gap_deg`.
        let ring = r.round_ring_radius;
        if ring > 0.0 {
            let max_gap = r.round_ring_gap_deg.to_radians();
            for j in 0..k {
                let q = pos[n + j];
                let within = pos[..n]
                    .iter()
                    .copied()
                    .filter(|p| (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) <= ring * ring);
                self.ringed[j] = self.active[j]
                    && crate::roundup::largest_bearing_gap(q, within, &mut self.angle_scratch)
                        <= max_gap;
            }
            for i in 0..n {
                let p = pos[i];
                self.round_ok[i] = (min_near <= 1 || self.round_ok[i])
                    && (0..k).any(|j| {
                        let q = pos[n + j];
                        self.ringed[j] && (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) <= round_r2
                    });
            }
        }
        // With `round_wall_margin`, no R_round near a target pressed against a wall: it cannot
        // be strictly inside the hull of UAVs that are inside the arena, so hovering there
        // pays forever and rounds nothing up.
        let margin = r.round_wall_margin;
        let l = self.cfg.world.half_width;
        // A target within the margin of a wall is pinned there (used by `pin_penalty` too).
        let pinned = |q: [f64; 2]| l - q[0].abs() < margin || l - q[1].abs() < margin;
        if margin > 0.0 {
            for i in 0..n {
                let p = pos[i];
                let earlier = (min_near <= 1 && ring <= 0.0) || self.round_ok[i];
                self.round_ok[i] = earlier
                    && (0..k).any(|j| {
                        let q = pos[n + j];
                        self.active[j]
                            && !pinned(q)
                            && (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) <= round_r2
                    });
            }
        }
        let gated = min_near > 1 || ring > 0.0 || margin > 0.0;
        for i in 0..n {
            let p = pos[i];
            if self.nearest2[i].is_infinite() {
                for j in 0..k {
                    if self.active[j] {
                        let q = pos[n + j];
                        self.nearest2[i] =
                            self.nearest2[i].min((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2));
                    }
                }
            }
            let nearest2 = self.nearest2[i];
            let mut coll = 0.0;
            let ob_r = self.cfg.uav.radius + self.cfg.obstacle.radius;
            for o in 0..m {
                let q = pos[n + k + o];
                if (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) < ob_r * ob_r {
                    coll -= r.collision_penalty;
                }
            }
            self.components[i] = Components {
                dist: if nearest2.is_finite() {
                    -nearest2.sqrt()
                } else {
                    0.0
                },
                coll,
                cross: -r.boundary_scale * (boundary(p[0].abs()) + boundary(p[1].abs())),
                round: if nearest2 <= round_r2 && (!gated || self.round_ok[i]) {
                    r.round_bonus
                } else {
                    0.0
                },
                succ: match r.success_on {
                    SuccessOn::All if all_captured => r.success_bonus,
                    SuccessOn::All => 0.0,
                    SuccessOn::Each => r.success_bonus * captured_now as f64,
                },
                shape,
                pin: 0.0,
            };
        }
        // With `pin_penalty`, the UAVs that keep a target pinned at a wall (those within its
        // perception range, whose presence it flees, or within `pin_reach`) pay for it:
        // backing off lets the walls' push free the target, which staying can never round up.
        if r.pin_penalty > 0.0 {
            let reach = match r.pin_reach {
                d if d > 0.0 => d,
                _ => self.cfg.target.perception_range,
            };
            let seen2 = reach * reach;
            let linear = r.pin_profile == PinProfile::Linear;
            for j in 0..k {
                let q = pos[n + j];
                if !self.active[j] || !pinned(q) {
                    continue;
                }
                for (c, p) in self.components.iter_mut().zip(&pos[..n]) {
                    let d2 = (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2);
                    if d2 < seen2 {
                        c.pin -= if linear {
                            r.pin_penalty * (1.0 - d2.sqrt() / reach)
                        } else {
                            r.pin_penalty
                        };
                    }
                }
            }
        }
        // UAV–UAV overlaps (eq. 39): pairs closer than 2·d_u.
        let pair_d2 = (2.0 * self.cfg.uav.radius).powi(2);
        for &(i, j, d2) in self.near.uav_uav() {
            if d2 < pair_d2 {
                self.components[i as usize].coll -= r.collision_penalty;
                self.components[j as usize].coll -= r.collision_penalty;
            }
        }
        for i in 0..n {
            self.rewards[i] = self.components[i].total(r.w_round, r.w_succ) as f32;
        }
    }

    /// Gathers the UAV–UAV and UAV–target pairs that rewards and observations need.
    fn refresh_neighbours(&mut self) {
        let c = &self.cfg;
        let ut = c.uav.detection_range.max(c.roundup.radius);
        let uu = c.uav.comm_range.max(2.0 * c.uav.radius);
        self.near.gather(
            &self.bodies.pos[..self.n + self.k],
            self.n,
            &self.active,
            ut,
            uu,
        );
    }

    /// Phase 7: observations (spec §4.2), global state, comm adjacency and visibility.
    fn observe(&mut self) {
        let (n, k, m) = (self.n, self.k, self.m);
        let c = &self.cfg;
        let l = c.world.half_width;
        let vu = c.uav.max_speed;
        let vt = c.target.max_speed;
        let rc = c.uav.comm_range;
        let rd = c.uav.detection_range;
        let pos = &self.bodies.pos;
        let vel = &self.bodies.vel;
        // Communication adjacency and target visibility from the neighbour pairs.
        self.comm.iter_mut().for_each(|x| *x = 0);
        for &(i, j, d2) in self.near.uav_uav() {
            if d2 <= rc * rc {
                let (i, j) = (i as usize, j as usize);
                self.comm[i * n + j] = 1;
                self.comm[j * n + i] = 1;
            }
        }
        self.visible.iter_mut().for_each(|x| *x = 0);
        for &(i, j, d2) in self.near.uav_target() {
            if self.active[j as usize] && d2 <= rd * rd {
                self.visible[i as usize * k + j as usize] = 1;
            }
        }
        let comm = &self.comm;
        let od = self.obs_dim;
        self.obs.iter_mut().for_each(|x| *x = 0.0);
        let other_base = 4;
        let target_base = other_base + 5 * (n - 1);
        let obstacle_base = target_base + 5 * k;
        for i in 0..n {
            let o = &mut self.obs[i * od..(i + 1) * od];
            let p = pos[i];
            let v = vel[i];
            o[0] = (p[0] / l) as f32;
            o[1] = (p[1] / l) as f32;
            o[2] = (v[0] / vu) as f32;
            o[3] = (v[1] / vu) as f32;
            for j in 0..n {
                if j == i || comm[i * n + j] == 0 {
                    continue;
                }
                let slot = other_base + 5 * if j < i { j } else { j - 1 };
                o[slot] = 1.0;
                o[slot + 1] = ((pos[j][0] - p[0]) / rc) as f32;
                o[slot + 2] = ((pos[j][1] - p[1]) / rc) as f32;
                o[slot + 3] = ((vel[j][0] - v[0]) / (2.0 * vu)) as f32;
                o[slot + 4] = ((vel[j][1] - v[1]) / (2.0 * vu)) as f32;
            }
            for j in 0..k {
                let q = pos[n + j];
                let dx = q[0] - p[0];
                let dy = q[1] - p[1];
                if self.visible[i * k + j] == 1 {
                    let s = target_base + 5 * j;
                    o[s] = 1.0;
                    o[s + 1] = (dx / rd) as f32;
                    o[s + 2] = (dy / rd) as f32;
                    o[s + 3] = (vel[n + j][0] / vt) as f32;
                    o[s + 4] = (vel[n + j][1] / vt) as f32;
                }
            }
            for q in 0..m {
                let op = pos[n + k + q];
                let dx = op[0] - p[0];
                let dy = op[1] - p[1];
                if dx * dx + dy * dy <= rd * rd {
                    let s = obstacle_base + 4 * q;
                    o[s] = 1.0;
                    o[s + 1] = (dx / rd) as f32;
                    o[s + 2] = (dy / rd) as f32;
                    o[s + 3] = (c.obstacle.radius / rd) as f32;
                }
            }
        }
        // Global state: UAVs (p/L, v/vmax), targets (active, p/L, v/vmax_t), obstacles (p/L, r), t/T.
        let s = &mut self.state;
        let mut w = 0;
        for i in 0..n {
            s[w..w + 4].copy_from_slice(&[
                (pos[i][0] / l) as f32,
                (pos[i][1] / l) as f32,
                (vel[i][0] / vu) as f32,
                (vel[i][1] / vu) as f32,
            ]);
            w += 4;
        }
        for j in 0..k {
            let (p, v) = (pos[n + j], vel[n + j]);
            s[w..w + 5].copy_from_slice(&[
                self.active[j] as u8 as f32,
                (p[0] / l) as f32,
                (p[1] / l) as f32,
                (v[0] / vt) as f32,
                (v[1] / vt) as f32,
            ]);
            w += 5;
        }
        for q in 0..m {
            let p = pos[n + k + q];
            s[w..w + 3].copy_from_slice(&[
                (p[0] / l) as f32,
                (p[1] / l) as f32,
                c.obstacle.radius as f32,
            ]);
            w += 3;
        }
        s[w] = (self.t as f64 / c.max_steps as f64) as f32;
        if c.target.strategy == TargetStrategy::External {
            self.observe_targets();
        }
    }

    /// Observations of the targets, for learned target policies (spec §4.1.4 `learned`):
    /// own `p/L, v/vmax_t`; per UAV `[seen, Δp/R_tdet]` within R_tdet; per obstacle `Δp/L`.
    fn observe_targets(&mut self) {
        let (n, k, m) = (self.n, self.k, self.m);
        let c = &self.cfg;
        let l = c.world.half_width;
        let rt = c.target.perception_range;
        let d = self.target_obs_dim();
        let pos = &self.bodies.pos;
        let vel = &self.bodies.vel;
        self.target_obs.iter_mut().for_each(|x| *x = 0.0);
        for j in 0..k {
            if !self.active[j] {
                continue;
            }
            let o = &mut self.target_obs[j * d..(j + 1) * d];
            let p = pos[n + j];
            o[0] = (p[0] / l) as f32;
            o[1] = (p[1] / l) as f32;
            o[2] = (vel[n + j][0] / c.target.max_speed) as f32;
            o[3] = (vel[n + j][1] / c.target.max_speed) as f32;
            for i in 0..n {
                let dx = pos[i][0] - p[0];
                let dy = pos[i][1] - p[1];
                if dx * dx + dy * dy <= rt * rt {
                    o[4 + 3 * i] = 1.0;
                    o[5 + 3 * i] = (dx / rt) as f32;
                    o[6 + 3 * i] = (dy / rt) as f32;
                }
            }
            for q in 0..m {
                let op = pos[n + k + q];
                o[4 + 3 * n + 2 * q] = ((op[0] - p[0]) / l) as f32;
                o[5 + 3 * n + 2 * q] = ((op[1] - p[1]) / l) as f32;
            }
        }
    }

    /// Changes the targets' perception range from the next step on (a training
    /// curriculum; the scenario otherwise stays as built).
    pub fn set_target_perception_range(&mut self, range: f64) -> Result<()> {
        if !(range.is_finite() && range > 0.0 && range <= 1e6) {
            return Err(crate::error::invalid(
                "target.perception_range",
                range,
                "a finite number in (0, 1e6]",
            ));
        }
        self.cfg.target.perception_range = range;
        Ok(())
    }

    // ---- accessors -------------------------------------------------------------------

    /// The scenario.
    pub fn config(&self) -> &ScenarioConfig {
        &self.cfg
    }
    /// Number of UAVs N.
    pub fn n_uavs(&self) -> usize {
        self.n
    }
    /// Number of targets K.
    pub fn n_targets(&self) -> usize {
        self.k
    }
    /// Number of obstacles M.
    pub fn n_obstacles(&self) -> usize {
        self.m
    }
    /// Observation length per UAV.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }
    /// Global state length.
    pub fn state_dim(&self) -> usize {
        self.state_dim
    }
    /// Target observation length (external/learned targets): 4 + 3N + 2M.
    pub fn target_obs_dim(&self) -> usize {
        self.cfg.target_obs_dim()
    }
    /// All UAV observations, row-major `[N, obs_dim]`.
    pub fn obs(&self) -> &[f32] {
        &self.obs
    }
    /// The observation of UAV `i`.
    pub fn obs_of(&self, i: usize) -> &[f32] {
        &self.obs[i * self.obs_dim..(i + 1) * self.obs_dim]
    }
    /// The global state vector.
    pub fn state(&self) -> &[f32] {
        &self.state
    }
    /// Per-UAV rewards R_ex of the last step (eq. 36).
    pub fn rewards(&self) -> &[f32] {
        &self.rewards
    }
    /// Per-UAV unweighted reward components of the last step.
    pub fn components(&self) -> &[Components] {
        &self.components
    }
    /// Number of UAV actions: [`N_ACTIONS`] moves, and [`CALL_BACKOFF`] where
    /// `uav.backoff_call_steps > 0`.
    pub fn n_actions(&self) -> usize {
        N_ACTIONS + (self.cfg.uav.backoff_call_steps > 0) as usize
    }
    /// Each UAV's action of the last step as a learner should store it: the action it chose,
    /// except that a UAV moved by a called back-off is credited with the move it made (unless
    /// it called at that step). The actions themselves where no back-off is called.
    pub fn taken_actions(&self) -> &[u8] {
        &self.taken
    }
    /// UAV-steps moved by called back-offs in this episode.
    pub fn backoff_moves(&self) -> usize {
        self.backoff_moves
    }
    /// Communication adjacency, row-major `[N, N]`, 1 if within R_comm (diagonal 0).
    pub fn comm(&self) -> &[u8] {
        &self.comm
    }
    /// Target visibility, row-major `[N, K]`: active and within R_det.
    pub fn visible(&self) -> &[u8] {
        &self.visible
    }
    /// Which targets are still active (not rounded up).
    pub fn active(&self) -> &[bool] {
        &self.active
    }
    /// The step (1-based) at which each target was rounded up, if it was.
    pub fn captured_at(&self) -> &[Option<usize>] {
        &self.captured_at
    }
    /// Target observations `[K, target_obs_dim]` (filled only for the `external` strategy).
    pub fn target_obs(&self) -> &[f32] {
        &self.target_obs
    }
    /// Rewards of learned targets for the last step (spec §4.1.4, MPE `simple_tag` style):
    /// `−10·1[rounded up now] − #{UAVs within r_round} − Σ_a bMPE(|p_a|/2) + 0.1·min_u ‖p_u − p_j‖`,
    /// where bMPE is MPE's `bound()` on the half-scale coordinate; 0 for targets rounded up
    /// earlier. Written into `out[K]`.
    pub fn target_rewards(&self, out: &mut [f32]) {
        let (n, k) = (self.n, self.k);
        let rr = self.cfg.roundup.radius;
        let bound = crate::mpe_tag::bound;
        for (j, r) in out.iter_mut().enumerate().take(k) {
            let now = self.captured_at[j] == Some(self.t);
            if !self.active[j] && !now {
                *r = 0.0;
                continue;
            }
            let p = self.bodies.pos[n + j];
            let mut near = 0usize;
            let mut closest = f64::INFINITY;
            for u in &self.bodies.pos[..n] {
                let d = ((u[0] - p[0]).powi(2) + (u[1] - p[1]).powi(2)).sqrt();
                near += (d <= rr) as usize;
                closest = closest.min(d);
            }
            let walls = bound(p[0].abs() / 2.0) + bound(p[1].abs() / 2.0);
            *r = (-10.0 * now as u8 as f64 - near as f64 - walls + 0.1 * closest) as f32;
        }
    }

    /// UAV positions.
    pub fn uav_pos(&self) -> &[[f64; 2]] {
        &self.bodies.pos[..self.n]
    }
    /// UAV velocities.
    pub fn uav_vel(&self) -> &[[f64; 2]] {
        &self.bodies.vel[..self.n]
    }
    /// Target positions (rounded-up targets stay where they were caught).
    pub fn target_pos(&self) -> &[[f64; 2]] {
        &self.bodies.pos[self.n..self.n + self.k]
    }
    /// Target velocities.
    pub fn target_vel(&self) -> &[[f64; 2]] {
        &self.bodies.vel[self.n..self.n + self.k]
    }
    /// Obstacle centres.
    pub fn obstacle_pos(&self) -> &[[f64; 2]] {
        &self.bodies.pos[self.n + self.k..]
    }
    /// Steps taken in this episode.
    pub fn t(&self) -> usize {
        self.t
    }
    /// Whether the episode has ended.
    pub fn is_finished(&self) -> bool {
        self.finished
    }
    /// The seed of the current episode.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// Overwrites positions and velocities (for tests and parity checks). Lengths must match.
    pub fn set_kinematics(
        &mut self,
        uav_pos: &[[f64; 2]],
        uav_vel: &[[f64; 2]],
        target_pos: &[[f64; 2]],
        target_vel: &[[f64; 2]],
        obstacle_pos: &[[f64; 2]],
    ) -> Result<()> {
        let (n, k, m) = (self.n, self.k, self.m);
        let lens = [
            (uav_pos.len(), n, "uav_pos"),
            (uav_vel.len(), n, "uav_vel"),
            (target_pos.len(), k, "target_pos"),
            (target_vel.len(), k, "target_vel"),
            (obstacle_pos.len(), m, "obstacle_pos"),
        ];
        for (got, want, field) in lens {
            if got != want {
                return Err(crate::error::invalid(
                    field,
                    got,
                    &format!("exactly {want} entries"),
                ));
            }
        }
        self.bodies.pos[..n].copy_from_slice(uav_pos);
        self.bodies.vel[..n].copy_from_slice(uav_vel);
        self.bodies.pos[n..n + k].copy_from_slice(target_pos);
        self.bodies.vel[n..n + k].copy_from_slice(target_vel);
        self.bodies.pos[n + k..].copy_from_slice(obstacle_pos);
        self.refresh_neighbours();
        self.potential = self.enclosure_potential();
        self.wall_potential = self.wall_potential();
        self.observe();
        Ok(())
    }

    /// A uniformly random action per UAV (the `random` team), from `rng`.
    pub fn random_actions(&self, rng: &mut ChaCha8Rng, out: &mut [u8]) {
        for a in out.iter_mut() {
            *a = rng.random_range(0..N_ACTIONS as u8);
        }
    }
}

fn check_actions(who: &'static str, actions: &[u8], want: usize, allowed: usize) -> Result<()> {
    if actions.len() != want {
        return Err(EnvError::InvalidAction {
            who,
            detail: format!("expected {want} actions, got {}", actions.len()),
        });
    }
    if let Some((i, a)) = actions
        .iter()
        .enumerate()
        .find(|(_, a)| **a as usize >= allowed)
    {
        return Err(EnvError::InvalidAction {
            who,
            detail: format!("action[{i}] = {a}, allowed 0..{allowed}"),
        });
    }
    Ok(())
}
