//! HCCL: hierarchical cognition consistency learning (the paper's §4, eqs. 7–34; spec
//! §4.3–4.5). A MADDPG-style actor–critic whose actor talks to its comm neighbours, holds a
//! local cognition, and reads an opponent predictor:
//!
//! * **Dynamic communication (eqs. 7–12).** `h_i = ReLU(W_e [o_i; id_i])`. Hard attention: a
//!   Bi-LSTM runs, for each UAV i, over the sequence `[h_i; c_ij·h_j]` for j ≠ i in index
//!   order; each output gives two logits and a straight-through Gumbel-softmax keeps or drops
//!   the link (`W_h^{ij} = c_ij·y_ij`; argmax at evaluation and in the target actor). Soft
//!   attention: `e_ij = W_h^{ij}·(q_i·k_j)/√d` over linked j (eq. 10), message
//!   `m_i = Σ_j W_h^{ij} W_s^{ij} v_j` (eq. 11), policy `π(h_i, m_i, C^L_i, P_i)` (eq. 12).
//!   Out-of-range UAVs enter as zeros, so an action depends only on the UAV's own observation
//!   and its comm neighbours' (tested). The Bi-LSTM's input projection is computed once per
//!   agent (`W_a h_i + c_ij·W_b h_j`), not once per pair; [`pair_bilstm`] is tested against
//!   burn's `BiLstm` on the explicit pair sequence.
//! * **Hierarchical cognitive consistency (eqs. 13–27).** Local cognition
//!   `q(C^L_i | h_i, m_i)` (a Gaussian, decoded back to o_i) in the actor; global cognition
//!   `q(C^G_i | o^g, a^g)` over i's group in the critic (decoded to [o_i; a_i]). Groups: the
//!   balanced partition of the local cognition means into as many groups as active targets
//!   ([`crate::partition`]), or nearest-target groups (ablation). SCD = KL(q^L_i ‖ sg q^G_i)
//!   moves the actor only; TCD = KL between linked same-group local cognitions (actor); GCD
//!   = KL between same-group global cognitions (critic only).
//! * **Opponent graph reasoning (eqs. 28–34).** Per UAV k, from o_k alone: graph attention
//!   from each visible target over {self, visible UAVs, visible targets}, an LSTM over the
//!   visible targets in index order (invisible ones are skipped by carrying the state), and a
//!   head that predicts each visible target's next relative position and velocity. Trained on
//!   its own MSE; its error before the step is the intrinsic term `±λ_in·R_in` of eq. 34, and
//!   its (detached) predictions feed the policy.
//!
//! Update order (spec §4.4): predictor → critic (TD + λ_GCD·GCD + λ_rec·rec + λ_prior·KL(q^G‖N(0,I)))
//! → actor (PG + λ_SCD·SCD + λ_TCD·TCD + λ_rec·rec + λ_prior·KL(q^L‖N(0,I)) + 1e−3·ℓ²) →
//! polyak targets (τ). The prior terms are this implementation's addition (a VAE's ELBO has
//! them; without them σ collapsed and the cognition KLs exploded, docs/hccl.md).

use std::path::Path;
use std::time::Instant;

use burn::module::{Module, Param};
use burn::nn::{BiLstm, BiLstmConfig, GateController, Linear, LinearConfig, Lstm, LstmConfig};
use burn::optim::GradientsParams;
use burn::prelude::*;
use burn::tensor::activation::{elu, leaky_relu, relu, sigmoid, softmax};
use burn::tensor::{s, Int, TensorData};
use rand_chacha::ChaCha8Rng;
use roundup_env::rng::RngState;
use roundup_env::RoundupEnv;

use crate::config::{Assignment, TrainConfig};
use crate::error::Result;
use crate::learner::Learner;
use crate::metrics::Metrics;
use crate::nn::{
    bias_row, clip_grad_norm, gumbel_noise, gumbel_softmax_st, one_hot, soft_update,
    state_joint_id_layer, tanh_via_sigmoid, tensor2, to_vec, with_ids, xavier_init, Mlp,
};
use crate::optim::Adam;
use crate::partition::{nearest_groups, Partitioner};
use crate::persist::{load_learner_checkpoint, load_module, save_learner_checkpoint, save_module};
use crate::replay::Batch;
use crate::Device;

