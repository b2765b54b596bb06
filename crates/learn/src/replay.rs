//! A FIFO replay buffer of joint transitions with the masks the algorithms need, and seeded
//! uniform sampling. Storage is flat (structure of arrays), one row per transition; it grows
//! as the buffer fills (nothing is allocated up front for rows not yet written), so a
//! large `buffer_size` costs memory only when it is used ([`ReplayBuffer::bytes_per_row`]
//! gives the cost a run is checked against before it starts).

use rand::RngExt;
use rand_chacha::ChaCha8Rng;

/// One transition, borrowed from the environment's buffers.
pub struct TransitionRef<'a> {
    /// Observations `[N, obs_dim]` at t.
    pub obs: &'a [f32],
    /// Global state at t.
    pub state: &'a [f32],
    /// Communication adjacency `[N, N]` at t.
    pub comm: &'a [u8],
    /// Actions `[N]`.
    pub actions: &'a [u8],
    /// Individual rewards `[N]` (R_ex of eq. 36).
    pub rewards: &'a [f32],
    /// Observations at t+1.
    pub next_obs: &'a [f32],
    /// Global state at t+1.
    pub next_state: &'a [f32],
    /// Communication adjacency at t+1.
    pub next_comm: &'a [u8],
    /// The factor on the bootstrapped value of the next state: γ^k for a transition
    /// spanning k steps (k = 1, or `action_repeat`, or `n_step`), 0 when it ends in a true
    /// terminal state (all targets rounded up; a time-out still bootstraps).
    pub discount: f32,
}

/// A sampled minibatch, row-major.
#[derive(Debug, Clone, Default)]
pub struct Batch {
    /// Batch size B.
    pub size: usize,
    /// `[B, N, obs_dim]`.
    pub obs: Vec<f32>,
    /// `[B, state_dim]`.
    pub state: Vec<f32>,
    /// `[B, N, N]`.
    pub comm: Vec<f32>,
    /// `[B, N]`.
    pub actions: Vec<u8>,
    /// `[B, N]`.
    pub rewards: Vec<f32>,
    /// `[B, N, obs_dim]`.
    pub next_obs: Vec<f32>,
    /// `[B, state_dim]`.
    pub next_state: Vec<f32>,
    /// `[B, N, N]`.
    pub next_comm: Vec<f32>,
    /// `[B]`, the bootstrap factor of each row (γ^k, 0 where terminal).
    pub discount: Vec<f32>,
}

/// The replay buffer (see the module doc).
#[derive(Debug, Clone)]
pub struct ReplayBuffer {
    capacity: usize,
    len: usize,
    head: usize,
    n: usize,
    od: usize,
    sd: usize,
    obs: Vec<f32>,
    state: Vec<f32>,
    comm: Vec<u8>,
    actions: Vec<u8>,
    rewards: Vec<f32>,
    next_obs: Vec<f32>,
    next_state: Vec<f32>,
    next_comm: Vec<u8>,
    discount: Vec<f32>,
}

impl ReplayBuffer {
    /// An empty buffer for `n` agents with the given observation and state sizes.
    pub fn new(capacity: usize, n: usize, obs_dim: usize, state_dim: usize) -> Self {
        Self {
            capacity,
            len: 0,
            head: 0,
            n,
            od: obs_dim,
            sd: state_dim,
            obs: Vec::new(),
            state: Vec::new(),
            comm: Vec::new(),
            actions: Vec::new(),
            rewards: Vec::new(),
            next_obs: Vec::new(),
            next_state: Vec::new(),
            next_comm: Vec::new(),
            discount: Vec::new(),
        }
    }

    /// Bytes one stored transition takes for `n` agents with these observation and state
    /// sizes (the buffer holds at most `capacity` of them).
    pub fn bytes_per_row(n: usize, obs_dim: usize, state_dim: usize) -> u128 {
        let (n, od, sd) = (n as u128, obs_dim as u128, state_dim as u128);
        4 * (2 * n * od + 2 * sd + n + 1) + 2 * n * n + n
    }

