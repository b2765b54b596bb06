//! The value-based learner: IDQN, VDN and QMIX are three configurations of one learner
//! with a pluggable mixer (as EPyMARL composes them). Spec §4.7, pymarl `q_learner.py`.
//!
//! * Agent network (parameters shared across UAVs, input `x_i = [o_i; onehot(i)]`): an MLP
//!   `→ 64 → 64 → 5`, or CommNet (spec §4.7: `h⁰ = ReLU(W₀x)`, two rounds of
//!   `hˡ_i = tanh(W_H hˡ⁻¹_i + W_C mean_{j∈N(i)} hˡ⁻¹_j)` over the comm neighbours, `Q = W_Q h²`).
//! * Mixer: none (IDQN: one TD error per agent, individual rewards), VDN (`Q_tot = Σ_i Q_i`,
//!   team reward `Σ_i R_ex_i`, A42) or QMIX (pymarl hypernetwork mixer on the global state).
//! * Targets: double-Q (`argmax` from the online net, value from the target net), hard copy
//!   every `target_update_episodes`; `(1 − terminal)` masks bootstrapping only at true
//!   terminal states (a time-out still bootstraps).

use burn::module::Module;
use burn::nn::{Linear, LinearConfig};
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::prelude::*;
use burn::tensor::activation::{elu, relu, tanh};
use burn::tensor::{Int, TensorData};
use rand::RngExt;
use rand_chacha::ChaCha8Rng;

use crate::config::{Algo, TrainConfig};
use crate::metrics::Metrics;
use crate::nn::{clip_grad_norm, soft_update, tensor2, to_vec, xavier_init, Mlp};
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
    /// A CommNet with `rounds` communication rounds.
    pub fn new(input: usize, hidden: usize, rounds: usize, device: &Device) -> Self {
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
            head: LinearConfig::new(hidden, roundup_env::N_ACTIONS).init(device),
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
            h = tanh(ws.forward(h) + wc.forward(c));
        }
        self.head.forward(h)
    }
}

/// The agent network: a plain MLP or CommNet.
#[derive(Module, Debug)]
pub enum AgentNet {
    /// Independent MLP per agent (shared weights).
    Mlp(Mlp),
    /// CommNet over the comm graph.
    CommNet(CommNet),
}

impl AgentNet {
    /// Q-values `[B·N, 5]`; `comm` is only read by CommNet.
    pub fn forward(&self, x: Tensor<2>, comm: impl FnOnce() -> Tensor<3>) -> Tensor<2> {
        match self {
            AgentNet::Mlp(m) => m.forward(x),
            AgentNet::CommNet(c) => c.forward(x, comm()),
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

/// The value-based learner (see the module doc).
pub struct QLearner {
    algo: Algo,
    cfg: TrainConfig,
    n: usize,
    obs_dim: usize,
    device: Device,
    nets: QNets,
    target: QNets,
    acting: QNets,
    optim: ModuleOptimizer,
    /// Gradient steps taken.
    pub updates: u64,
}

fn comm_tensor(comm: &[f32], b: usize, n: usize, device: &Device) -> Tensor<3> {
    Tensor::<3>::from_data(TensorData::new(comm.to_vec(), [b, n, n]), device)
}

fn with_ids(obs: &[f32], rows: usize, n: usize, od: usize) -> Vec<f32> {
    let mut x = Vec::with_capacity(rows * (od + n));
    for r in 0..rows {
        x.extend_from_slice(&obs[r * od..(r + 1) * od]);
        x.extend((0..n).map(|j| if j == r % n { 1.0 } else { 0.0 }));
    }
    x
}

impl QLearner {
    /// A learner for `n` agents; weights are Xavier-initialised from `init_rng`.
    pub fn new(
        cfg: &TrainConfig,
        n: usize,
        obs_dim: usize,
        state_dim: usize,
        device: &Device,
        init_rng: ChaCha8Rng,
    ) -> Self {
        let h = cfg.hidden;
        let mixer = (cfg.algo == Algo::Qmix)
            .then(|| QMixer::new(n, state_dim, cfg.qmix_embed, cfg.qmix_hyper, device));
        let agent = match cfg.algo {
            Algo::CommNet => {
                AgentNet::CommNet(CommNet::new(obs_dim + n, h, cfg.commnet_rounds, device))
            }
            _ => AgentNet::Mlp(Mlp::new(
                &[obs_dim + n, h, h, roundup_env::N_ACTIONS],
                device,
            )),
        };
        let nets = QNets { agent, mixer };
        let nets = xavier_init(nets, init_rng);
        let target = soft_update(nets.clone(), &nets, 1.0);
        Self {
            algo: cfg.algo,
            cfg: cfg.clone(),
            n,
            obs_dim,
            device: device.clone(),
            acting: nets.valid(),
            target,
            nets,
            optim: AdamConfig::new().init(),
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
            let random = rng.random_range(0..roundup_env::N_ACTIONS as u8);
            *a = if explore {
                random
            } else {
                let row = &q[i * 5..(i + 1) * 5];
                (0..5)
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
        let q_taken: Tensor<2> = self
            .nets
            .agent
            .forward(x, comm)
            .gather(1, actions)
            .reshape([b, n]);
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
        let not_done = tensor2(
            &batch.terminal.iter().map(|t| 1.0 - t).collect::<Vec<_>>(),
            b,
            1,
            d,
        );
        let rewards = tensor2(&batch.rewards, b, n, d);
        let gamma = self.cfg.gamma;
        let (pred, target): (Tensor<2>, Tensor<2>) = match self.algo {
            Algo::Idqn | Algo::CommNet => (
                q_taken.clone(),
                rewards + q_next.mul(not_done).mul_scalar(gamma),
            ),
            Algo::Vdn => {
                let r_team = rewards.sum_dim(1);
                (
                    q_taken.clone().sum_dim(1),
                    r_team + q_next.sum_dim(1).mul(not_done).mul_scalar(gamma),
                )
            }
            Algo::Qmix => {
                let s = tensor2(&batch.state, b, batch.state.len() / b, d);
                let s_next = tensor2(&batch.next_state, b, batch.next_state.len() / b, d);
                let mixer = self.nets.mixer.as_ref().expect("qmix has a mixer");
                let target_mixer = self.target.mixer.as_ref().expect("qmix has a mixer");
                let q_tot: Tensor<2> = mixer.forward(q_taken.clone(), s).reshape([b, 1]);
                let q_tot_next: Tensor<2> = target_mixer
                    .forward(q_next, s_next)
                    .detach()
                    .reshape([b, 1]);
                (
                    q_tot,
                    rewards.sum_dim(1) + q_tot_next.mul(not_done).mul_scalar(gamma),
                )
            }
        };
        let td = pred - target.detach();
        let loss = td.powf_scalar(2.0).mean();
        let loss_value: f32 = loss.clone().into_scalar();
        let q_mean: f32 = q_taken.detach().mean().into_scalar();
        let mut grads = GradientsParams::from_grads(loss.backward(), &self.nets);
        let grad_norm = clip_grad_norm(&self.nets, &mut grads, self.cfg.grad_clip);
        self.nets = self.optim.step(self.cfg.lr, self.nets.clone(), grads);
        self.acting = self.nets.valid();
        self.updates += 1;
        let mut m = Metrics::default();
        m.set("losses/td", loss_value as f64);
        m.set("diag/q_taken", q_mean as f64);
        m.set("diag/grad_norm", grad_norm);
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