mod actor;
mod critic;
mod learner_impl;
mod losses;
mod pair_bilstm;
mod predictor;
pub use actor::*;
pub use critic::*;
pub use losses::*;
pub use pair_bilstm::*;
pub use predictor::*;

/// Actor, critic and predictor, for checkpoints.
#[derive(Module, Debug)]
pub struct HcclNets {
    /// The actor θ.
    pub actor: HcclActor,
    /// The critic w.
    pub critic: HcclCritic,
    /// The opponent predictor φ.
    pub predictor: Predictor,
}

/// The target networks θ', w'.
#[derive(Module, Debug)]
pub struct HcclTargets {
    /// Target actor.
    pub actor: HcclActor,
    /// Target critic.
    pub critic: HcclCritic,
}

/// The HCCL learner (see the module doc).
pub struct Hccl {
    cfg: TrainConfig,
    n: usize,
    k: usize,
    /// Actions per UAV (the environment's `n_actions`).
    a: usize,
    od: usize,
    sd: usize,
    l_over_rdet: f32,
    device: Device,
    nets: HcclNets,
    target: HcclTargets,
    acting: HcclNets,
    /// The acting actor's Bi-LSTM weights in the fused layout (made at each weight refresh;
    /// `None` where the fused kernel does not run or hard attention is off).
    acting_pair: Option<PairWeights>,
    actor_optim: Adam,
    critic_optim: Adam,
    pred_optim: Adam,
    noise: ChaCha8Rng,
    partitioner: Partitioner,
    updates: u64,
    /// Cumulative seconds per update phase.
    phase_s: PhaseTimes,
    /// The last [`Hccl::actor_term_grad_norms`] (`hccl.grad_terms_every`), logged with every
    /// update until the next.
    term_norms: Vec<(&'static str, f64)>,
}

/// Names of the phases timed by [`Hccl::phase_seconds`], in execution order.
pub const PHASES: [&str; 5] = [
    "predictor",
    "actor+target passes, groups",
    "critic",
    "actor loss",
    "targets",
];

/// Cumulative seconds of each update phase, in execution order (spec §4.4).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PhaseTimes {
    /// The opponent predictor's step and the intrinsic reward.
    pub predictor: f64,
    /// Actor and target passes, the groups and the shared tensors.
    pub passes: f64,
    /// The critic's loss and step.
    pub critic: f64,
    /// The actor's loss and step.
    pub actor: f64,
    /// The polyak target updates.
    pub targets: f64,
}

impl PhaseTimes {
    /// The times in the order of [`PHASES`].
    pub fn as_array(&self) -> [f64; 5] {
        [
            self.predictor,
            self.passes,
            self.critic,
            self.actor,
            self.targets,
        ]
    }
}

/// `len` standard normal samples, both values of each Box–Muller pair used
/// ([`roundup_env::rng::normal_pair`]): half the `ln`, `sqrt` and uniform draws of one
/// [`roundup_env::rng::normal`] per sample. The two noise draws of an HCCL update (the actor's
/// and the critic's cognition ε, 2 × B·N·d_c) had cost ~2.4 % of it, ~0.5 ms (perf of
/// `roundup bench update --algo hccl`).
fn normal_noise(rng: &mut ChaCha8Rng, len: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(len + 1);
    while out.len() < len {
        let (c, s) = roundup_env::rng::normal_pair(rng);
        out.extend([c as f32, s as f32]);
    }
    out.truncate(len);
    out
}

/// Picks one loss term out of an update's [`LossTerms`].
type PickTerm = fn(LossTerms) -> Tensor<1>;