    /// Number of stored transitions.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether nothing is stored yet.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Appends a transition, overwriting the oldest when full.
    pub fn push(&mut self, t: &TransitionRef<'_>) {
        let (i, n, od, sd) = (self.head, self.n, self.od, self.sd);
        // While filling, row `i` is the next one after the stored rows: append it.
        fn put<T: Copy>(v: &mut Vec<T>, i: usize, row: &[T]) {
            let w = row.len();
            if v.len() == i * w {
                v.extend_from_slice(row);
            } else {
                v[i * w..(i + 1) * w].copy_from_slice(row);
            }
        }
        debug_assert_eq!(t.obs.len(), n * od);
        debug_assert_eq!(t.state.len(), sd);
        put(&mut self.obs, i, t.obs);
        put(&mut self.state, i, t.state);
        put(&mut self.comm, i, t.comm);
        put(&mut self.actions, i, t.actions);
        put(&mut self.rewards, i, t.rewards);
        put(&mut self.next_obs, i, t.next_obs);
        put(&mut self.next_state, i, t.next_state);
        put(&mut self.next_comm, i, t.next_comm);
        put(&mut self.discount, i, &[t.discount]);
        self.head = (self.head + 1) % self.capacity;
        self.len = (self.len + 1).min(self.capacity);
    }

    /// The `i`-th stored transition, oldest first (`i < len`).
    pub fn row(&self, i: usize) -> TransitionRef<'_> {
        assert!(i < self.len, "row {i} of {} stored", self.len);
        let oldest = if self.len < self.capacity {
            0
        } else {
            self.head
        };
        let j = (oldest + i) % self.capacity;
        let (n, od, sd) = (self.n, self.od, self.sd);
        TransitionRef {
            obs: &self.obs[j * n * od..(j + 1) * n * od],
            state: &self.state[j * sd..(j + 1) * sd],
            comm: &self.comm[j * n * n..(j + 1) * n * n],
            actions: &self.actions[j * n..(j + 1) * n],
            rewards: &self.rewards[j * n..(j + 1) * n],
            next_obs: &self.next_obs[j * n * od..(j + 1) * n * od],
            next_state: &self.next_state[j * sd..(j + 1) * sd],
            next_comm: &self.next_comm[j * n * n..(j + 1) * n * n],
            discount: self.discount[j],
        }
    }

    /// The capacity, agents, observation and state sizes, and the head (the row written next).
    pub fn shape(&self) -> (usize, usize, usize, usize, usize) {
        (self.capacity, self.n, self.od, self.sd, self.head)
    }

    /// A full buffer filled oldest-first from row 0 (head 0), moved so that its oldest row
    /// sits at `head`: the buffer as it was after the same rows had wrapped around to `head`.
    pub fn rotated_to(mut self, head: usize) -> Option<Self> {
        if self.len != self.capacity || self.head != 0 || head >= self.capacity {
            return None;
        }
        let (n, od, sd) = (self.n, self.od, self.sd);
        self.obs.rotate_right(head * n * od);
        self.state.rotate_right(head * sd);
        self.comm.rotate_right(head * n * n);
        self.actions.rotate_right(head * n);
        self.rewards.rotate_right(head * n);
        self.next_obs.rotate_right(head * n * od);
        self.next_state.rotate_right(head * sd);
        self.next_comm.rotate_right(head * n * n);
        self.discount.rotate_right(head);
        self.head = head;
        Some(self)
    }

    /// Samples `size` transitions uniformly with replacement into `out`.
    pub fn sample_into(&self, rng: &mut ChaCha8Rng, size: usize, out: &mut Batch) {
        let (n, od, sd) = (self.n, self.od, self.sd);
        out.size = size;
        for v in [
            &mut out.obs,
            &mut out.next_obs,
            &mut out.state,
            &mut out.next_state,
            &mut out.comm,
            &mut out.next_comm,
            &mut out.rewards,
            &mut out.discount,
        ] {
            v.clear();
        }
        out.actions.clear();
        for _ in 0..size {
            let i = rng.random_range(0..self.len);
            out.obs
                .extend_from_slice(&self.obs[i * n * od..(i + 1) * n * od]);
            out.next_obs
                .extend_from_slice(&self.next_obs[i * n * od..(i + 1) * n * od]);
            out.state
                .extend_from_slice(&self.state[i * sd..(i + 1) * sd]);
            out.next_state
                .extend_from_slice(&self.next_state[i * sd..(i + 1) * sd]);
            out.comm.extend(
                self.comm[i * n * n..(i + 1) * n * n]
                    .iter()
                    .map(|&c| c as f32),
            );
            out.next_comm.extend(
                self.next_comm[i * n * n..(i + 1) * n * n]
                    .iter()
                    .map(|&c| c as f32),
            );
            out.actions
                .extend_from_slice(&self.actions[i * n..(i + 1) * n]);
            out.rewards
                .extend_from_slice(&self.rewards[i * n..(i + 1) * n]);
            out.discount.push(self.discount[i]);
        }
    }
}

