//! The extrinsic reward of eqs. 36–41 (spec §4.1.3 step 6, A13–A16).
//!
//! `R_ex_i = R_dist + R_coll + R_cross + w_round·R_round + w_succ·R_succ`. Each component is
//! also returned unweighted, so that learners can re-weight rewards later (Table 4).

/// Number of reward components in [`Components`].
pub const N_COMPONENTS: usize = 5;

/// Names of the components, in storage order (stable: used in logs and CSV headers).
pub const COMPONENT_NAMES: [&str; N_COMPONENTS] = ["dist", "coll", "cross", "round", "succ"];

/// The unweighted reward components of one UAV at one step.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Components {
    /// Eq. 37: −(distance to the nearest active target); 0 if none is active.
    pub dist: f64,
    /// Eq. 39: −penalty per UAV–UAV and UAV–obstacle overlap.
    pub coll: f64,
    /// Eq. 38 (a penalty, spec A12): −Σ_axis b(|p_axis|).
    pub cross: f64,
    /// Eq. 41: bonus when within r_round of an active target (unweighted).
    pub round: f64,
    /// Eq. 40: bonus when all targets are rounded up (unweighted, the same for every UAV).
    pub succ: f64,
}

impl Components {
    /// Eq. 36 with weights `w_round` (α) and `w_succ` (β).
    pub fn total(&self, w_round: f64, w_succ: f64) -> f64 {
        self.dist + self.coll + self.cross + w_round * self.round + w_succ * self.succ
    }

    /// The components as an array in [`COMPONENT_NAMES`] order.
    pub fn to_array(&self) -> [f64; N_COMPONENTS] {
        [self.dist, self.coll, self.cross, self.round, self.succ]
    }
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
    fn total_applies_only_the_two_weights() {
        let c = Components {
            dist: -1.0,
            coll: -2.0,
            cross: -0.5,
            round: 10.0,
            succ: 20.0,
        };
        assert!((c.total(0.2, 0.8) - (-3.5 + 2.0 + 16.0)).abs() < 1e-12);
    }
}
