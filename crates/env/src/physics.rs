//! The physics core shared by the roundup world and the MPE `simple_tag` reproduction.
//!
//! * Soft contacts (MPE `get_collision_force`): `pen = k·log(1 + exp(−(d − d_min)/k))`,
//!   `f = c·Δp/d·pen` on both bodies of a colliding pair.
//! * Pair search by sweep-and-prune on x: a persistent, insertion-sorted order of the bodies
//!   (nearly sorted from step to step, so the sort is linear), then a scan of each body's
//!   x-window. Cost grows with the number of *close* pairs, not with all pairs.
//! * Two integrators: the roundup one of eq. 35 (velocity first, spec A6) and MPE's
//!   (position first, as `mpe2` 1.1.1 `integrate_state`).

/// Beyond `d_min + CONTACT_CUTOFF_MARGINS·k` the soft contact force is below 1e-17 of its
/// scale and is skipped (exp(−40) ≈ 4e-18).
pub const CONTACT_CUTOFF_MARGINS: f64 = 40.0;

/// Up to this many bodies, contacts are found by scanning all pairs.
pub const CONTACT_SCAN_MAX: usize = 32;

/// Structure-of-arrays rigid discs.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Bodies {
    /// Centre positions.
    pub pos: Vec<[f64; 2]>,
    /// Velocities.
    pub vel: Vec<[f64; 2]>,
    /// Radii (MPE `size`).
    pub radius: Vec<f64>,
    /// Whether the body integrates (obstacles do not, unless drifting).
    pub movable: Vec<bool>,
    /// Whether the body takes part in contacts (a rounded-up target does not).
    pub collide: Vec<bool>,
    /// Force accumulator for the current step.
    pub force: Vec<[f64; 2]>,
}

impl Bodies {
    /// Appends one body and returns its index.
    pub fn push(&mut self, pos: [f64; 2], radius: f64, movable: bool) -> usize {
        self.pos.push(pos);
        self.vel.push([0.0, 0.0]);
        self.radius.push(radius);
        self.movable.push(movable);
        self.collide.push(true);
        self.force.push([0.0, 0.0]);
        self.pos.len() - 1
    }

    /// Number of bodies.
    pub fn len(&self) -> usize {
        self.pos.len()
    }

    /// Whether there are no bodies.
    pub fn is_empty(&self) -> bool {
        self.pos.is_empty()
    }
}

/// Sweep-and-prune pair finder with a persistent order (see the module doc).
#[derive(Debug, Clone, Default)]
pub struct SweepAndPrune {
    order: Vec<u32>,
}

impl SweepAndPrune {
    /// Calls `f(i, j, dx, dy, d²)` with `dx, dy = p_i − p_j` for every pair of bodies among
    /// `pos` whose distance is at most `cutoff` and for which `include(i)` and `include(j)`
    /// hold. The order of calls is deterministic for a given history of positions.
    pub fn for_each_pair(
        &mut self,
        pos: &[[f64; 2]],
        cutoff: f64,
        include: impl Fn(usize) -> bool,
        mut f: impl FnMut(usize, usize, f64, f64, f64),
    ) {
        let n = pos.len();
        if self.order.len() != n {
            self.order = (0..n as u32).collect();
        }
        // Insertion sort by x: linear when the previous order is nearly right.
        for a in 1..n {
            let key = self.order[a];
            let kx = pos[key as usize][0];
            let mut b = a;
            while b > 0 && pos[self.order[b - 1] as usize][0] > kx {
                self.order[b] = self.order[b - 1];
                b -= 1;
            }
            self.order[b] = key;
        }
        let c2 = cutoff * cutoff;
        for a in 0..n {
            let i = self.order[a] as usize;
            if !include(i) {
                continue;
            }
            let [xi, yi] = pos[i];
            for &jj in &self.order[a + 1..] {
                let j = jj as usize;
                let dx = xi - pos[j][0];
                if -dx > cutoff {
                    break;
                }
                if !include(j) {
                    continue;
                }
                let dy = yi - pos[j][1];
                let d2 = dx * dx + dy * dy;
                if d2 <= c2 {
                    // Report pairs with the lower index first, whatever the sweep order.
                    if i < j {
                        f(i, j, dx, dy, d2);
                    } else {
                        f(j, i, -dx, -dy, d2);
                    }
                }
            }
        }
    }
}

