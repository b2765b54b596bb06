//! The value-based learner: IDQN, VDN and QMIX are three configurations of one learner
//! with a pluggable mixer (as EPyMARL composes them). Spec §4.7, pymarl `q_learner.py`.
//!
//! * Agent network (parameters shared across UAVs, input `x_i = [o_i; onehot(i)]`): an MLP
//!   `→ 64 → 64 → 5`, or CommNet (spec §4.7: `h⁰ = ReLU(W₀x)`, two rounds of
//!   `hˡ_i = tanh(W_H hˡ⁻¹_i + W_C mean_{j∈N(i)} hˡ⁻¹_j)` over the comm neighbours, `Q = W_Q h²`).
//! * Mixer: none (IDQN: one TD error per agent, individual rewards), VDN (`Q_tot = Σ_i Q_i`,
//!   team reward `Σ_i R_ex_i`, A42) or QMIX (pymarl hypernetwork mixer on the global state).
//! * Targets: double-Q (`argmax` from the online net, value from the target net), hard copy
//!   every `target_update_episodes`; the target is `r + d·Q'` with the replay row's
//!   bootstrap factor d (γ^k for a k-step row, 0 only at a true terminal state: a time-out
//!   still bootstraps).

use burn::module::Module;
use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::{elu, log_softmax, relu};
use burn::tensor::{Int, TensorData};
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use roundup_env::rng::NormalStream;

use crate::config::{Algo, TrainConfig};
use crate::learner::Learner;
use crate::metrics::Metrics;
use crate::nn::{soft_update, tanh_via_sigmoid, tensor2, to_vec, with_ids, xavier_init, Mlp};
use crate::optim::Adam;
use crate::persist::{load_learner_checkpoint, load_module, save_learner_checkpoint, save_module};
use crate::replay::Batch;

/// QMIX mixer (pymarl `QMixer`, `hypernet_layers = 2`): state-conditioned non-negative
/// weights make `Q_tot` monotonic in every `Q_i`.
#[derive(Module, Debug)]
pub struct QMixer {
    hyper_w1: Mlp,
    hyper_b1: Linear,
    hyper_wf: Mlp,
    value: Mlp,
}

impl QMixer {
    /// A mixer for `n` agents on states of size `state_dim`.
    pub fn new(n: usize, state_dim: usize, embed: usize, hyper: usize, device: &Device) -> Self {
        Self {
            hyper_w1: Mlp::new(&[state_dim, hyper, embed * n], device),
            hyper_b1: LinearConfig::new(state_dim, embed).init(device),
            hyper_wf: Mlp::new(&[state_dim, hyper, embed], device),
            value: Mlp::new(&[state_dim, embed, 1], device),
        }
    }

    /// `Q_tot` `[B]` from the agents' chosen values `q` `[B, N]` and states `[B, state_dim]`.
    pub fn forward(&self, q: Tensor<2>, state: Tensor<2>) -> Tensor<1> {
        let [b, n] = q.dims();
        let w1 = self.hyper_w1.forward(state.clone()).abs();
        let embed = w1.dims()[1] / n;
        let w1: Tensor<3> = w1.reshape([b, n, embed]);
        let b1: Tensor<3> = self.hyper_b1.forward(state.clone()).reshape([b, 1, embed]);
        let hidden = elu(q.reshape([b, 1, n]).matmul(w1) + b1, 1.0);
        let wf: Tensor<3> = self
            .hyper_wf
            .forward(state.clone())
            .abs()
            .reshape([b, embed, 1]);
        let v: Tensor<3> = self.value.forward(state).reshape([b, 1, 1]);
        (hidden.matmul(wf) + v).reshape([b])
    }
}

/// CommNet (Sukhbaatar et al. 2016) as in the NCC demo: communication by averaging the
/// hidden states of the UAVs in comm range, two rounds.
#[derive(Module, Debug)]
pub struct CommNet {
    encoder: Linear,
    self_w: Vec<Linear>,
    comm_w: Vec<Linear>,
    head: Linear,
}