impl Hccl {
    /// A learner for the environment's sizes.
    pub fn new(cfg: &TrainConfig, env: &RoundupEnv, device: &Device, init_rng: ChaCha8Rng) -> Self {
        let (n, k, od, sd) = (
            env.n_uavs(),
            env.n_targets(),
            env.obs_dim(),
            env.state_dim(),
        );
        let sc = env.config();
        let nets = HcclNets {
            actor: HcclActor::new(cfg, n, od, k, env.n_actions(), device),
            critic: HcclCritic::new(cfg, n, od, sd, env.n_actions(), device),
            predictor: Predictor::new(cfg.hccl.gat_dim, device),
        };
        let mut noise = init_rng.clone();
        noise.set_stream(init_rng.get_stream().wrapping_add(1_000));
        let mut nets = xavier_init(nets, init_rng);
        nets.actor = nets.actor.with_link_bias().frozen_unless(CommFlags {
            hard: cfg.hccl.hard_attention,
            soft: cfg.hccl.soft_attention,
            renormalise: cfg.hccl.renormalise_messages,
        });
        // Target networks live on the inner (autodiff-free) device: they are never trained,
        // and their passes on autodiff tensors were recorded op by op (untracked) all the same.
        let target = HcclTargets {
            actor: nets.actor.valid(),
            critic: nets.critic.valid(),
        };
        let mut hccl = Self {
            cfg: cfg.clone(),
            n,
            k,
            a: env.n_actions(),
            od,
            sd,
            l_over_rdet: (sc.world.half_width / sc.uav.detection_range) as f32,
            device: device.clone(),
            acting: nets.valid(),
            acting_pair: None,
            target,
            nets,
            actor_optim: Adam::new(),
            critic_optim: Adam::new(),
            pred_optim: Adam::new(),
            noise,
            partitioner: Partitioner::new(n, k.max(1)),
            updates: 0,
            phase_s: PhaseTimes::default(),
            term_norms: vec![],
        };
        hccl.refresh_acting();
        hccl
    }

    /// The acting copies from the current weights (after an update or a load).
    fn refresh_acting(&mut self) {
        self.acting = self.nets.valid();
        let inner = self.device.clone().inner();
        self.acting_pair = (self.flags().hard && crate::fused::supported(&inner))
            .then(|| PairWeights::of(&self.acting.actor.hard_lstm, self.cfg.hidden));
    }

    fn flags(&self) -> CommFlags {
        CommFlags {
            hard: self.cfg.hccl.hard_attention,
            soft: self.cfg.hccl.soft_attention,
            renormalise: self.cfg.hccl.renormalise_messages,
        }
    }

    /// Cumulative seconds spent in each update phase ([`PHASES`]).
    pub fn phase_seconds(&self) -> [f64; 5] {
        self.phase_s.as_array()
    }

    /// The policy inputs from the predictor `[R, 5K]`: predicted next states (0 if not visible)
    /// and the visibility mask; zeros without opponent reasoning.
    /// The inputs are made on `device`: the training device, or its inner (autodiff-free)
    /// device for a pass of the acting copies that needs no graph.
    fn policy_preds(
        &self,
        predictor: &Predictor,
        obs: &[f32],
        device: &Device,
    ) -> (Tensor<2>, Option<Tensor<3>>) {
        let (n, k, od) = (self.n, self.k, self.od);
        let rows = obs.len() / od;
        if !self.cfg.hccl.opponent_reasoning {
            return (Tensor::zeros([rows, 5 * k], device), None);
        }
        let p = pred_inputs(obs, od, n, k);
        let pred = predictor.forward(&p, n, k, device);
        let mask = tensor2(&p.target_mask, rows, k, device);
        let flat = Tensor::cat(vec![pred.clone().detach().reshape([rows, 4 * k]), mask], 1);
        (flat, Some(pred))
    }

    /// Action logits of one joint observation `[N, od]` with comm `[N, N]`; `noise_seed`
    /// `Some` draws the stochastic pass (sampled links and cognition) from that seed.
    /// For tests of decentralisation and for rendering.
    pub fn policy_logits(
        &self,
        obs: &[f32],
        comm: &[u8],
        rng: Option<&mut ChaCha8Rng>,
    ) -> Vec<f32> {
        self.policy_pass(obs, comm, rng).0
    }

    /// The acting copies' pass. They hold no autodiff tensors; inputs on the training
    /// (autodiff) device would still record every op of the pass (the same numbers up to
    /// float rounding, ~2× the time), and the cached fused layout saves re-laying the
    /// Bi-LSTM's weights out at every step.
    fn policy_pass(
        &self,
        obs: &[f32],
        comm: &[u8],
        rng: Option<&mut ChaCha8Rng>,
    ) -> (Vec<f32>, ActorOut) {
        let inner = self.device.clone().inner();
        self.policy_pass_on(obs, comm, rng, &inner, self.acting_pair.as_ref())
    }