/// MPE soft contact force on body `a` for `delta = p_a − p_b` at distance `dist`.
/// Body `b` receives the negation. At `dist == 0` the direction is undefined (MPE divides
/// by zero and returns NaN); here it is taken as +x so that coincident bodies separate.
#[inline]
pub fn contact_force(
    delta: [f64; 2],
    dist: f64,
    dist_min: f64,
    margin: f64,
    strength: f64,
) -> [f64; 2] {
    let z = -(dist - dist_min) / margin;
    // log(1 + e^z) computed stably (numpy logaddexp(0, z)).
    let softplus = if z > 0.0 {
        z + (-z).exp().ln_1p()
    } else {
        z.exp().ln_1p()
    };
    let pen = softplus * margin;
    if dist > 0.0 {
        let s = strength * pen / dist;
        [delta[0] * s, delta[1] * s]
    } else {
        [strength * pen, 0.0]
    }
}

/// Adds the soft contact forces of all colliding pairs (both bodies `collide`) to
/// `bodies.force`. Immovable bodies receive no force.
pub fn add_contact_forces(
    bodies: &mut Bodies,
    sweep: &mut SweepAndPrune,
    margin: f64,
    strength: f64,
) {
    let max_r = bodies.radius.iter().cloned().fold(0.0, f64::max);
    let reach = CONTACT_CUTOFF_MARGINS * margin;
    let cutoff = 2.0 * max_r + reach;
    let Bodies {
        pos,
        radius,
        movable,
        collide,
        force,
        ..
    } = bodies;
    let mut apply = |i: usize, j: usize, dx: f64, dy: f64, d2: f64| {
        let dist_min = radius[i] + radius[j];
        if d2 > (dist_min + reach) * (dist_min + reach) {
            return;
        }
        let dist = d2.sqrt();
        let f = contact_force([dx, dy], dist, dist_min, margin, strength);
        if movable[i] {
            force[i][0] += f[0];
            force[i][1] += f[1];
        }
        if movable[j] {
            force[j][0] -= f[0];
            force[j][1] -= f[1];
        }
    };
    let n = pos.len();
    if n <= CONTACT_SCAN_MAX {
        // Small worlds: scan all pairs in index order (as mpe2 does); faster than sorting.
        for i in 0..n {
            if !collide[i] {
                continue;
            }
            for j in i + 1..n {
                if !collide[j] || !(movable[i] || movable[j]) {
                    continue;
                }
                let dx = pos[i][0] - pos[j][0];
                let dy = pos[i][1] - pos[j][1];
                apply(i, j, dx, dy, dx * dx + dy * dy);
            }
        }
    } else {
        sweep.for_each_pair(pos, cutoff, |i| collide[i], apply);
    }
}

/// Scales `v` down to `max_speed` if it is faster (MPE's speed clamp).
#[inline]
pub fn clamp_speed(v: &mut [f64; 2], max_speed: f64) {
    let speed = (v[0] * v[0] + v[1] * v[1]).sqrt();
    if speed > max_speed {
        v[0] = v[0] / speed * max_speed;
        v[1] = v[1] / speed * max_speed;
    }
}

/// MPE order (`mpe2` `integrate_state`): p += v·dt; v *= 1 − damping; v += F/m·dt; clamp.
/// Mass is 1 for every body.
#[inline]
pub fn integrate_mpe(
    p: &mut [f64; 2],
    v: &mut [f64; 2],
    f: [f64; 2],
    dt: f64,
    damping: f64,
    max_speed: f64,
) {
    p[0] += v[0] * dt;
    p[1] += v[1] * dt;
    v[0] *= 1.0 - damping;
    v[1] *= 1.0 - damping;
    v[0] += f[0] * dt;
    v[1] += f[1] * dt;
    clamp_speed(v, max_speed);
}