impl CommNet {
    /// A CommNet with `rounds` communication rounds and the five move actions.
    pub fn new(input: usize, hidden: usize, rounds: usize, device: &Device) -> Self {
        Self::with_actions(input, hidden, rounds, roundup_env::N_ACTIONS, device)
    }

    /// A CommNet with `rounds` communication rounds and `actions` Q-values per agent.
    pub fn with_actions(
        input: usize,
        hidden: usize,
        rounds: usize,
        actions: usize,
        device: &Device,
    ) -> Self {
        Self {
            encoder: LinearConfig::new(input, hidden).init(device),
            self_w: (0..rounds)
                .map(|_| LinearConfig::new(hidden, hidden).init(device))
                .collect(),
            comm_w: (0..rounds)
                .map(|_| {
                    LinearConfig::new(hidden, hidden)
                        .with_bias(false)
                        .init(device)
                })
                .collect(),
            head: LinearConfig::new(hidden, actions).init(device),
        }
    }

    /// Q-values `[B·N, 5]` from inputs `[B·N, in]` and comm adjacency `[B, N, N]` (0/1, no self).
    pub fn forward(&self, x: Tensor<2>, comm: Tensor<3>) -> Tensor<2> {
        let [b, n, _] = comm.dims();
        // Row-normalised adjacency: the mean over neighbours (0 for a UAV with none).
        let degree = comm.clone().sum_dim(2).clamp_min(1.0);
        let mean = comm.div(degree);
        let mut h = relu(self.encoder.forward(x));
        let width = h.dims()[1];
        for (ws, wc) in self.self_w.iter().zip(&self.comm_w) {
            let c: Tensor<2> = mean
                .clone()
                .matmul(h.clone().reshape([b, n, width]))
                .reshape([b * n, width]);
            h = tanh_via_sigmoid(ws.forward(h) + wc.forward(c));
        }
        self.head.forward(h)
    }
}

/// NCC (Mao et al. 2020) agent as in the NCC demo's `NetVaeNCC`, on the *dynamic* comm
/// graph (spec §4.7): encoder, one GCN layer `H = ReLU(Â W_g h)` with
/// `Â = D^{-1/2}(C_t + I)D^{-1/2}`, a cognition VAE head `Ĉ = μ + σ⊙ε`, `Q = W_Q W_o[A; Ĉ]`,
/// and a decoder that reconstructs the observation from `Ĉ`.
#[derive(Module, Debug)]
pub struct NccNet {
    encoder: Linear,
    gcn: Linear,
    a_head: Linear,
    mu_head: Linear,
    logstd_head: Linear,
    out: Linear,
    q_head: Linear,
    decoder: Mlp,
}

/// The outputs of an NCC forward pass.
pub struct NccOut {
    /// Q-values `[B·N, 5]`.
    pub q: Tensor<2>,
    /// Sampled (or mean) cognition `[B·N, c]`.
    pub cognition: Tensor<2>,
    /// Reconstructed observation `[B·N, obs_dim]`.
    pub reconstruction: Tensor<2>,
}

impl NccNet {
    /// An NCC agent for inputs of size `input` reconstructing observations of size `obs_dim`,
    /// with `actions` Q-values per agent.
    pub fn new(
        input: usize,
        obs_dim: usize,
        hidden: usize,
        cognition: usize,
        actions: usize,
        device: &Device,
    ) -> Self {
        let lin = |i: usize, o: usize| LinearConfig::new(i, o).init(device);
        Self {
            encoder: lin(input, hidden),
            gcn: lin(hidden, hidden),
            a_head: lin(hidden, hidden),
            mu_head: lin(hidden, cognition),
            logstd_head: lin(hidden, cognition),
            out: lin(hidden + cognition, hidden),
            q_head: lin(hidden, actions),
            decoder: Mlp::new(&[cognition, hidden, hidden, obs_dim], device),
        }
    }