    /// [`Self::policy_pass`] with the inputs on `d` and the Bi-LSTM's layout `pair` (`None`:
    /// laid out in the pass).
    fn policy_pass_on(
        &self,
        obs: &[f32],
        comm: &[u8],
        rng: Option<&mut ChaCha8Rng>,
        d: &Device,
        pair: Option<&PairWeights>,
    ) -> (Vec<f32>, ActorOut) {
        let (n, od) = (self.n, self.od);
        let x = tensor2(&with_ids(obs, n, n, od), n, od + n, d);
        let c = Tensor::<3>::from_data(
            TensorData::new(comm.iter().map(|&v| v as f32).collect(), [1, n, n]),
            d,
        );
        let (preds, _) = self.policy_preds(&self.acting.predictor, obs, d);
        let noise = rng.map(|rng| ActorNoise::draw(rng, 1, n, self.cfg.hccl.cognition_dim, d));
        let out = self
            .acting
            .actor
            .forward_with(x, c, preds, noise.as_ref(), self.flags(), pair);
        (to_vec(out.logits.clone()), out)
    }

    /// Local cognition means `[N, d_c]` of the deterministic pass (for heat maps).
    pub fn local_cognition(&self, obs: &[f32], comm: &[u8]) -> Vec<f32> {
        to_vec(self.policy_pass(obs, comm, None).1.mu)
    }

    /// Groups `[B, N, N]` (1 = same group) and the labels, from cognition means `[B·N, d_c]`
    /// (or, for the nearest-target ablation, from the positions in the states).
    fn groups(
        &self,
        mu: Tensor<2>,
        state: &[f32],
        b: usize,
        device: &Device,
    ) -> (Tensor<3>, Vec<u8>) {
        let (n, k, sd) = (self.n, self.k, self.sd);
        let labels: Vec<u8> = match self.cfg.hccl.assignment {
            Assignment::Cognition => {
                let mu = to_vec(mu);
                let dc = self.cfg.hccl.cognition_dim;
                (0..b)
                    .flat_map(|bi| {
                        let s = &state[bi * sd..(bi + 1) * sd];
                        let active = (0..k).filter(|&j| s[4 * n + 5 * j] > 0.5).count();
                        self.partitioner.groups(
                            &mu[bi * n * dc..(bi + 1) * n * dc],
                            dc,
                            active.max(1),
                        )
                    })
                    .collect()
            }
            Assignment::Nearest => (0..b)
                .flat_map(|bi| {
                    let s = &state[bi * sd..(bi + 1) * sd];
                    let up: Vec<[f32; 2]> = (0..n).map(|i| [s[4 * i], s[4 * i + 1]]).collect();
                    let tp: Vec<[f32; 2]> = (0..k)
                        .map(|j| [s[4 * n + 5 * j + 1], s[4 * n + 5 * j + 2]])
                        .collect();
                    let act: Vec<bool> = (0..k).map(|j| s[4 * n + 5 * j] > 0.5).collect();
                    let act = if act.iter().any(|&a| a) {
                        act
                    } else {
                        vec![true; k]
                    };
                    nearest_groups(&up, &tp, &act)
                })
                .collect(),
        };
        let mut g = vec![0f32; b * n * n];
        for bi in 0..b {
            for i in 0..n {
                for j in 0..n {
                    if labels[bi * n + i] == labels[bi * n + j] {
                        g[(bi * n + i) * n + j] = 1.0;
                    }
                }
            }
        }
        (
            Tensor::<3>::from_data(TensorData::new(g, [b, n, n]), device),
            labels,
        )
    }

    /// Every agent row judged on the same joint action `[B, 5N]` → `[B·N, 5N]`.
    fn same_joint(&self, joint: Tensor<2>) -> Tensor<2> {
        let b = joint.dims()[0];
        let (n, a) = (self.n, self.a);
        joint
            .reshape([b, 1, a * n])
            .repeat_dim(1, n)
            .reshape([b * n, a * n])
    }

    fn actor_noise(&mut self, b: usize) -> ActorNoise {
        let (n, c) = (self.n, self.cfg.hccl.cognition_dim);
        ActorNoise::draw(&mut self.noise, b, n, c, &self.device)
    }

