//! The roundup test (spec A3): a target is rounded up when at least `min_uavs` UAVs are
//! within `r_round` of it and it lies strictly inside their convex hull.
//!
//! "Strictly inside the hull" is tested with bearings: the target is inside the convex hull
//! of points around it iff the largest angular gap between consecutive bearings is < π.
//! A target on an edge of the hull (gap exactly π) is not inside, nor is one collinear
//! with all the UAVs.

use std::f64::consts::{PI, TAU};

/// Gaps within this of π count as "on the edge" (not inside), so that floating-point
/// noise cannot turn a degenerate configuration into a capture.
pub const EDGE_TOLERANCE: f64 = 1e-9;

/// The largest angular gap (radians, in [0, 2π]) between the bearings of `points` seen
/// from `centre`. With fewer than two points the gap is 2π. Points that coincide with
/// the centre are ignored (they have no bearing).
pub fn largest_bearing_gap(
    centre: [f64; 2],
    points: impl IntoIterator<Item = [f64; 2]>,
    scratch: &mut Vec<f64>,
) -> f64 {
    scratch.clear();
    for p in points {
        let dx = p[0] - centre[0];
        let dy = p[1] - centre[1];
        if dx != 0.0 || dy != 0.0 {
            scratch.push(dy.atan2(dx));
        }
    }
    if scratch.len() < 2 {
        return TAU;
    }
    scratch.sort_by(|a, b| a.total_cmp(b));
    let mut gap = scratch[0] + TAU - scratch[scratch.len() - 1];
    for w in scratch.windows(2) {
        gap = gap.max(w[1] - w[0]);
    }
    gap
}

/// Whether `target` is rounded up by the UAVs at `uavs`: at least `min_uavs` of them
/// within `radius`, and the target strictly inside the hull of those.
pub fn is_rounded_up(
    target: [f64; 2],
    uavs: &[[f64; 2]],
    radius: f64,
    min_uavs: usize,
    scratch: &mut Vec<f64>,
) -> bool {
    let r2 = radius * radius;
    let close = uavs.iter().copied().filter(|p| {
        let dx = p[0] - target[0];
        let dy = p[1] - target[1];
        dx * dx + dy * dy <= r2
    });
    let n_close = close.clone().count();
    n_close >= min_uavs && largest_bearing_gap(target, close, scratch) < PI - EDGE_TOLERANCE
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check(target: [f64; 2], uavs: &[[f64; 2]]) -> bool {
        is_rounded_up(target, uavs, 0.5, 3, &mut vec![])
    }

    #[test]
    fn three_uavs_around_the_target_round_it_up() {
        let tri = [[0.3, 0.0], [-0.15, 0.26], [-0.15, -0.26]];
        assert!(check([0.0, 0.0], &tri));
    }

    #[test]
    fn three_uavs_on_one_side_do_not() {
        let tri = [[0.3, 0.0], [0.3, 0.2], [0.2, -0.2]];
        assert!(!check([0.0, 0.0], &tri));
    }

    #[test]
    fn four_uavs_square_rounds_up_and_three_of_them_on_a_diagonal_edge_do_not() {
        let sq = [[0.3, 0.3], [-0.3, 0.3], [-0.3, -0.3], [0.3, -0.3]];
        assert!(check([0.0, 0.0], &sq));
        // Drop one corner: the target sits on the diagonal, an edge of the remaining triangle.
        assert!(!check([0.0, 0.0], &sq[..3]));
    }

    #[test]
    fn collinear_uavs_do_not_round_up() {
        let line = [[-0.4, 0.0], [-0.2, 0.0], [0.3, 0.0]];
        assert!(!check([0.0, 0.0], &line));
    }

    #[test]
    fn target_on_an_edge_is_not_inside() {
        let tri = [[-0.3, 0.0], [0.3, 0.0], [0.0, 0.3]];
        assert!(!check([0.0, 0.0], &tri));
        // Nudged inside: captured.
        assert!(check([0.0, 0.01], &tri));
    }

    #[test]
    fn uavs_beyond_the_radius_do_not_count() {
        let tri = [[0.3, 0.0], [-0.15, 0.26], [-0.6, -0.6]];
        assert!(!check([0.0, 0.0], &tri));
        let four = [[0.3, 0.0], [-0.15, 0.26], [-0.6, -0.6], [-0.1, -0.3]];
        assert!(check([0.0, 0.0], &four));
    }
}