    /// Forward pass; `noise` is ε for `Ĉ = μ + σ⊙ε` (None: `Ĉ = μ`).
    pub fn forward(&self, x: Tensor<2>, comm: Tensor<3>, noise: Option<Tensor<2>>) -> NccOut {
        let [b, n, _] = comm.dims();
        let device = comm.device();
        let h = relu(self.encoder.forward(x));
        let width = h.dims()[1];
        let eye: Tensor<3> = Tensor::<2>::eye(n, &device).reshape([1, n, n]);
        let adj = comm + eye;
        let inv_sqrt: Tensor<3> = adj.clone().sum_dim(2).powf_scalar(-0.5); // [B, N, 1]
        let norm = inv_sqrt.clone() * adj * inv_sqrt.swap_dims(1, 2);
        let g: Tensor<3> = self.gcn.forward(h).reshape([b, n, width]);
        let big_h: Tensor<2> = relu(norm.matmul(g)).reshape([b * n, width]);
        let a = self.a_head.forward(big_h.clone());
        let mu = self.mu_head.forward(big_h.clone());
        let cognition = match noise {
            Some(eps) => mu + self.logstd_head.forward(big_h).clamp(-5.0, 2.0).exp() * eps,
            None => mu,
        };
        let q = self
            .q_head
            .forward(self.out.forward(Tensor::cat(vec![a, cognition.clone()], 1)));
        let reconstruction = self.decoder.forward(cognition.clone());
        NccOut {
            q,
            cognition,
            reconstruction,
        }
    }
}

/// NCC's neighbourhood consistency: `mean_i mean_{j∈N(i)} KL(softmax Ĉ_j ‖ softmax Ĉ_i)`
/// (the demo's KLDivLoss on softmaxed samples), over comm neighbours `[B, N, N]`.
pub fn neighbour_kl(cognition: Tensor<2>, comm: Tensor<3>) -> Tensor<1> {
    let [b, n, _] = comm.dims();
    let c = cognition.dims()[1];
    let logp: Tensor<3> = log_softmax(cognition, 1).reshape([b, n, c]);
    let p = logp.clone().exp();
    let neg_entropy: Tensor<3> = (p.clone() * logp.clone()).sum_dim(2).swap_dims(1, 2); // [B, 1, N]: Σ p_j log p_j
    let cross = logp.matmul(p.swap_dims(1, 2)); // [B, N, N]: (i, j) = Σ_d log p_i · p_j
    let kl = neg_entropy - cross; // KL(p_j ‖ p_i) at (i, j)
    let degree = comm.clone().sum_dim(2).clamp_min(1.0);
    (kl * comm).sum_dim(2).div(degree).mean().reshape([1])
}

/// The agent network: a plain MLP, CommNet or NCC.
#[derive(Module, Debug)]
#[allow(clippy::large_enum_variant)] // one per learner
pub enum AgentNet {
    /// Independent MLP per agent (shared weights).
    Mlp(Mlp),
    /// CommNet over the comm graph.
    CommNet(CommNet),
    /// NCC over the dynamic comm graph.
    Ncc(NccNet),
}

impl AgentNet {
    /// Q-values `[B·N, 5]` (deterministic: NCC uses `Ĉ = μ`); `comm` is only built for the
    /// networks that read it.
    pub fn forward(&self, x: Tensor<2>, comm: impl FnOnce() -> Tensor<3>) -> Tensor<2> {
        match self {
            AgentNet::Mlp(m) => m.forward(x),
            AgentNet::CommNet(c) => c.forward(x, comm()),
            AgentNet::Ncc(c) => c.forward(x, comm(), None).q,
        }
    }
}

/// The trainable networks of the learner.
#[derive(Module, Debug)]
pub struct QNets {
    /// Shared agent network.
    pub agent: AgentNet,
    /// QMIX mixer (absent for IDQN and VDN).
    pub mixer: Option<QMixer>,
}

