//! The wall test and the back-off move shared by the call action of the environment
//! (`uav.backoff_call_steps`, docs/env.md "The call action") and the scripted override of
//! [`crate::unpin`] (results/learnability.md, "Would backing off free them?").
//!
//! A target of the `simple` escape flees deterministically from every UAV within its
//! perception range, so a team that presses it into a wall keeps it there; it leaves the
//! wall only when every UAV near it backs off at once.

use crate::config::ScenarioConfig;
use crate::physics::{action_direction, CALL_BACKOFF, N_ACTIONS};

/// The margin of the pinned test of `scenario`: its `reward.round_wall_margin`, or 0.05 where
/// that is 0 (off).
pub fn pin_margin(scenario: &ScenarioConfig) -> f64 {
    match scenario.reward.round_wall_margin {
        m if m > 0.0 => m,
        _ => 0.05,
    }
}

/// Whether a target at `q` is pinned: within `margin` of a wall of half width `wall`.
pub fn is_pinned(q: [f64; 2], wall: f64, margin: f64) -> bool {
    wall - q[0].abs() < margin || wall - q[1].abs() < margin
}

/// The move action of a UAV at `p` that goes most straight away from a target at `q`; a UAV
/// on top of the target backs off toward the arena's centre.
pub fn away_action(p: [f64; 2], q: [f64; 2]) -> u8 {
    let away = [p[0] - q[0], p[1] - q[1]];
    let away = if away[0].hypot(away[1]) > 1e-9 {
        away
    } else {
        [-q[0], -q[1]]
    };
    (1..N_ACTIONS as u8)
        .max_by(|&a, &b| {
            let (da, db) = (action_direction(a), action_direction(b));
            (da[0] * away[0] + da[1] * away[1]).total_cmp(&(db[0] * away[0] + db[1] * away[1]))
        })
        .unwrap_or(0)
}

/// Moves every UAV within `reach` of a target that is backing off (`backing(j)`) straight
/// away from it with [`away_action`], the first such target by index setting the direction:
/// `moved(i, action)` for each such UAV i. Returns how many moved.
pub(crate) fn back_off(
    uavs: &[[f64; 2]],
    targets: &[[f64; 2]],
    reach: f64,
    backing: impl Fn(usize) -> bool,
    mut moved: impl FnMut(usize, u8),
) -> usize {
    let mut count = 0;
    for (i, p) in uavs.iter().enumerate() {
        let within = |q: &[f64; 2]| (p[0] - q[0]).hypot(p[1] - q[1]) < reach;
        if let Some(q) = (0..targets.len())
            .filter(|&j| backing(j))
            .map(|j| &targets[j])
            .find(|q| within(q))
        {
            moved(i, away_action(*p, *q));
            count += 1;
        }
    }
    count
}

/// Each target's steps of back-off left and the step's outputs of [`resolve_calls`].
pub(crate) struct CallState<'a> {
    /// Steps left of each target's called back-off `[K]`.
    pub left: &'a mut [usize],
    /// The move each UAV makes this step `[N]`.
    pub moves: &'a mut [u8],
    /// What each UAV is credited with `[N]`.
    pub taken: &'a mut [u8],
}

/// The moves of one step with the call action: a [`CALL_BACKOFF`] starts a back-off of every
/// active target within `uav.backoff_call_reach` of the caller that is pinned at a wall and
/// not backed off already; while a target's back-off lasts, every UAV within the reach of it
/// moves away from it ([`back_off`]), and is credited
/// with that move unless it called at this step. A call that starts nothing is a no-op.
/// Returns the UAV-steps moved (0, and `moves` = `taken` = the actions, without the call).
pub(crate) fn resolve_calls(
    cfg: &ScenarioConfig,
    uavs: &[[f64; 2]],
    targets: &[[f64; 2]],
    active: &[bool],
    actions: &[u8],
    st: &mut CallState<'_>,
) -> usize {
    st.taken.copy_from_slice(actions);
    st.moves.copy_from_slice(actions);
    let steps = cfg.uav.backoff_call_steps;
    if steps == 0 {
        return 0;
    }
    let reach = cfg.uav.backoff_call_reach;
    let (wall, margin) = (cfg.world.half_width, pin_margin(cfg));
    let within = |p: [f64; 2], q: [f64; 2]| (p[0] - q[0]).hypot(p[1] - q[1]) < reach;
    for (j, q) in targets.iter().enumerate() {
        if !active[j] {
            st.left[j] = 0;
            continue;
        }
        if st.left[j] == 0
            && is_pinned(*q, wall, margin)
            && uavs
                .iter()
                .zip(actions)
                .any(|(p, &a)| a == CALL_BACKOFF && within(*p, *q))
        {
            st.left[j] = steps;
        }
    }
    for m in st.moves.iter_mut().filter(|m| **m == CALL_BACKOFF) {
        *m = 0;
    }
    let CallState { left, moves, taken } = st;
    let moved = back_off(
        uavs,
        targets,
        reach,
        |j| left[j] > 0,
        |i, a| {
            moves[i] = a;
            if actions[i] != CALL_BACKOFF {
                taken[i] = a;
            }
        },
    );
    for b in left.iter_mut() {
        *b = b.saturating_sub(1);
    }
    moved
}