    /// Group diagnostics: mean smallest and largest group size over the batch.
    fn group_sizes(&self, labels: &[u8], b: usize, m: &mut Metrics) {
        let n = self.n;
        let (mut smin, mut smax) = (0.0, 0.0);
        let mut sizes = vec![0usize; n];
        for bi in 0..b {
            sizes.iter_mut().for_each(|s| *s = 0);
            for i in 0..n {
                sizes[labels[bi * n + i] as usize] += 1;
            }
            let used: Vec<usize> = sizes.iter().copied().filter(|&s| s > 0).collect();
            smin += *used.iter().min().unwrap_or(&0) as f64;
            smax += *used.iter().max().unwrap_or(&0) as f64;
        }
        m.set("diag/group_size_min", smin / b as f64);
        m.set("diag/group_size_max", smax / b as f64);
    }

    /// Tensors shared by the critic and actor losses, and the actor's stochastic pass at t
    /// (its graph is kept for the actor loss after the critic step). Groups at t come from
    /// that pass's cognition means and groups at t+1 from the target actor's deterministic
    /// pass at t+1, which also gives the bootstrap actions `a'`: one actor pass per side.
    fn context(
        &mut self,
        batch: &Batch,
        r_in: &[f32],
        preds: Option<Tensor<2>>,
        m: &mut Metrics,
    ) -> (Ctx, ActorOut) {
        let (b, n, od, sd) = (batch.size, self.n, self.od, self.sd);
        let rows = b * n;
        let d = self.device.clone();
        // Everything on the bootstrap side (t+1) runs on the inner device: no gradient flows
        // there, and autodiff would record each op of those passes regardless.
        let di = d.clone().inner();
        let acting_pred = self.nets.predictor.valid();
        // Predictions at t come from the predictor pass of this update (before its step).
        let preds = preds.unwrap_or_else(|| self.policy_preds(&acting_pred, &batch.obs, &d).0);
        let (preds_next, _) = self.policy_preds(&acting_pred, &batch.next_obs, &di);
        let t3 = |v: &[f32], c: usize, d: &Device| {
            Tensor::<3>::from_data(TensorData::new(v.to_vec(), [b, n, c]), d)
        };
        let x = tensor2(&with_ids(&batch.obs, rows, n, od), rows, od + n, &d);
        let x_next = tensor2(&with_ids(&batch.next_obs, rows, n, od), rows, od + n, &di);
        let comm = t3(&batch.comm, n, &d);
        let comm_next = t3(&batch.next_comm, n, &di);
        let noise = self.actor_noise(b);
        let ao = self.nets.actor.forward(
            x,
            comm.clone(),
            preds.clone().detach(),
            Some(&noise),
            self.flags(),
        );
        let next = self
            .target
            .actor
            .forward(x_next, comm_next, preds_next, None, self.flags());
        let (groups, labels) = self.groups(ao.mu.clone().detach(), &batch.state, b, &d);
        let (groups_next, _) = self.groups(next.mu, &batch.next_state, b, &di);
        self.group_sizes(&labels, b, m);
        let a = self.a;
        let g_next = tensor2(&gumbel_noise(&mut self.noise, rows * a), rows, a, &di);
        let a_next = gumbel_softmax_st(next.logits, g_next, 1.0).reshape([b, a * n]);
        let sign = (self.cfg.hccl.intrinsic_sign * self.cfg.hccl.lambda_in) as f32;
        let r: Vec<f32> = if r_in.is_empty() {
            batch.rewards.clone()
        } else {
            batch
                .rewards
                .iter()
                .zip(r_in)
                .map(|(&re, &ri)| re + sign * ri)
                .collect()
        };
        let ctx = Ctx {
            b,
            obs: t3(&batch.obs, od, &d),
            obs_next: t3(&batch.next_obs, od, &di),
            comm,
            state: tensor2(&batch.state, b, sd, &d),
            state_next: tensor2(&batch.next_state, b, sd, &di),
            actions: tensor2(&one_hot(&batch.actions, a), b, a * n, &d),
            actions_next: a_next,
            groups,
            groups_next,
            rewards: tensor2(&r, b, n, &di),
            discount: tensor2(&batch.discount, b, 1, &di),
        };
        (ctx, ao)
    }