/// How the agents' chosen values make the value that is trained (EPyMARL's mixer slot).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mixer {
    /// No mixer: one TD error per agent on its own reward (IDQN, CommNet).
    None,
    /// VDN: `Q_tot = Σ_i Q_i` on the team reward `Σ_i R_i` (VDN, NCC-VDN).
    Sum,
    /// QMIX: the monotonic hypernetwork mixer on the global state, team reward.
    Qmix,
}

/// The value-based learner (see the module doc).
pub struct QLearner {
    mixer: Mixer,
    cfg: TrainConfig,
    n: usize,
    /// Actions per agent.
    a: usize,
    obs_dim: usize,
    device: Device,
    nets: QNets,
    target: QNets,
    acting: QNets,
    optim: Adam,
    noise: NormalStream,
    /// Gradient steps taken.
    pub updates: u64,
}

fn gaussian(noise: &mut NormalStream, len: usize) -> Vec<f32> {
    (0..len).map(|_| noise.sample() as f32).collect()
}

fn comm_tensor(comm: &[f32], b: usize, n: usize, device: &Device) -> Tensor<3> {
    Tensor::<3>::from_data(TensorData::new(comm.to_vec(), [b, n, n]), device)
}

impl QLearner {
    /// A learner for `n` agents with the five move actions and the given mixer (the agent
    /// network follows `cfg.algo`: CommNet, NCC or the MLP); weights are Xavier-initialised
    /// from `init_rng`.
    pub fn new(
        cfg: &TrainConfig,
        mixer_kind: Mixer,
        n: usize,
        obs_dim: usize,
        state_dim: usize,
        device: &Device,
        init_rng: ChaCha8Rng,
    ) -> Self {
        let a = roundup_env::N_ACTIONS;
        Self::with_actions(cfg, mixer_kind, n, a, obs_dim, state_dim, device, init_rng)
    }

    /// [`QLearner::new`] with `a` actions per agent (the environment's `n_actions`).
    #[allow(clippy::too_many_arguments)]
    pub fn with_actions(
        cfg: &TrainConfig,
        mixer_kind: Mixer,
        n: usize,
        a: usize,
        obs_dim: usize,
        state_dim: usize,
        device: &Device,
        init_rng: ChaCha8Rng,
    ) -> Self {
        let h = cfg.hidden;
        let mixer = (mixer_kind == Mixer::Qmix)
            .then(|| QMixer::new(n, state_dim, cfg.qmix.embed, cfg.qmix.hyper, device));
        let agent = match cfg.algo {
            Algo::CommNet => AgentNet::CommNet(CommNet::with_actions(
                obs_dim + n,
                h,
                cfg.commnet.rounds,
                a,
                device,
            )),
            Algo::NccVdn => AgentNet::Ncc(NccNet::new(
                obs_dim + n,
                obs_dim,
                h,
                cfg.ncc.cognition_dim,
                a,
                device,
            )),
            _ => AgentNet::Mlp(Mlp::new(&[obs_dim + n, h, h, a], device)),
        };
        let nets = QNets { agent, mixer };
        // One stream for the weights, a second (same seed, next stream id) for NCC's ε.
        let mut noise_rng = init_rng.clone();
        noise_rng.set_stream(init_rng.get_stream().wrapping_add(1_000));
        let nets = xavier_init(nets, init_rng);
        let target = soft_update(nets.clone(), &nets, 1.0);
        Self {
            mixer: mixer_kind,
            cfg: cfg.clone(),
            n,
            a,
            obs_dim,
            device: device.clone(),
            acting: nets.valid(),
            target,
            nets,
            optim: Adam::new(),
            noise: NormalStream::new(noise_rng),
            updates: 0,
        }
    }