/// Roundup order (eq. 35, spec A6): v ← (1 − damping)·v + (F/m)·dt; clamp; p += v·dt; then
/// clip p to [−L, L] and zero the outward velocity component at a wall.
#[inline]
pub fn integrate_walled(
    p: &mut [f64; 2],
    v: &mut [f64; 2],
    f: [f64; 2],
    dt: f64,
    damping: f64,
    max_speed: f64,
    half_width: f64,
) {
    v[0] = (1.0 - damping) * v[0] + f[0] * dt;
    v[1] = (1.0 - damping) * v[1] + f[1] * dt;
    clamp_speed(v, max_speed);
    for a in 0..2 {
        p[a] += v[a] * dt;
        if p[a] > half_width {
            p[a] = half_width;
            v[a] = v[a].min(0.0);
        } else if p[a] < -half_width {
            p[a] = -half_width;
            v[a] = v[a].max(0.0);
        }
    }
}

/// Number of discrete move actions: no-op, −x, +x, −y, +y (spec A7).
pub const N_ACTIONS: usize = 5;

/// The sixth action of scenarios with `uav.backoff_call_steps > 0`: call a joint back-off
/// from a pinned target within reach (see `RoundupEnv::n_actions`, module `backoff`). The
/// caller does not move on the step it calls, unless the call starts a back-off.
pub const CALL_BACKOFF: u8 = N_ACTIONS as u8;

/// The unit direction of a discrete action: no-op, −x, +x, −y, +y (MPE order).
#[inline]
pub fn action_direction(action: u8) -> [f64; 2] {
    match action {
        1 => [-1.0, 0.0],
        2 => [1.0, 0.0],
        3 => [0.0, -1.0],
        4 => [0.0, 1.0],
        _ => [0.0, 0.0],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn contact_force_at_zero_distance_is_finite() {
        let f = contact_force([0.0, 0.0], 0.0, 0.3, 1e-3, 100.0);
        assert!(f[0].is_finite() && f[1].is_finite());
        assert!(f[0] > 0.0, "coincident bodies must be pushed apart");
    }

    #[test]
    fn contact_force_matches_mpe_formula() {
        // d = 0.2 < d_min = 0.25: pen ≈ 0.05 (softplus of 50 ≈ 50).
        let f = contact_force([0.2, 0.0], 0.2, 0.25, 1e-3, 100.0);
        let expected = 100.0 * (1.0f64 + (50.0f64).exp()).ln() * 1e-3;
        assert!((f[0] - expected).abs() < 1e-12, "{} vs {}", f[0], expected);
        assert_eq!(f[1], 0.0);
        // Far apart: essentially zero.
        let g = contact_force([1.0, 0.0], 1.0, 0.25, 1e-3, 100.0);
        assert!(g[0].abs() < 1e-300);
    }

    #[test]
    fn sweep_finds_the_same_pairs_as_brute_force() {
        let mut state = 12345u64;
        let mut next = || {
            state = crate::rng::mix_seed(state, 1);
            (state >> 11) as f64 / (1u64 << 53) as f64 * 4.0 - 2.0
        };
        let pos: Vec<[f64; 2]> = (0..200).map(|_| [next(), next()]).collect();
        let mut sweep = SweepAndPrune::default();
        for cutoff in [0.05, 0.3, 1.5] {
            let mut got = vec![];
            sweep.for_each_pair(&pos, cutoff, |_| true, |i, j, _, _, _| got.push((i, j)));
            got.sort();
            let mut want = vec![];
            for i in 0..pos.len() {
                for j in i + 1..pos.len() {
                    let d2 = (pos[i][0] - pos[j][0]).powi(2) + (pos[i][1] - pos[j][1]).powi(2);
                    if d2 <= cutoff * cutoff {
                        want.push((i, j));
                    }
                }
            }
            assert_eq!(got, want, "cutoff {cutoff}");
        }
    }

    #[test]
    fn walled_integration_stops_at_the_wall() {
        let mut p = [1.95, 0.0];
        let mut v = [1.0, 0.0];
        integrate_walled(&mut p, &mut v, [3.0, 0.0], 0.1, 0.25, 1.0, 2.0);
        assert_eq!(p[0], 2.0);
        assert_eq!(v[0], 0.0);
    }
}
