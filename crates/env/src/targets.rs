//! Target escape strategies (spec §4.1.4, A35).
//!
//! * `simple`: `d = Σ_visible UAVs (p_j − p_u)/‖p_j − p_u‖² + 3·wall term + 0.5·obstacle term`,
//!   force `accel·d/‖d‖`; with no UAV in sight, a slow random walk.
//! * `randomized`: as simple, but with probability `random_prob` a uniformly random
//!   direction, otherwise the flee direction rotated by N(0, rotation_std²).

use rand::RngExt;
use rand_chacha::ChaCha8Rng;

use crate::config::{RandomScope, ScenarioConfig, TargetStrategy};
use crate::rng::normal;

/// Where the walls start pushing a target back (spec §4.1.4: |p| > 1.6 of the 2.0 arena).
pub(crate) const WALL_ONSET_FRAC: f64 = 0.8;

/// The escape force of a target at `pos`, given (at least) the UAVs within its perception
/// range, in index order, and the obstacle positions.
/// `heading` is the target's random-walk heading, updated in place.
#[allow(clippy::too_many_arguments)]
pub fn escape_force(
    cfg: &ScenarioConfig,
    pos: [f64; 2],
    uavs: impl Iterator<Item = [f64; 2]>,
    obstacles: &[[f64; 2]],
    heading: &mut f64,
    rng: &mut ChaCha8Rng,
) -> [f64; 2] {
    let t = &cfg.target;
    let r2 = t.perception_range * t.perception_range;
    let mut flee = [0.0f64; 2];
    let mut seen = false;
    for u in uavs {
        let dx = pos[0] - u[0];
        let dy = pos[1] - u[1];
        let d2 = dx * dx + dy * dy;
        if d2 < r2 && d2 > 0.0 {
            flee[0] += dx / d2;
            flee[1] += dy / d2;
            seen = true;
        }
    }
    let mut d = flee;
    // Walls: push back once past 80 % of the half width, growing linearly to the wall.
    let l = cfg.world.half_width;
    let onset = WALL_ONSET_FRAC * l;
    for a in 0..2 {
        let excess = (pos[a].abs() - onset).max(0.0) / (l - onset);
        d[a] += -3.0 * pos[a].signum() * excess;
    }
    let reach = cfg.obstacle.radius + 0.4;
    for o in obstacles {
        let dx = pos[0] - o[0];
        let dy = pos[1] - o[1];
        let d2 = dx * dx + dy * dy;
        if d2 < reach * reach && d2 > 0.0 {
            d[0] += 0.5 * dx / d2;
            d[1] += 0.5 * dy / d2;
        }
    }
    let randomized = cfg.target.strategy == TargetStrategy::Randomized;
    if randomized
        && (seen || t.random_scope == RandomScope::Step)
        && rng.random::<f64>() < t.random_prob
    {
        // Randomized: with probability `random_prob` the step is a full-force move in a
        // uniformly random direction (scope `step`: whether or not a UAV is in sight).
        let a = rng.random::<f64>() * std::f64::consts::TAU;
        *heading = a;
        return [t.accel * a.cos(), t.accel * a.sin()];
    }
    if !seen {
        // Slow random walk, still repelled by walls and obstacles.
        *heading += cfg.target.wander_turn_std * normal(rng);
        let w = cfg.target.wander_accel_frac * t.accel;
        let mut f = [w * heading.cos(), w * heading.sin()];
        let extra = [d[0], d[1]];
        let n = (extra[0] * extra[0] + extra[1] * extra[1]).sqrt();
        if n > 1e-12 {
            // Turn the walk away from the wall/obstacle it is heading into.
            f[0] += t.accel * extra[0] / n.max(1.0);
            f[1] += t.accel * extra[1] / n.max(1.0);
            *heading = f[1].atan2(f[0]);
        }
        return f;
    }
    let n = (d[0] * d[0] + d[1] * d[1]).sqrt();
    if n < 1e-12 {
        return [0.0, 0.0];
    }
    let mut dir = [d[0] / n, d[1] / n];
    if randomized {
        let a = t.rotation_std * normal(rng);
        let (s, c) = a.sin_cos();
        dir = [c * dir[0] - s * dir[1], s * dir[0] + c * dir[1]];
    }
    *heading = dir[1].atan2(dir[0]);
    [t.accel * dir[0], t.accel * dir[1]]
}