    /// ε-greedy actions for one joint observation `[N, obs_dim]` with comm adjacency `[N, N]`
    /// (ε = 0: greedy). A UAV's action depends on its own observation and, for CommNet, on the
    /// hidden states of the UAVs in its comm range.
    pub fn act(
        &self,
        obs: &[f32],
        comm: &[u8],
        epsilon: f64,
        rng: &mut ChaCha8Rng,
        out: &mut [u8],
    ) {
        let (n, od) = (self.n, self.obs_dim);
        let x = tensor2(&with_ids(obs, n, n, od), n, od + n, &self.device);
        let d = &self.device;
        let q = to_vec(self.acting.agent.forward(x, || {
            comm_tensor(&comm.iter().map(|&c| c as f32).collect::<Vec<_>>(), 1, n, d)
        }));
        for (i, a) in out.iter_mut().enumerate() {
            // Draw the exploration coin for every agent so the stream does not depend on ε.
            let explore = rng.random::<f64>() < epsilon;
            let random = rng.random_range(0..self.a as u8);
            *a = if explore {
                random
            } else {
                let row = &q[i * self.a..(i + 1) * self.a];
                (0..self.a)
                    .max_by(|&x, &y| row[x].total_cmp(&row[y]))
                    .unwrap_or(0) as u8
            };
        }
    }

    /// One gradient step on `batch`; returns its metrics (`losses/td`, `diag/q_taken`,
    /// `diag/grad_norm`).
    pub fn update(&mut self, batch: &Batch) -> Metrics {
        let (b, n, od) = (batch.size, self.n, self.obs_dim);
        let d = &self.device;
        let rows = b * n;
        let x = tensor2(&with_ids(&batch.obs, rows, n, od), rows, od + n, d);
        let x_next = tensor2(&with_ids(&batch.next_obs, rows, n, od), rows, od + n, d);
        let actions: Vec<i64> = batch.actions.iter().map(|&a| a as i64).collect();
        let actions = Tensor::<2, Int>::from_data(TensorData::new(actions, [rows, 1]), d);
        let comm = || comm_tensor(&batch.comm, b, n, d);
        let next_comm = || comm_tensor(&batch.next_comm, b, n, d);
        // NCC samples its cognition and adds the consistency and reconstruction terms.
        let (q_all, aux) = match &self.nets.agent {
            AgentNet::Ncc(net) => {
                let c = self.cfg.ncc.cognition_dim;
                let eps = tensor2(&gaussian(&mut self.noise, rows * c), rows, c, d);
                let out = net.forward(x, comm(), Some(eps));
                let obs = tensor2(&batch.obs, rows, od, d);
                let kl = neighbour_kl(out.cognition, comm());
                let rec = (out.reconstruction - obs)
                    .powf_scalar(2.0)
                    .mean()
                    .reshape([1]);
                (out.q, Some((kl, rec)))
            }
            agent => (agent.forward(x, comm), None),
        };
        let q_taken: Tensor<2> = q_all.gather(1, actions).reshape([b, n]);
        // Bootstrapped value of the next state.
        let q_next_target = self
            .target
            .agent
            .forward(x_next.clone(), next_comm)
            .detach();
        let q_next: Tensor<2> = if self.cfg.double_q {
            let greedy = self
                .nets
                .agent
                .forward(x_next, next_comm)
                .detach()
                .argmax(1);
            q_next_target.gather(1, greedy).reshape([b, n])
        } else {
            q_next_target.max_dim(1).reshape([b, n])
        };
        let discount = tensor2(&batch.discount, b, 1, d);
        let rewards = tensor2(&batch.rewards, b, n, d);
        let (pred, target): (Tensor<2>, Tensor<2>) = match self.mixer {
            Mixer::None => (q_taken.clone(), rewards + q_next.mul(discount.clone())),
            Mixer::Sum => {
                let r_team = rewards.sum_dim(1);
                (
                    q_taken.clone().sum_dim(1),
                    r_team + q_next.sum_dim(1).mul(discount.clone()),
                )
            }
            Mixer::Qmix => {
                let s = tensor2(&batch.state, b, batch.state.len() / b, d);
                let s_next = tensor2(&batch.next_state, b, batch.next_state.len() / b, d);
                let mixer = self.nets.mixer.as_ref().expect("qmix has a mixer");
                let target_mixer = self.target.mixer.as_ref().expect("qmix has a mixer");
                let q_tot: Tensor<2> = mixer.forward(q_taken.clone(), s).reshape([b, 1]);
                let q_tot_next: Tensor<2> = target_mixer
                    .forward(q_next, s_next)
                    .detach()
                    .reshape([b, 1]);
                (q_tot, rewards.sum_dim(1) + q_tot_next.mul(discount))
            }
        };
        let td = pred - target.detach();
        let mut loss = td.powf_scalar(2.0).mean();
        let loss_value: f32 = loss.clone().into_scalar();
        let mut extra = vec![];
        if let Some((kl, rec)) = aux {
            extra.push(("losses/ncc_kl", kl.clone().into_scalar::<f32>() as f64));
            extra.push(("losses/recon", rec.clone().into_scalar::<f32>() as f64));
            loss = loss
                + kl.mul_scalar(self.cfg.ncc.alpha_kl)
                + rec.mul_scalar(self.cfg.ncc.alpha_rec);
        }
        let q_mean: f32 = q_taken.detach().mean().into_scalar();
        let grad_norm = self
            .optim
            .minimise(&mut self.nets, loss, self.cfg.lr, self.cfg.grad_clip);
        self.acting = self.nets.valid();
        self.updates += 1;
        let mut m = Metrics::default();
        m.set("losses/td", loss_value as f64);
        m.set("diag/q_taken", q_mean as f64);
        m.set("diag/grad_norm", grad_norm);
        for (k, v) in extra {
            m.set(k, v);
        }
        m
    }