/// One decision waiting for the rest of its n-step return.
#[derive(Debug, Clone, Default)]
struct Pending {
    obs: Vec<f32>,
    state: Vec<f32>,
    comm: Vec<u8>,
    actions: Vec<u8>,
    rewards: Vec<f32>,
    discount: f32,
}

/// Assembles n-step transitions (Sutton & Barto 2018, §7.1) from one episode's decisions
/// before they enter the replay buffer. The row of decision t holds the return
/// `Σ_{k<m} (Π_{f<k} d_{t+f})·r_{t+k}` and bootstraps from the state after decision
/// `t+m−1` with the factor `Π_{f<m} d_{t+f}` (d = each decision's own factor, γ or
/// γ^action_repeat, 0 at a terminal state), m = n or fewer at the episode's end. With
/// n = 1 every decision goes into the buffer as it comes (bit for bit the one-step rows).
#[derive(Debug, Clone)]
pub struct NStep {
    n: usize,
    pending: std::collections::VecDeque<Pending>,
    spare: Vec<Pending>,
    rewards: Vec<f64>,
}

impl NStep {
    /// An assembler of `n`-step rows (n ≥ 1).
    pub fn new(n: usize) -> Self {
        Self {
            n: n.max(1),
            pending: Default::default(),
            spare: Vec::new(),
            rewards: Vec::new(),
        }
    }

    /// Takes decision `t` (its own rewards and factor); pushes into `buffer` every row whose
    /// n steps are now known, and with `episode_end` every row still waiting.
    pub fn push(&mut self, buffer: &mut ReplayBuffer, t: &TransitionRef<'_>, episode_end: bool) {
        if self.n == 1 {
            buffer.push(t);
            return;
        }
        let mut p = self.spare.pop().unwrap_or_default();
        for (dst, src) in [
            (&mut p.obs, t.obs),
            (&mut p.state, t.state),
            (&mut p.rewards, t.rewards),
        ] {
            dst.clear();
            dst.extend_from_slice(src);
        }
        for (dst, src) in [(&mut p.comm, t.comm), (&mut p.actions, t.actions)] {
            dst.clear();
            dst.extend_from_slice(src);
        }
        p.discount = t.discount;
        self.pending.push_back(p);
        if self.pending.len() == self.n {
            self.emit_oldest(buffer, t);
        }
        if episode_end {
            while !self.pending.is_empty() {
                self.emit_oldest(buffer, t);
            }
        }
    }

    /// The row of the oldest waiting decision, bootstrapping from `last`'s next state.
    fn emit_oldest(&mut self, buffer: &mut ReplayBuffer, last: &TransitionRef<'_>) {
        let n_agents = last.rewards.len();
        self.rewards.clear();
        self.rewards.resize(n_agents, 0.0);
        let mut factor = 1.0f64;
        for p in &self.pending {
            for (acc, &r) in self.rewards.iter_mut().zip(&p.rewards) {
                *acc += factor * r as f64;
            }
            factor *= p.discount as f64;
        }
        let rewards: Vec<f32> = self.rewards.iter().map(|&r| r as f32).collect();
        let first = self.pending.pop_front().expect("a decision is waiting");
        buffer.push(&TransitionRef {
            obs: &first.obs,
            state: &first.state,
            comm: &first.comm,
            actions: &first.actions,
            rewards: &rewards,
            next_obs: last.next_obs,
            next_state: last.next_state,
            next_comm: last.next_comm,
            discount: factor as f32,
        });
        self.spare.push(first);
    }
}

/// The bootstrap factor of a transition spanning `steps` steps (0 at a terminal state).
pub(crate) fn bootstrap(cfg: &crate::config::TrainConfig, terminal: bool, steps: usize) -> f32 {
    if terminal {
        0.0
    } else {
        cfg.gamma.powi(steps as i32) as f32
    }
}

/// The rewards a replay row holds: each UAV's own, or with a team share `w > 0`
/// (`TrainConfig::team_reward`) `(1 − w)·r_i + w·mean_j r_j`, written into `shared`.
pub(crate) fn learner_rewards<'a>(w: f64, own: &'a [f32], shared: &'a mut [f32]) -> &'a [f32] {
    if w == 0.0 {
        return own;
    }
    let mean = own.iter().map(|&r| r as f64).sum::<f64>() / own.len().max(1) as f64;
    for (s, &r) in shared.iter_mut().zip(own) {
        *s = ((1.0 - w) * r as f64 + w * mean) as f32;
    }
    shared
}

