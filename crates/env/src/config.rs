//! Scenario configuration: every constant of the roundup world (spec §4.1.1), as data.
//!
//! A scenario is plain data (a registered constant or a TOML file), never a subclass.
//! Every field has a default equal to the spec's value; a TOML file only lists what it
//! changes. Unknown keys are rejected, and [`ScenarioConfig::validate`] checks every
//! range and names the field on failure.

use serde::{Deserialize, Serialize};

use crate::error::{invalid, EnvError, Result};

/// How the targets choose their motion (spec §4.1.4, A35).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TargetStrategy {
    /// Deterministic inverse-distance flee from visible UAVs, plus wall and obstacle repulsion.
    Simple,
    /// The flee direction rotated by N(0, rotation_std²), or uniform with probability `random_prob`.
    Randomized,
    /// Targets are driven by actions given from outside (e.g. a learned target policy).
    External,
}

impl TargetStrategy {
    /// Lower-case name as used in TOML and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            TargetStrategy::Simple => "simple",
            TargetStrategy::Randomized => "randomized",
            TargetStrategy::External => "external",
        }
    }
}

/// Where the randomized strategy's uniformly random moves apply (see docs/env.md, calibration).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RandomScope {
    /// Spec §4.1.4 literally: the random direction replaces the flee direction only while a
    /// UAV is in sight (otherwise the target wanders as `simple`).
    Flee,
    /// Calibrated default: with probability `random_prob` any step (seen or not) is a
    /// full-force move in a uniformly random direction.
    Step,
}

/// World-wide physical constants (MPE conventions, spec A1/A6).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WorldConfig {
    /// Half width L of the square arena [−L, L]² (A1: 2.0). Positions are clipped at ±L.
    pub half_width: f64,
    /// Integration time step in seconds (MPE: 0.1).
    pub dt: f64,
    /// Velocity damping per step, v ← (1 − damping)·v (MPE: 0.25).
    pub damping: f64,
    /// Stiffness of the soft contact force (MPE `contact_force`: 100).
    pub contact_force: f64,
    /// Softness k of the contact penetration log(1 + exp(−(d − d_min)/k))·k (MPE: 1e-3).
    pub contact_margin: f64,
}

impl Default for WorldConfig {
    fn default() -> Self {
        Self {
            half_width: 2.0,
            dt: 0.1,
            damping: 0.25,
            contact_force: 100.0,
            contact_margin: 1e-3,
        }
    }
}

/// UAV constants (spec A5, A9).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct UavConfig {
    /// Physical radius, also the safe distance d_u of eq. 39 (0.15).
    pub radius: f64,
    /// Force magnitude of a move action (3.0).
    pub accel: f64,
    /// Speed limit (1.0).
    pub max_speed: f64,
    /// Standard deviation of the acceleration noise ε of eq. 35 (0.3 = 10 % of accel).
    pub noise_std: f64,
    /// R_det: a UAV sees targets and obstacles within this range (1.5).
    pub detection_range: f64,
    /// R_comm: a UAV sees and talks to other UAVs within this range (1.5).
    pub comm_range: f64,
    /// Steps of a joint back-off a UAV may call with a sixth action
    /// ([`crate::env::CALL_BACKOFF`]): when it calls and an active target within
    /// `backoff_call_reach` of it is pinned at a wall, every UAV within that reach of the
    /// target moves straight away from it for this many steps (module `backoff`; not in the
    /// paper; results/learnability.md, "A back-off the policy calls"). 0 = off: the five
    /// actions of spec A7.
    pub backoff_call_steps: usize,
    /// Reach of a called back-off (0.75: outside the targets' perception range of 0.5 with
    /// a margin); at most `comm_range / 2`, so every UAV it moves is within R_comm of the
    /// caller, who is within the reach of the same target.
    pub backoff_call_reach: f64,
}

impl Default for UavConfig {
    fn default() -> Self {
        Self {
            radius: 0.15,
            accel: 3.0,
            max_speed: 1.0,
            noise_std: 0.3,
            detection_range: 1.5,
            comm_range: 1.5,
            backoff_call_steps: 0,
            backoff_call_reach: 0.75,
        }
    }
}