    /// Every loss term on `batch` with the current networks, nothing stepped (for the
    /// gradient-routing tests).
    pub fn loss_terms(&mut self, batch: &Batch) -> LossTerms {
        let mut m = Metrics::default();
        let pred = self.predictor_loss(batch);
        let r_in = pred.as_ref().map(|p| p.1.clone()).unwrap_or_default();
        let preds = pred.as_ref().map(|p| p.2.clone());
        let (ctx, ao) = self.context(batch, &r_in, preds, &mut m);
        let ct = self.critic_terms(&ctx);
        let at = self.actor_terms(&ctx, ao, ct.mu.clone(), ct.logstd.clone());
        LossTerms {
            pred: pred.map(|p| p.0),
            td: ct.td,
            gcd: ct.gcd,
            recon_global: ct.rec,
            prior_global: ct.prior,
            pg: at.pg,
            scd: at.scd,
            tcd: at.tcd,
            recon_local: at.rec,
            prior_local: at.prior,
        }
    }

    /// The norm over the actor's parameters of each actor-loss term's gradient, weighted as
    /// in the actor loss: `diag/grad_actor_{pg,scd,tcd,rec,prior}` (issue 9, part 5: how much
    /// of the clipped actor gradient is the policy gradient). Each term comes from its own
    /// pass on `batch` with the current networks (burn keeps no graph for a second
    /// backward), and the noise stream is put back, so the update that follows is the one
    /// it would have been without this.
    pub fn actor_term_grad_norms(&mut self, batch: &Batch) -> Vec<(&'static str, f64)> {
        let saved = self.noise.clone();
        let h = &self.cfg.hccl;
        let terms: [(&'static str, f64, PickTerm); 5] = [
            ("diag/grad_actor_pg", 1.0, |t| t.pg),
            ("diag/grad_actor_scd", h.lambda_scd, |t| t.scd),
            ("diag/grad_actor_tcd", h.lambda_tcd, |t| t.tcd),
            ("diag/grad_actor_rec", h.lambda_rec, |t| t.recon_local),
            ("diag/grad_actor_prior", h.lambda_prior, |t| t.prior_local),
        ];
        let mut out = Vec::with_capacity(terms.len());
        for (name, weight, pick) in terms {
            self.noise = saved.clone();
            let loss = pick(self.loss_terms(batch)).mul_scalar(weight);
            let mut grads = GradientsParams::from_grads(loss.backward(), &self.nets.actor);
            out.push((
                name,
                clip_grad_norm(&self.nets.actor, &mut grads, f64::INFINITY),
            ));
        }
        self.noise = saved;
        out
    }

    /// One HCCL update (spec §4.4); returns its metrics.
    pub fn update(&mut self, batch: &Batch) -> Metrics {
        let (b, n, dc) = (batch.size, self.n, self.cfg.hccl.cognition_dim);
        let d = self.device.clone();
        let mut m = Metrics::default();
        let every = self.cfg.hccl.grad_terms_every as u64;
        if every > 0 && self.updates.is_multiple_of(every) {
            self.term_norms = self.actor_term_grad_norms(batch);
        }
        for &(name, v) in &self.term_norms {
            m.set(name, v);
        }
        // 1. Predictor φ (its error before the step is the intrinsic signal).
        let t = Instant::now();
        let mut r_in = vec![];
        let mut preds = None;
        if let Some((loss, ri, policy_input)) = self.predictor_loss(batch) {
            preds = Some(policy_input);
            m.set("losses/pred", loss.clone().into_scalar::<f32>() as f64);
            m.set(
                "diag/intrinsic",
                ri.iter().map(|&x| x as f64).sum::<f64>() / ri.len().max(1) as f64,
            );
            self.pred_optim.minimise(
                &mut self.nets.predictor,
                loss,
                self.cfg.lr,
                self.cfg.grad_clip,
            );
            r_in = ri;
        }
        self.phase_s.predictor += t.elapsed().as_secs_f64();
        // 0. Groups and the shared tensors.
        let t = Instant::now();
        let (ctx, ao) = self.context(batch, &r_in, preds, &mut m);
        self.phase_s.passes += t.elapsed().as_secs_f64();
        // 2.–3. Critic: TD on r = R_ex ± λ_in R_in, GCD, global reconstruction.
        let t = Instant::now();
        let ct = self.critic_terms(&ctx);
        let critic_loss = ct.td.clone()
            + ct.gcd.clone().mul_scalar(self.cfg.hccl.lambda_gcd)
            + ct.rec.clone().mul_scalar(self.cfg.hccl.lambda_rec)
            + ct.prior.clone().mul_scalar(self.cfg.hccl.lambda_prior);
        m.set(
            "losses/prior_global",
            ct.prior.clone().into_scalar::<f32>() as f64,
        );
        m.set("losses/td", ct.td.clone().into_scalar::<f32>() as f64);
        m.set("losses/gcd", ct.gcd.clone().into_scalar::<f32>() as f64);
        m.set(
            "losses/recon_global",
            ct.rec.clone().into_scalar::<f32>() as f64,
        );
        m.set(
            "diag/q_taken",
            ct.q.clone().detach().mean().into_scalar::<f32>() as f64,
        );
        m.set(
            "diag/sigma_global",
            ct.logstd.clone().detach().exp().mean().into_scalar::<f32>() as f64,
        );
        let (global_mu, global_logstd) = (ct.mu.clone().detach(), ct.logstd.clone().detach());
        let critic_norm = self.critic_optim.minimise(
            &mut self.nets.critic,
            critic_loss,
            self.cfg.lr,
            self.cfg.grad_clip,
        );
        m.set("diag/grad_norm", critic_norm);
        self.phase_s.critic += t.elapsed().as_secs_f64();
        // 4. Actor, through the updated critic.
        let t = Instant::now();
        let at = self.actor_terms(&ctx, ao, global_mu, global_logstd);
        let actor_loss = at.pg.clone()
            + at.scd.clone().mul_scalar(self.cfg.hccl.lambda_scd)
            + at.tcd.clone().mul_scalar(self.cfg.hccl.lambda_tcd)
            + at.rec.clone().mul_scalar(self.cfg.hccl.lambda_rec)
            + at.prior.clone().mul_scalar(self.cfg.hccl.lambda_prior)
            + at.reg.clone();
        m.set(
            "losses/prior_local",
            at.prior.clone().into_scalar::<f32>() as f64,
        );
        m.set("losses/actor", at.pg.clone().into_scalar::<f32>() as f64);
        m.set("losses/scd", at.scd.clone().into_scalar::<f32>() as f64);
        m.set("losses/tcd", at.tcd.clone().into_scalar::<f32>() as f64);
        m.set(
            "losses/recon_local",
            at.rec.clone().into_scalar::<f32>() as f64,
        );
        // Diagnostics of the communication and the cognition (spec §4.9).
        let c_off = off_diagonal(ctx.comm.clone(), &others(n, &d).1);
        let n_links: f32 = c_off.clone().sum().into_scalar();
        if n_links > 0.0 {
            let on: f32 = at.out.links.clone().detach().sum().into_scalar();
            m.set("diag/hard_links_on", (on / n_links) as f64);
            let w = at.out.soft.clone().detach();
            let ent: f32 = (w.clone() * w.clamp_min(1e-12).log())
                .neg()
                .sum()
                .into_scalar();
            let rows_with_link: f32 = c_off
                .sum_dim(2)
                .greater_elem(0.5)
                .float()
                .sum()
                .into_scalar();
            m.set("diag/soft_entropy", (ent / rows_with_link.max(1.0)) as f64);
        }
        let mu3: Tensor<3> = at.out.mu.clone().detach().reshape([b, n, dc]);
        let spread: f32 = mu3.var(1).sqrt().mean().into_scalar();
        m.set("diag/cognition_spread", spread as f64);
        m.set(
            "diag/sigma_local",
            at.out
                .logstd
                .clone()
                .detach()
                .exp()
                .mean()
                .into_scalar::<f32>() as f64,
        );
        let actor_norm = self.actor_optim.minimise(
            &mut self.nets.actor,
            actor_loss,
            self.cfg.lr,
            self.cfg.grad_clip,
        );
        m.set("diag/actor_grad_norm", actor_norm);
        self.phase_s.actor += t.elapsed().as_secs_f64();
        // 5. Polyak targets.
        let t = Instant::now();
        self.target.actor = soft_update(
            self.target.actor.clone(),
            &self.nets.actor,
            self.cfg.maddpg.tau,
        );
        self.target.critic = soft_update(
            self.target.critic.clone(),
            &self.nets.critic,
            self.cfg.maddpg.tau,
        );
        self.refresh_acting();
        self.updates += 1;
        self.phase_s.targets += t.elapsed().as_secs_f64();
        m
    }

    /// The networks (tests and checkpoints).
    pub fn nets(&self) -> &HcclNets {
        &self.nets
    }
}
