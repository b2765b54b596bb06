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
    /// All targets rounded up (a true terminal state; a time-out is not).
    pub terminal: bool,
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
    /// `[B]`, 1.0 where terminal.
    pub terminal: Vec<f32>,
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
    terminal: Vec<u8>,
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
            terminal: Vec::new(),
        }
    }

    /// Bytes one stored transition takes for `n` agents with these observation and state
    /// sizes (the buffer holds at most `capacity` of them).
    pub fn bytes_per_row(n: usize, obs_dim: usize, state_dim: usize) -> u128 {
        let (n, od, sd) = (n as u128, obs_dim as u128, state_dim as u128);
        4 * (2 * n * od + 2 * sd + n) + 2 * n * n + n + 1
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
        put(&mut self.terminal, i, &[t.terminal as u8]);
        self.head = (self.head + 1) % self.capacity;
        self.len = (self.len + 1).min(self.capacity);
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
            &mut out.terminal,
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
            out.terminal.push(self.terminal[i] as f32);
        }
    }
}

const MAGIC: &[u8; 8] = b"RUREPLY1";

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
        out.extend_from_slice(&self.comm[..rows * n * n]);
        out.extend_from_slice(&self.actions[..rows * n]);
        out.extend_from_slice(&self.next_comm[..rows * n * n]);
        out.extend_from_slice(&self.terminal[..rows]);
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
        let mut u8s = |dst: &mut Vec<u8>, w: usize| -> Option<()> {
            dst.extend_from_slice(take(len.checked_mul(w)?)?);
            Some(())
        };
        u8s(&mut rb.comm, n * n)?;
        u8s(&mut rb.actions, n)?;
        u8s(&mut rb.next_comm, n * n)?;
        u8s(&mut rb.terminal, 1)?;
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
                terminal: k == 4,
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
                terminal: k == 3,
            });
        }
        let back = ReplayBuffer::from_bytes(&rb.to_bytes()).expect("valid bytes");
        let (mut a, mut b) = (Batch::default(), Batch::default());
        rb.sample_into(&mut ChaCha8Rng::seed_from_u64(9), 20, &mut a);
        back.sample_into(&mut ChaCha8Rng::seed_from_u64(9), 20, &mut b);
        assert_eq!(a.obs, b.obs);
        assert_eq!(a.next_state, b.next_state);
        assert_eq!(a.actions, b.actions);
        assert_eq!(a.terminal, b.terminal);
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
}