// Version 2: the bootstrap factor per row (version 1 stored a terminal flag).
const MAGIC: &[u8; 8] = b"RUREPLY2";

impl ReplayBuffer {
    /// The buffer as bytes (header, then the filled rows of every column, little-endian), for
    /// checkpoints: [`ReplayBuffer::from_bytes`] restores it exactly, sampling included.
    pub fn to_bytes(&self) -> Vec<u8> {
        let rows = self.len;
        let (n, od, sd) = (self.n, self.od, self.sd);
        let mut out = Vec::with_capacity(64 + rows * (2 * n * od + 2 * sd + 2 * n) * 4);
        out.extend_from_slice(MAGIC);
        for v in [self.capacity, self.len, self.head, n, od, sd] {
            out.extend_from_slice(&(v as u64).to_le_bytes());
        }
        let f32s = |out: &mut Vec<u8>, v: &[f32], w: usize| {
            for x in &v[..rows * w] {
                out.extend_from_slice(&x.to_le_bytes());
            }
        };
        f32s(&mut out, &self.obs, n * od);
        f32s(&mut out, &self.state, sd);
        f32s(&mut out, &self.rewards, n);
        f32s(&mut out, &self.next_obs, n * od);
        f32s(&mut out, &self.next_state, sd);
        f32s(&mut out, &self.discount, 1);
        out.extend_from_slice(&self.comm[..rows * n * n]);
        out.extend_from_slice(&self.actions[..rows * n]);
        out.extend_from_slice(&self.next_comm[..rows * n * n]);
        out
    }

