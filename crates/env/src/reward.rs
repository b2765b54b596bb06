//! The extrinsic reward of eqs. 36–41 (spec §4.1.3 step 6, A13–A16).
//!
//! `R_ex_i = R_dist + R_coll + R_cross + w_round·R_round + w_succ·R_succ` (+ the two terms
//! that are not in the paper, `shape` and `pin`, 0 unless configured). Each component is
//! also returned unweighted, so that learners can re-weight rewards later (Table 4).

/// Number of reward components in [`Components`].
pub const N_COMPONENTS: usize = 7;

/// Names of the components, in storage order (stable: used in logs and CSV headers).
pub const COMPONENT_NAMES: [&str; N_COMPONENTS] =
    ["dist", "coll", "cross", "round", "succ", "shape", "pin"];

/// The unweighted reward components of one UAV at one step.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Components {
    /// Eq. 37: −(distance to the nearest active target); 0 if none is active.
    pub dist: f64,
    /// Eq. 39: −penalty per UAV–UAV and UAV–obstacle overlap.
    pub coll: f64,
    /// Eq. 38 (a penalty, spec A12): −Σ_axis b(|p_axis|), times `reward.boundary_scale` (1).
    pub cross: f64,
    /// Eq. 41: bonus when within r_round of an active target (unweighted).
    pub round: f64,
    /// Eq. 40: bonus when all targets are rounded up (unweighted, the same for every UAV);
    /// with `success_on = each`, the bonus times the targets rounded up at this step.
    pub succ: f64,
    /// Potential-based shaping: the enclosure term `w_enc·(γ·Φ(s') − Φ(s))` (see
    /// `enclosure_potential`) plus the wall term of `reward.wall_shaping_weight` (not in
    /// the paper; 0 unless either weight is > 0). Already weighted.
    pub shape: f64,
    /// −`reward.pin_penalty` for each active target pinned at a wall (within
    /// `reward.round_wall_margin` of it) whose perception range this UAV is in: the UAVs
    /// that keep a pinned target there (not in the paper; 0 unless configured).
    pub pin: f64,
}

impl Components {
    /// Eq. 36 with weights `w_round` (α) and `w_succ` (β).
    pub fn total(&self, w_round: f64, w_succ: f64) -> f64 {
        let w = self.weighted(w_round, w_succ);
        // Summed left to right, as the terms of eq. 36 are written.
        w[1..].iter().fold(w[0], |sum, x| sum + x)
    }

    /// The components as they enter eq. 36 (R_round and R_succ weighted), in
    /// [`COMPONENT_NAMES`] order.
    pub fn weighted(&self, w_round: f64, w_succ: f64) -> [f64; N_COMPONENTS] {
        let mut a = self.to_array();
        a[3] *= w_round;
        a[4] *= w_succ;
        a
    }

    /// The components as an array in [`COMPONENT_NAMES`] order.
    pub fn to_array(&self) -> [f64; N_COMPONENTS] {
        [
            self.dist, self.coll, self.cross, self.round, self.succ, self.shape, self.pin,
        ]
    }
}