/// Target constants and escape strategy (spec A5, §4.1.4).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TargetConfig {
    /// Physical radius used by contacts (0.10).
    pub radius: f64,
    /// Roundup safety distance d_t of eq. 41 (0.35).
    pub safe_distance: f64,
    /// Force magnitude of the escape (4.0: faster than the UAVs).
    pub accel: f64,
    /// Speed limit (1.3: faster than the UAVs).
    pub max_speed: f64,
    /// R_tdet: a target reacts to UAVs within this range (see docs/env.md, calibration).
    pub perception_range: f64,
    /// Escape strategy: `simple`, `randomized` or `external`.
    pub strategy: TargetStrategy,
    /// `randomized`: probability per step of a uniformly random direction (0.3).
    pub random_prob: f64,
    /// `randomized`: where the random moves apply, `step` (default) or `flee` (spec literal).
    pub random_scope: RandomScope,
    /// `randomized`: std of the rotation applied to the flee direction, radians (π/6).
    pub rotation_std: f64,
    /// Wander (no UAV visible): force as a fraction of `accel` (0.3).
    pub wander_accel_frac: f64,
    /// Wander: std of the heading change per step, radians (0.3).
    pub wander_turn_std: f64,
}

impl Default for TargetConfig {
    fn default() -> Self {
        Self {
            radius: 0.10,
            safe_distance: 0.35,
            accel: 4.0,
            max_speed: 1.3,
            perception_range: 0.5,
            strategy: TargetStrategy::Simple,
            random_prob: 0.3,
            random_scope: RandomScope::Step,
            rotation_std: std::f64::consts::PI / 6.0,
            wander_accel_frac: 0.3,
            wander_turn_std: 0.3,
        }
    }
}

/// Obstacle constants (spec A8).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ObstacleConfig {
    /// Radius r_o of every obstacle (0.3).
    pub radius: f64,
    /// Obstacle centres are drawn uniformly in [−spawn_half, spawn_half]² (1.4).
    pub spawn_half: f64,
    /// Minimum distance between obstacle centres (1.0).
    pub min_separation: f64,
    /// Whether obstacles drift (A8 option): constant velocity, reflecting off the walls.
    pub moving: bool,
    /// Drift speed of moving obstacles (0.1).
    pub speed: f64,
}

impl Default for ObstacleConfig {
    fn default() -> Self {
        Self {
            radius: 0.3,
            spawn_half: 1.4,
            min_separation: 1.0,
            moving: false,
            speed: 0.1,
        }
    }
}

/// The roundup test (spec A3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RoundupConfig {
    /// r_round: UAVs within this distance of a target take part (d_u + d_t = 0.5).
    pub radius: f64,
    /// Minimum number of UAVs that must surround the target (3).
    pub min_uavs: usize,
}

impl Default for RoundupConfig {
    fn default() -> Self {
        Self {
            radius: 0.5,
            min_uavs: 3,
        }
    }
}