    /// Hard copy of the online networks into the target networks.
    pub fn update_target(&mut self) {
        self.target = soft_update(self.target.clone(), &self.nets, 1.0);
    }

    /// The online networks (for checkpoints and tests).
    pub fn nets(&self) -> &QNets {
        &self.nets
    }

    /// Replaces the online (and target) networks, e.g. with loaded weights.
    pub fn set_nets(&mut self, nets: QNets) {
        self.target = soft_update(self.target.clone(), &nets, 1.0);
        self.acting = nets.valid();
        self.nets = nets;
    }
}

impl Learner for QLearner {
    fn act(&self, obs: &[f32], comm: &[u8], epsilon: f64, rng: &mut ChaCha8Rng, out: &mut [u8]) {
        QLearner::act(self, obs, comm, epsilon, rng, out)
    }
    fn update(&mut self, batch: &Batch) -> Metrics {
        QLearner::update(self, batch)
    }
    fn end_episode(&mut self, episode: usize) {
        if episode.is_multiple_of(self.cfg.target_update_episodes) {
            self.update_target();
        }
    }
    fn updates(&self) -> u64 {
        self.updates
    }
    fn save(&self, path: &std::path::Path) -> crate::error::Result<()> {
        save_module(&self.nets, path)
    }
    fn load(&mut self, path: &std::path::Path) -> crate::error::Result<()> {
        let nets = load_module(&self.nets, path)?;
        self.set_nets(nets);
        Ok(())
    }
    fn save_checkpoint(&self, dir: &std::path::Path) -> crate::error::Result<()> {
        let state = QLearnerState {
            updates: self.updates,
            noise: self.noise.capture(),
        };
        save_learner_checkpoint(
            dir,
            &self.nets,
            &self.target,
            &[("optim", &self.optim)],
            &state,
        )
    }
    fn load_checkpoint(&mut self, dir: &std::path::Path) -> crate::error::Result<()> {
        let (nets, target, mut optims, state): (_, _, _, QLearnerState) =
            load_learner_checkpoint(dir, &self.nets, &self.target, &["optim"])?;
        self.nets = nets;
        self.target = target.no_grad();
        self.optim = optims.next().expect("one optimiser per name");
        self.acting = self.nets.valid();
        self.updates = state.updates;
        self.noise = NormalStream::restore(&state.noise);
        Ok(())
    }
}

/// The learner's non-tensor state in a checkpoint.
#[derive(serde::Serialize, serde::Deserialize)]
struct QLearnerState {
    updates: u64,
    noise: roundup_env::rng::NormalStreamState,
}