/// The enclosure quality of one active target in [0, 1] from the positions of its
/// `m` nearest UAVs (`m` = `roundup.min_uavs`): the mean of their *spread* (1 when
/// the largest bearing gap is that of an even ring, 2π/m; 0 when it is 2π) and their
/// *closeness* (per UAV 1 within `radius` of the target, falling linearly to 0 at
/// `4·radius`). The potential Φ(s) = −Σ_active (1 − quality) is 0 when every target is
/// rounded up, so shaping by `γΦ(s') − Φ(s)` leaves the optimal policies unchanged
/// (Ng, Harada & Russell 1999) and pays the last step of a capture instead of punishing it.
pub fn enclosure_quality(
    target: [f64; 2],
    uavs: &[[f64; 2]],
    m: usize,
    radius: f64,
    dists: &mut Vec<(f64, usize)>,
    angles: &mut Vec<f64>,
) -> f64 {
    dists.clear();
    dists.extend(uavs.iter().enumerate().map(|(i, p)| {
        (
            ((p[0] - target[0]).powi(2) + (p[1] - target[1]).powi(2)).sqrt(),
            i,
        )
    }));
    let m = m.min(dists.len()).max(1);
    dists.select_nth_unstable_by(m - 1, |a, b| a.0.total_cmp(&b.0));
    let nearest = &dists[..m];
    let closeness = nearest
        .iter()
        .map(|(d, _)| ((4.0 * radius - d) / (3.0 * radius)).clamp(0.0, 1.0))
        .sum::<f64>()
        / m as f64;
    let gap =
        crate::roundup::largest_bearing_gap(target, nearest.iter().map(|(_, i)| uavs[*i]), angles);
    let tau = std::f64::consts::TAU;
    let even = tau / m as f64;
    let spread = ((tau - gap) / (tau - even)).clamp(0.0, 1.0);
    0.5 * (spread + closeness)
}

/// Eq. 38, the boundary-crossing magnitude for one coordinate's absolute value `x`
/// (thresholds of MPE's `bound()` scaled ×2 to the [−2, 2] arena).
pub fn boundary(x: f64) -> f64 {
    if x < 1.8 {
        0.0
    } else if x < 2.0 {
        10.0 * (x - 1.8)
    } else {
        (2.0 * x - 1.8).exp().min(10.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eq38_at_the_documented_points() {
        assert_eq!(boundary(1.79), 0.0);
        assert!((boundary(1.9) - 1.0).abs() < 1e-12);
        // x = 2: min(e^{2.2}, 10) = e^{2.2} ≈ 9.025.
        assert!((boundary(2.0) - 2.2f64.exp()).abs() < 1e-12);
        assert_eq!(boundary(5.0), 10.0);
    }

    #[test]
    fn enclosure_quality_is_one_for_a_tight_even_ring_and_low_for_one_side() {
        let (mut d, mut a) = (vec![], vec![]);
        let ring: Vec<[f64; 2]> = (0..3)
            .map(|k| {
                let t = k as f64 * std::f64::consts::TAU / 3.0;
                [0.3 * t.cos(), 0.3 * t.sin()]
            })
            .collect();
        let q = enclosure_quality([0.0, 0.0], &ring, 3, 0.5, &mut d, &mut a);
        assert!((q - 1.0).abs() < 1e-9, "{q}");
        // Same distance, all on one side: closeness 1, spread small.
        let side = [[0.3, 0.0], [0.29, 0.05], [0.29, -0.05]];
        let q_side = enclosure_quality([0.0, 0.0], &side, 3, 0.5, &mut d, &mut a);
        assert!(q_side < 0.6, "{q_side}");
        // An even ring far away: spread 1, closeness 0.
        let far: Vec<[f64; 2]> = ring.iter().map(|p| [p[0] * 10.0, p[1] * 10.0]).collect();
        let q_far = enclosure_quality([0.0, 0.0], &far, 3, 0.5, &mut d, &mut a);
        assert!((q_far - 0.5).abs() < 1e-9, "{q_far}");
        // Extra UAVs further away do not change it (only the m nearest count).
        let mut more = ring.clone();
        more.push([3.0, 3.0]);
        let q_more = enclosure_quality([0.0, 0.0], &more, 3, 0.5, &mut d, &mut a);
        assert_eq!(q, q_more);
    }

    #[test]
    fn total_applies_only_the_two_weights() {
        let c = Components {
            dist: -1.0,
            coll: -2.0,
            cross: -0.5,
            round: 10.0,
            succ: 20.0,
            shape: 0.25,
            pin: -1.0,
        };
        assert!((c.total(0.2, 0.8) - (-3.5 + 2.0 + 16.0 + 0.25 - 1.0)).abs() < 1e-12);
    }
}