/// Reward weights and magnitudes (eqs. 36–41, spec A13–A16).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RewardConfig {
    /// α of eq. 36: weight of the roundup reward R_round (0.2).
    pub w_round: f64,
    /// β of eq. 36: weight of the success reward R_succ (0.8).
    pub w_succ: f64,
    /// Penalty per collision of eq. 39 (2.0).
    pub collision_penalty: f64,
    /// Scale of the boundary penalty R_cross of eq. 38 (1.0, the paper; not in the paper
    /// otherwise). The arena has walls (spec A6), so R_cross is not what keeps the UAVs in;
    /// 0 removes it, which the learnability study measures (results/learnability.md).
    pub boundary_scale: f64,
    /// R_round of eq. 41 when near an active target (10).
    pub round_bonus: f64,
    /// R_succ of eq. 40 when all targets are rounded up (20).
    pub success_bonus: f64,
    /// When R_succ is paid: `all` (eq. 40, the paper: once, at the step the last target is
    /// rounded up) or `each` (to every UAV at the step each target is rounded up;
    /// `s2-simple-v1`, see docs/env.md "Reward versions").
    pub success_on: SuccessOn,
    /// Weight of the potential-based enclosure shaping (not in the paper; 0 = off): every
    /// UAV receives `enclose_weight·(shaping_gamma·Φ(s') − Φ(s))`, Φ from
    /// [`crate::reward::enclosure_quality`].
    pub enclose_weight: f64,
    /// The discount γ of that shaping; set it to the learner's γ (0.9) for the
    /// policy-invariance guarantee.
    pub shaping_gamma: f64,
    /// R_round only for a UAV near a target that at least this many UAVs are near (not in the
    /// paper; 0 or 1 = eq. 41 as written: any UAV within r_round of an active target).
    pub round_min_uavs: usize,
    /// R_round only in a closing ring (not in the paper; 0 = off): a UAV near a target is
    /// paid only while the UAVs within this distance of the target leave no bearing gap
    /// wider than `round_ring_gap_deg` around it, i.e. while the target is being flanked,
    /// not trailed (one UAV alone, or several on one side, leave a gap near 360°).
    pub round_ring_radius: f64,
    /// The widest bearing gap (degrees) of that ring for R_round to be paid (240: a pincer
    /// of two UAVs at least 120° apart qualifies).
    pub round_ring_gap_deg: f64,
    /// No R_round near a target closer than this to a wall (not in the paper; 0 = off): a
    /// target pressed against a wall cannot be strictly inside the hull of UAVs that are
    /// inside the arena, so the bonus there pays for a deadlock (results/learnability.md).
    pub round_wall_margin: f64,
    /// Charge per step to a UAV within a target's perception range while that active target
    /// is pinned at a wall, within `round_wall_margin` of it (not in the paper; 0 = off; needs
    /// `round_wall_margin > 0`). The target's own flight from such UAVs is what keeps it
    /// pinned, and backing off lets the walls' push free it (results/learnability.md, the
    /// corner deadlock).
    pub pin_penalty: f64,
    /// Reach of `pin_penalty`: UAVs closer than this to a pinned target pay it (not in the
    /// paper; 0 = the targets' perception range). A reach beyond the perception range charges
    /// the UAVs that hover at its edge too, whose steps back in keep the target pinned.
    pub pin_reach: f64,
    /// How `pin_penalty` varies with a UAV's distance d to the pinned target (not in the
    /// paper): `flat` (the default, `-v4`) charges the whole of it anywhere within the reach;
    /// `linear` charges `pin_penalty·(1 − d/reach)`, so every step away pays at once, where
    /// the flat charge pays nothing until the UAV has crossed the reach and R_dist charges
    /// each of those steps (results/learnability.md, "A graded charge").
    pub pin_profile: PinProfile,
    /// Weight of a potential-based shaping that pays for moving targets off the walls (not
    /// in the paper; 0 = off): every UAV receives `wall_shaping_weight·(shaping_gamma·Φ(s') −
    /// Φ(s))`, Φ(s) = −Σ over active targets of how far past the walls' onset (80 % of the
    /// half width, where the walls start pushing a target back) each coordinate is, 0 there
    /// and 1 at the wall. A target that flees deterministically stays pinned at a wall while
    /// a UAV presses it (results/learnability.md, "Obstacles or the escape strategy?"); this
    /// pays the team at once for letting it off and charges it for pressing it on.
    pub wall_shaping_weight: f64,
}

/// How the charge at a pinned target (`reward.pin_penalty`) varies with distance.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PinProfile {
    /// The whole charge anywhere within `pin_reach` (`-v4`).
    Flat,
    /// `pin_penalty·(1 − d/reach)`: the full charge at the target, none at the reach.
    Linear,
}

/// When the success reward R_succ of eq. 40 is paid.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SuccessOn {
    /// Once, to every UAV, at the step when all targets are rounded up (paper, `-v0`).
    All,
    /// To every UAV, at the step each target is rounded up (×2 if two fall in one step),
    /// so the first capture is not a loss in discounted return (`-v1`).
    Each,
}