    /// Restores a buffer written by [`ReplayBuffer::to_bytes`]; `None` if the bytes are not one.
    pub fn from_bytes(bytes: &[u8]) -> Option<Self> {
        let mut at = 0usize;
        let mut take = |k: usize| -> Option<&[u8]> {
            let s = bytes.get(at..at.checked_add(k)?)?;
            at += k;
            Some(s)
        };
        if take(8)? != MAGIC {
            return None;
        }
        let mut header = [0usize; 6];
        for h in &mut header {
            *h = usize::try_from(u64::from_le_bytes(take(8)?.try_into().ok()?)).ok()?;
        }
        let [capacity, len, head, n, od, sd] = header;
        // A buffer still filling has its head right after its rows.
        if len > capacity || head >= capacity.max(1) || (len < capacity && head != len) {
            return None;
        }
        let mut rb = ReplayBuffer::new(capacity, n, od, sd);
        rb.len = len;
        rb.head = head;
        let mut f32s = |dst: &mut Vec<f32>, w: usize| -> Option<()> {
            let src = take(len.checked_mul(w)?.checked_mul(4)?)?;
            dst.reserve_exact(len * w);
            for c in src.chunks_exact(4) {
                dst.push(f32::from_le_bytes(c.try_into().ok()?));
            }
            Some(())
        };
        f32s(&mut rb.obs, n * od)?;
        f32s(&mut rb.state, sd)?;
        f32s(&mut rb.rewards, n)?;
        f32s(&mut rb.next_obs, n * od)?;
        f32s(&mut rb.next_state, sd)?;
        f32s(&mut rb.discount, 1)?;
        let mut u8s = |dst: &mut Vec<u8>, w: usize| -> Option<()> {
            dst.extend_from_slice(take(len.checked_mul(w)?)?);
            Some(())
        };
        u8s(&mut rb.comm, n * n)?;
        u8s(&mut rb.actions, n)?;
        u8s(&mut rb.next_comm, n * n)?;
        (at == bytes.len()).then_some(rb)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn fifo_overwrites_the_oldest_and_sampling_is_seeded() {
        let mut rb = ReplayBuffer::new(3, 2, 1, 1);
        for k in 0..5u8 {
            let obs = [k as f32, k as f32];
            let t = TransitionRef {
                obs: &obs,
                state: &[k as f32],
                comm: &[0, 1, 1, 0],
                actions: &[k, k],
                rewards: &[1.0, 2.0],
                next_obs: &obs,
                next_state: &[k as f32],
                next_comm: &[0, 1, 1, 0],
                discount: if k == 4 { 0.0 } else { 0.9 },
            };
            rb.push(&t);
        }
        assert_eq!(rb.len(), 3);
        let mut b = Batch::default();
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        rb.sample_into(&mut rng, 50, &mut b);
        assert!(
            b.actions.iter().all(|&a| (2..=4).contains(&a)),
            "only the 3 newest remain"
        );
        let mut b2 = Batch::default();
        rb.sample_into(&mut ChaCha8Rng::seed_from_u64(0), 50, &mut b2);
        assert_eq!(b.actions, b2.actions);
        assert_eq!(b.obs.len(), 50 * 2);
        assert_eq!(b.comm.len(), 50 * 4);
    }

    #[test]
    fn bytes_round_trip_keeps_sampling_identical() {
        let mut rb = ReplayBuffer::new(4, 2, 3, 2);
        for k in 0..6u8 {
            let obs = [k as f32 + 0.5; 6];
            rb.push(&TransitionRef {
                obs: &obs,
                state: &[k as f32, -1.0],
                comm: &[0, 1, 1, 0],
                actions: &[k % 5, 1],
                rewards: &[0.25, k as f32],
                next_obs: &obs,
                next_state: &[1.0, k as f32],
                next_comm: &[0, 0, 1, 0],
                discount: if k == 3 { 0.0 } else { 0.81 },
            });
        }
        let back = ReplayBuffer::from_bytes(&rb.to_bytes()).expect("valid bytes");
        let (mut a, mut b) = (Batch::default(), Batch::default());
        rb.sample_into(&mut ChaCha8Rng::seed_from_u64(9), 20, &mut a);
        back.sample_into(&mut ChaCha8Rng::seed_from_u64(9), 20, &mut b);
        assert_eq!(a.obs, b.obs);
        assert_eq!(a.next_state, b.next_state);
        assert_eq!(a.actions, b.actions);
        assert_eq!(a.discount, b.discount);
        assert_eq!(a.next_comm, b.next_comm);
        // The ring position survives: the next push overwrites the same row in both.
        assert_eq!(rb.head, back.head);
        let mut bytes = rb.to_bytes();
        bytes.pop();
        assert!(
            ReplayBuffer::from_bytes(&bytes).is_none(),
            "truncated bytes are refused"
        );
    }

    #[test]
    fn n_step_rows_sum_discounted_rewards_and_bootstrap_from_n_steps_on() {
        let step = |k: u8, discount: f32, rb: &mut ReplayBuffer, ns: &mut NStep, end: bool| {
            let (o, o2) = ([k as f32], [k as f32 + 1.0]);
            ns.push(
                rb,
                &TransitionRef {
                    obs: &o,
                    state: &o,
                    comm: &[0],
                    actions: &[k],
                    rewards: &[1.0],
                    next_obs: &o2,
                    next_state: &o2,
                    next_comm: &[0],
                    discount,
                },
                end,
            );
        };
        // Five decisions, γ = 0.5, n = 3; the fifth ends the episode in a terminal state.
        let (mut rb, mut ns) = (ReplayBuffer::new(16, 1, 1, 1), NStep::new(3));
        for k in 0..4 {
            step(k, 0.5, &mut rb, &mut ns, false);
        }
        assert_eq!(rb.len(), 2, "rows appear once their n steps are known");
        step(4, 0.0, &mut rb, &mut ns, true);
        assert_eq!(
            rb.len(),
            5,
            "the episode's end flushes every waiting decision"
        );
        let rows: Vec<(f32, f32, f32, f32)> = (0..5)
            .map(|i| (rb.obs[i], rb.rewards[i], rb.next_obs[i], rb.discount[i]))
            .collect();
        assert_eq!(
            rows,
            vec![
                (0.0, 1.75, 3.0, 0.125),
                (1.0, 1.75, 4.0, 0.125),
                (2.0, 1.75, 5.0, 0.0),
                (3.0, 1.5, 5.0, 0.0),
                (4.0, 1.0, 5.0, 0.0),
            ]
        );
        // A time-out (episode end, not terminal) keeps bootstrapping with the steps taken.
        let (mut rb, mut ns) = (ReplayBuffer::new(16, 1, 1, 1), NStep::new(3));
        step(0, 0.5, &mut rb, &mut ns, false);
        step(1, 0.5, &mut rb, &mut ns, true);
        assert_eq!(
            (rb.rewards[0], rb.discount[0], rb.next_obs[0]),
            (1.5, 0.25, 2.0)
        );
        assert_eq!(
            (rb.rewards[1], rb.discount[1], rb.next_obs[1]),
            (1.0, 0.5, 2.0)
        );
        // n = 1 is the plain one-step row.
        let (mut rb, mut ns) = (ReplayBuffer::new(4, 1, 1, 1), NStep::new(1));
        step(7, 0.9, &mut rb, &mut ns, false);
        assert_eq!((rb.len(), rb.rewards[0], rb.discount[0]), (1, 1.0, 0.9));
    }
}