impl Default for RewardConfig {
    fn default() -> Self {
        Self {
            w_round: 0.2,
            w_succ: 0.8,
            collision_penalty: 2.0,
            boundary_scale: 1.0,
            round_bonus: 10.0,
            success_bonus: 20.0,
            success_on: SuccessOn::All,
            enclose_weight: 0.0,
            shaping_gamma: 0.9,
            round_min_uavs: 0,
            round_ring_radius: 0.0,
            round_ring_gap_deg: 240.0,
            round_wall_margin: 0.0,
            pin_penalty: 0.0,
            pin_reach: 0.0,
            pin_profile: PinProfile::Flat,
            wall_shaping_weight: 0.0,
        }
    }
}

/// Clearances of the reset's rejection sampling (spec §4.1.2).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SpawnConfig {
    /// UAVs and targets start in [−half, half]² (1.8).
    pub half: f64,
    /// Extra distance beyond the obstacle radius from obstacle centres (0.1).
    pub obstacle_clearance: f64,
    /// Minimum UAV–UAV distance (0.3).
    pub uav_uav: f64,
    /// Minimum UAV–target distance, so nothing is captured at t = 0 (0.6).
    pub uav_target: f64,
    /// Minimum target–target distance (0.5).
    pub target_target: f64,
}

impl Default for SpawnConfig {
    fn default() -> Self {
        Self {
            half: 1.8,
            obstacle_clearance: 0.1,
            uav_uav: 0.3,
            uav_target: 0.6,
            target_target: 0.5,
        }
    }
}

/// A complete roundup scenario. Defaults are `s2-simple-v0`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ScenarioConfig {
    /// Versioned id, e.g. `s2-simple-v0` (free text for TOML scenarios).
    pub id: String,
    /// Number of UAVs N (≥ 3).
    pub uavs: usize,
    /// Number of targets K (≥ 1).
    pub targets: usize,
    /// Number of obstacles M (≥ 0).
    pub obstacles: usize,
    /// Episode length T; reaching it is a truncation, not a terminal state (200).
    pub max_steps: usize,
    /// Physical constants.
    pub world: WorldConfig,
    /// UAV constants.
    pub uav: UavConfig,
    /// Target constants and strategy.
    pub target: TargetConfig,
    /// Obstacle constants.
    pub obstacle: ObstacleConfig,
    /// Roundup test.
    pub roundup: RoundupConfig,
    /// Reward weights.
    pub reward: RewardConfig,
    /// Reset clearances.
    pub spawn: SpawnConfig,
}

impl Default for ScenarioConfig {
    fn default() -> Self {
        Self {
            id: "s2-simple-v0".into(),
            uavs: 6,
            targets: 2,
            obstacles: 2,
            max_steps: 200,
            world: WorldConfig::default(),
            uav: UavConfig::default(),
            target: TargetConfig::default(),
            obstacle: ObstacleConfig::default(),
            roundup: RoundupConfig::default(),
            reward: RewardConfig::default(),
            spawn: SpawnConfig::default(),
        }
    }
}

/// The largest value accepted for a field: far beyond any plausible world (the arena is
/// 4 units wide, speeds ~1/step), near enough that no return overflows to `inf`.
fn upper_bound(field: &str) -> f64 {
    match field {
        "world.dt" => 10.0,
        "world.contact_force" => 1e6,
        f if f.starts_with("reward.") => 1e6,
        _ => 1e4,
    }
}

/// A value as a message shows it: huge or tiny numbers in exponent form.
fn shown(v: f64) -> String {
    if v != 0.0 && (v.abs() >= 1e7 || v.abs() < 1e-4) {
        format!("{v:e}")
    } else {
        v.to_string()
    }
}

fn positive(field: &str, v: f64) -> Result<()> {
    let hi = upper_bound(field);
    if v.is_finite() && v > 0.0 && v <= hi {
        Ok(())
    } else {
        Err(invalid(
            field,
            shown(v),
            &format!("a number > 0 and <= {hi}"),
        ))
    }
}

fn non_negative(field: &str, v: f64) -> Result<()> {
    let hi = upper_bound(field);
    if v.is_finite() && (0.0..=hi).contains(&v) {
        Ok(())
    } else {
        Err(invalid(
            field,
            shown(v),
            &format!("a number >= 0 and <= {hi}"),
        ))
    }
}

/// The longest scenario id accepted.
pub const MAX_ID_LEN: usize = 64;

/// A scenario id names run directories and table rows, so it is one plain path component:
/// letters, digits, `.`, `_` and `-`, starting with a letter or digit (never `..`, `a/b`
/// or empty).
pub fn check_id(id: &str) -> Result<()> {
    let ok = !id.is_empty()
        && id.len() <= MAX_ID_LEN
        && id.starts_with(|c: char| c.is_ascii_alphanumeric())
        && id
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "._-".contains(c));
    if ok {
        Ok(())
    } else {
        Err(invalid(
            "id",
            format!("{id:?}"),
            &format!("1 to {MAX_ID_LEN} letters, digits, '.', '_' or '-', starting with a letter or digit (it names run directories)"),
        ))
    }
}

fn in_range(field: &str, v: f64, lo: f64, hi: f64) -> Result<()> {
    if v.is_finite() && v >= lo && v <= hi {
        Ok(())
    } else {
        Err(invalid(field, v, &format!("a number in [{lo}, {hi}]")))
    }
}

impl ScenarioConfig {
    /// Parses a scenario from TOML text and validates it.
    pub fn from_toml_str(text: &str) -> Result<Self> {
        let cfg: ScenarioConfig =
            toml::from_str(text).map_err(|e| EnvError::Parse(e.to_string()))?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// A copy with `key=value` overrides applied (dotted keys reach nested sections, e.g.
    /// `target.perception_range=0.6`), validated; unknown keys are named in the error.
    pub fn with_overrides(&self, overrides: &[String]) -> Result<Self> {
        if overrides.is_empty() {
            return Ok(self.clone());
        }
        Self::from_toml_str(&apply_toml_overrides(&self.to_toml_string(), overrides)?)
    }

    /// The scenario as TOML text (round-trips through [`Self::from_toml_str`]).
    pub fn to_toml_string(&self) -> String {
        toml::to_string(self).expect("a ScenarioConfig always serialises")
    }

    /// Observation length per UAV: 4 + 5(N−1) + 5K + 4M (spec §4.2).
    pub fn obs_dim(&self) -> usize {
        4 + 5 * (self.uavs - 1) + 5 * self.targets + 4 * self.obstacles
    }

    /// Observation length of an external (learned) target: 4 + 3N + 2M.
    pub fn target_obs_dim(&self) -> usize {
        4 + 3 * self.uavs + 2 * self.obstacles
    }

    /// Global state length: 4N + 5K + 3M + 1 (spec §4.2).
    pub fn state_dim(&self) -> usize {
        4 * self.uavs + 5 * self.targets + 3 * self.obstacles + 1
    }

    /// Checks every value; the error names the field and the allowed range.
    pub fn validate(&self) -> Result<()> {
        check_id(&self.id)?;
        if self.uavs < 3 {
            return Err(invalid(
                "uavs",
                self.uavs,
                "an integer >= 3 (a roundup needs 3 UAVs)",
            ));
        }
        if self.uavs > 4096 {
            return Err(invalid("uavs", self.uavs, "an integer <= 4096"));
        }
        if self.targets < 1 || self.targets > 4096 {
            return Err(invalid("targets", self.targets, "an integer in [1, 4096]"));
        }
        if self.obstacles > 4096 {
            return Err(invalid(
                "obstacles",
                self.obstacles,
                "an integer in [0, 4096]",
            ));
        }
        if self.max_steps < 1 || self.max_steps > 1_000_000 {
            return Err(invalid(
                "max_steps",
                self.max_steps,
                "an integer in [1, 1000000]",
            ));
        }
        let w = &self.world;
        positive("world.half_width", w.half_width)?;
        positive("world.dt", w.dt)?;
        in_range("world.damping", w.damping, 0.0, 1.0)?;
        non_negative("world.contact_force", w.contact_force)?;
        positive("world.contact_margin", w.contact_margin)?;
        let u = &self.uav;
        positive("uav.radius", u.radius)?;
        positive("uav.accel", u.accel)?;
        positive("uav.max_speed", u.max_speed)?;
        non_negative("uav.noise_std", u.noise_std)?;
        positive("uav.detection_range", u.detection_range)?;
        positive("uav.comm_range", u.comm_range)?;
        if u.backoff_call_steps > 0 {
            positive("uav.backoff_call_reach", u.backoff_call_reach)?;
            if u.backoff_call_reach > u.comm_range / 2.0 {
                return Err(invalid(
                    "uav.backoff_call_reach",
                    u.backoff_call_reach,
                    &format!(
                        "a number in (0, uav.comm_range / 2 = {}] (every UAV a call moves must hear it)",
                        u.comm_range / 2.0
                    ),
                ));
            }
        }
        let t = &self.target;
        positive("target.radius", t.radius)?;
        // The arena must hold a body: the walls clamp positions to ±(half_width − radius).
        for (f, r) in [("uav.radius", u.radius), ("target.radius", t.radius)] {
            if r >= w.half_width {
                return Err(invalid(
                    f,
                    r,
                    &format!("a number in (0, world.half_width = {})", w.half_width),
                ));
            }
        }
        positive("target.safe_distance", t.safe_distance)?;
        positive("target.accel", t.accel)?;
        positive("target.max_speed", t.max_speed)?;
        positive("target.perception_range", t.perception_range)?;
        in_range("target.random_prob", t.random_prob, 0.0, 1.0)?;
        non_negative("target.rotation_std", t.rotation_std)?;
        in_range("target.wander_accel_frac", t.wander_accel_frac, 0.0, 1.0)?;
        non_negative("target.wander_turn_std", t.wander_turn_std)?;
        let o = &self.obstacle;
        positive("obstacle.radius", o.radius)?;
        non_negative("obstacle.spawn_half", o.spawn_half)?;
        non_negative("obstacle.min_separation", o.min_separation)?;
        non_negative("obstacle.speed", o.speed)?;
        if o.spawn_half + o.radius > w.half_width {
            return Err(invalid(
                "obstacle.spawn_half",
                o.spawn_half,
                &format!(
                    "<= world.half_width - obstacle.radius = {}",
                    w.half_width - o.radius
                ),
            ));
        }
        positive("roundup.radius", self.roundup.radius)?;
        if self.roundup.min_uavs < 3 || self.roundup.min_uavs > self.uavs {
            return Err(invalid(
                "roundup.min_uavs",
                self.roundup.min_uavs,
                &format!(
                    "an integer in [3, uavs = {}] (a hull needs 3 points)",
                    self.uavs
                ),
            ));
        }
        let r = &self.reward;
        for (f, v) in [
            ("reward.w_round", r.w_round),
            ("reward.w_succ", r.w_succ),
            ("reward.collision_penalty", r.collision_penalty),
            ("reward.boundary_scale", r.boundary_scale),
            ("reward.round_bonus", r.round_bonus),
            ("reward.success_bonus", r.success_bonus),
            ("reward.enclose_weight", r.enclose_weight),
            ("reward.round_ring_radius", r.round_ring_radius),
            ("reward.round_wall_margin", r.round_wall_margin),
            ("reward.pin_penalty", r.pin_penalty),
            ("reward.pin_reach", r.pin_reach),
            ("reward.wall_shaping_weight", r.wall_shaping_weight),
        ] {
            non_negative(f, v)?;
        }
        if r.pin_penalty > 0.0 && r.round_wall_margin <= 0.0 {
            return Err(invalid(
                "reward.pin_penalty",
                r.pin_penalty,
                "0 while reward.round_wall_margin is 0 (the margin says which targets are pinned)",
            ));
        }
        in_range(
            "reward.round_ring_gap_deg",
            r.round_ring_gap_deg,
            0.0,
            360.0,
        )?;
        in_range("reward.shaping_gamma", r.shaping_gamma, 0.0, 1.0)?;
        if r.round_min_uavs > self.uavs {
            return Err(invalid(
                "reward.round_min_uavs",
                r.round_min_uavs,
                &format!("an integer in [0, uavs = {}]", self.uavs),
            ));
        }
        let s = &self.spawn;
        positive("spawn.half", s.half)?;
        if s.half > w.half_width {
            return Err(invalid(
                "spawn.half",
                s.half,
                &format!("<= world.half_width = {}", w.half_width),
            ));
        }
        for (f, v) in [
            ("spawn.obstacle_clearance", s.obstacle_clearance),
            ("spawn.uav_uav", s.uav_uav),
            ("spawn.uav_target", s.uav_target),
            ("spawn.target_target", s.target_target),
        ] {
            non_negative(f, v)?;
        }
        // A cheap area argument catches configurations that rejection sampling can never place.
        let disc = |d: f64| std::f64::consts::PI * (d / 2.0).powi(2);
        let obstacle_area = self.obstacles as f64 * disc(o.min_separation);
        let avail = (2.0 * o.spawn_half + o.min_separation).powi(2);
        if self.obstacles > 1 && obstacle_area > 0.9 * avail {
            return Err(invalid(
                "obstacles",
                self.obstacles,
                &format!(
                    "few enough to place {} apart in [-{}, {}]²",
                    o.min_separation, o.spawn_half, o.spawn_half
                ),
            ));
        }
        let mover_area =
            self.uavs as f64 * disc(s.uav_uav) + self.targets as f64 * disc(s.target_target);
        if mover_area > 0.9 * (2.0 * s.half).powi(2) {
            return Err(invalid(
                "uavs",
                self.uavs,
                &format!(
                    "few enough to place {} apart in [-{}, {}]²",
                    s.uav_uav, s.half, s.half
                ),
            ));
        }
        Ok(())
    }
}

/// Applies `--set key=value` overrides to a TOML document (dotted keys reach nested
/// sections, e.g. `target.perception_range=0.6`) and returns the new text. Only existing
/// keys can be set; values parse as TOML, falling back to a plain string.
pub fn apply_toml_overrides(text: &str, overrides: &[String]) -> Result<String> {
    let mut doc: toml::Table = toml::from_str(text).map_err(|e| EnvError::Parse(e.to_string()))?;
    for o in overrides {
        let (key, raw) = o
            .split_once('=')
            .ok_or_else(|| invalid("--set", o, "KEY=VALUE"))?;
        let value = match toml::from_str::<toml::Table>(&format!("v = {raw}")) {
            Ok(t) => t["v"].clone(),
            Err(_) => toml::Value::String(raw.to_string()),
        };
        let parts: Vec<&str> = key.split('.').collect();
        let mut table = &mut doc;
        for p in &parts[..parts.len() - 1] {
            table = table
                .get_mut(*p)
                .and_then(|v| v.as_table_mut())
                .ok_or_else(|| {
                    invalid(
                        key,
                        raw,
                        &format!("a key of an existing section (`{p}` is not a section)"),
                    )
                })?;
        }
        let last = parts[parts.len() - 1];
        match table.get(last) {
            None => {
                return Err(invalid(
                    key,
                    raw,
                    &format!("an existing key (unknown key `{last}`)"),
                ))
            }
            // A whole section replaced by `key={...}` would reset every key it leaves out.
            Some(toml::Value::Table(section)) => {
                let example = section.keys().next().map_or("KEY", |k| k.as_str());
                return Err(invalid(
                    key,
                    raw,
                    &format!(
                        "one key of the section, not the section itself (e.g. {key}.{example}=...)"
                    ),
                ));
            }
            Some(_) => {}
        }
        table.insert(last.to_string(), value);
    }
    toml::to_string(&doc).map_err(|e| EnvError::Parse(e.to_string()))
}
