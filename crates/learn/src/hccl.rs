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
use burn::nn::{
    BiLstm, BiLstmConfig, GateController, Linear, LinearConfig, Lstm, LstmConfig, LstmState,
};
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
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
    clip_grad_norm, gumbel_noise, gumbel_softmax_st, one_hot, soft_update, tensor2, to_vec,
    with_ids, xavier_init, Mlp,
};
use crate::partition::{nearest_groups, Partitioner};
use crate::persist::{load_learner_checkpoint, load_module, save_learner_checkpoint, save_module};
use crate::replay::Batch;
use crate::Device;

const A: usize = roundup_env::N_ACTIONS;

/// Which parts of the communication are on (ablation switches).
#[derive(Debug, Clone, Copy)]
pub struct CommFlags {
    /// Bi-LSTM hard attention (false: `W_h = c_ij`).
    pub hard: bool,
    /// Soft attention (false: uniform weights over the kept links).
    pub soft: bool,
}

/// Indices `j ≠ i` in index order for every i, flattened `[N·(N−1)]`, and the matching
/// flattened pair indices `i·N + j`.
fn others(n: usize, device: &Device) -> (Tensor<1, Int>, Tensor<1, Int>) {
    let mut js = Vec::with_capacity(n * (n - 1));
    let mut pairs = Vec::with_capacity(n * (n - 1));
    for i in 0..n {
        for j in (0..n).filter(|&j| j != i) {
            js.push(j as i64);
            pairs.push((i * n + j) as i64);
        }
    }
    let m = js.len();
    (
        Tensor::<1, Int>::from_data(TensorData::new(js, [m]), device),
        Tensor::<1, Int>::from_data(TensorData::new(pairs, [m]), device),
    )
}

/// `[B, N, F]` → `[B, N, N−1, F]`: for each i, the rows j ≠ i.
fn gather_others(t: Tensor<3>, js: &Tensor<1, Int>) -> Tensor<4> {
    let [b, n, f] = t.dims();
    t.select(1, js.clone()).reshape([b, n, n - 1, f])
}

/// `[B, N, N]` → `[B, N, N−1]`: the off-diagonal entries, row by row.
fn off_diagonal(t: Tensor<3>, pairs: &Tensor<1, Int>) -> Tensor<3> {
    let [b, n, _] = t.dims();
    t.reshape([b, n * n])
        .select(1, pairs.clone())
        .reshape([b, n, n - 1])
}

/// `tanh(x) = 2σ(2x) − 1`: burn-flex evaluates `tanh` with libm's scalar `tanhf` (via
/// `expm1f`), which profiling showed to be a third of the Bi-LSTM step; `σ` costs one `expf`.
fn tanh_via_sigmoid<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    sigmoid(x.mul_scalar(2.0)).mul_scalar(2.0).sub_scalar(1.0)
}

/// Both directions' LSTM weights fused for [`pair_bilstm`]. Columns come in 8 blocks of width
/// L: gate k (burn's order: input, forget, output, cell) × direction (forward, reverse), so a
/// gate of both directions is one contiguous `[R, 2L]` slice lined up with the joint state
/// `[h_fwd | h_rev]`. The cell blocks are scaled by 2 so that their `tanh` is `2σ(2z) − 1`
/// and all four gates share one `σ`.
struct FusedBiLstm {
    /// Projection of the agent's own half `h_i` of the pair, both directions `[H, 8L]`.
    own: Tensor<2>,
    /// Projection of the partner half `h_j`, forward blocks only (reverse blocks 0) `[H, 8L]`.
    partner_fwd: Tensor<2>,
    /// The same for the reverse blocks `[H, 8L]`.
    partner_rev: Tensor<2>,
    /// Block-diagonal recurrent weights `[2L, 8L]` (the forward state feeds forward blocks).
    hidden: Tensor<2>,
    /// Input plus hidden biases `[8L]`.
    bias: Tensor<1>,
}

/// One direction's gates in burn's order: input, forget, output, cell.
fn gate_list(l: &Lstm) -> [GateController; 4] {
    let forget = l
        .forget_gate
        .clone()
        .expect("the hard-attention LSTM has a forget gate");
    [
        l.input_gate.clone(),
        forget,
        l.output_gate.clone(),
        l.cell_gate.clone(),
    ]
}

fn fused_bilstm(lstm: &BiLstm, hd: usize, cell_scale: f64) -> FusedBiLstm {
    let (fw, rv) = (gate_list(&lstm.forward), gate_list(&lstm.reverse));
    let l = fw[0].hidden_transform.weight.dims()[1];
    let device = fw[0].hidden_transform.weight.device();
    let scale = |k: usize| if k == 3 { cell_scale } else { 1.0 };
    let bias = |lin: &Linear| {
        lin.bias
            .as_ref()
            .map(|b| b.val())
            .unwrap_or_else(|| Tensor::zeros([l], &device))
    };
    let (mut own, mut pf, mut pr, mut hf, mut hr, mut bs) =
        (vec![], vec![], vec![], vec![], vec![], vec![]);
    let zeros_h = Tensor::<2>::zeros([hd, l], &device);
    let zeros_l = Tensor::<2>::zeros([l, l], &device);
    for k in 0..4 {
        let s = scale(k);
        let (f, r) = (&fw[k], &rv[k]);
        let (wf, wr) = (
            f.input_transform.weight.val().mul_scalar(s),
            r.input_transform.weight.val().mul_scalar(s),
        );
        own.push(wf.clone().slice(s![0..hd, ..]));
        own.push(wr.clone().slice(s![0..hd, ..]));
        pf.push(wf.slice(s![hd..2 * hd, ..]));
        pf.push(zeros_h.clone());
        pr.push(zeros_h.clone());
        pr.push(wr.slice(s![hd..2 * hd, ..]));
        hf.push(f.hidden_transform.weight.val().mul_scalar(s));
        hf.push(zeros_l.clone());
        hr.push(zeros_l.clone());
        hr.push(r.hidden_transform.weight.val().mul_scalar(s));
        bs.push((bias(&f.input_transform) + bias(&f.hidden_transform)).mul_scalar(s));
        bs.push((bias(&r.input_transform) + bias(&r.hidden_transform)).mul_scalar(s));
    }
    FusedBiLstm {
        own: Tensor::cat(own, 1),
        partner_fwd: Tensor::cat(pf, 1),
        partner_rev: Tensor::cat(pr, 1),
        hidden: Tensor::cat(vec![Tensor::cat(hf, 1), Tensor::cat(hr, 1)], 0),
        bias: Tensor::cat(bs, 0),
    }
}

/// The hard-attention Bi-LSTM over the pair sequences of every agent: for agent i the
/// sequence is `[h_i; c_ij·h_j]`, j ≠ i in index order. `h` is `[B, N, H]`, `links`
/// `[B, N, N−1]` (constant: no gradient flows into it); returns `[B·N, N−1, 2L]` (forward
/// and reverse halves), what burn's `BiLstm::forward` gives on the explicit pairs.
///
/// Built for burn-flex, where every tensor op costs a dispatch and an allocation (profiled,
/// `results/bench_update.md`): the input projection is done once per agent, not per pair;
/// the two directions run as one recurrence (block-diagonal recurrent weights, a joint state
/// `[h_fwd | h_rev]`), halving the op count; each step gathers its partners' projections with
/// a small `select` instead of slicing a `[R, T, 4L]` tensor, whose backward would write a
/// full-size zero tensor per step.
pub fn pair_bilstm(lstm: &BiLstm, h: Tensor<3>, links: Tensor<3>) -> Tensor<3> {
    if crate::fused::supported(&h.device()) {
        return pair_bilstm_fused(lstm, h, links);
    }
    pair_bilstm_composed(lstm, h, links)
}

/// [`pair_bilstm`] with the recurrence in one fused operation ([`crate::fused`], burn-flex):
/// the pre-activations of all steps are gathered in one `select` per direction.
fn pair_bilstm_fused(lstm: &BiLstm, h: Tensor<3>, links: Tensor<3>) -> Tensor<3> {
    let [b, n, hd] = h.dims();
    let t_len = n - 1;
    let device = h.device();
    // The weights in the kernel's layout (direction-major, then gate), in few ops: each op
    // is a node of the autodiff graph.
    let (fw, rv) = (gate_list(&lstm.forward), gate_list(&lstm.reverse));
    let l = fw[0].hidden_transform.weight.dims()[1];
    let eight_l = 8 * l;
    let both = |f: &dyn Fn(&GateController) -> Tensor<2>| -> Vec<Tensor<2>> {
        fw.iter().chain(rv.iter()).map(f).collect()
    };
    let input = Tensor::cat(both(&|g| g.input_transform.weight.val()), 1); // [2H, 8L]
    let proj = Tensor::cat(
        vec![
            input.clone().slice(s![0..hd, ..]),
            input.slice(s![hd..2 * hd, ..]),
        ],
        1,
    ); // [H, 16L]: own half, partner half
    let recurrent = |gates: &[GateController; 4]| {
        Tensor::cat(
            gates
                .iter()
                .map(|g| g.hidden_transform.weight.val())
                .collect(),
            1,
        )
    };
    let hidden = Tensor::cat(vec![recurrent(&fw), recurrent(&rv)], 0); // [2L, 4L]
    let bias_of = |lin: &Linear| -> Tensor<2> {
        lin.bias
            .as_ref()
            .map(|b| b.val())
            .unwrap_or_else(|| Tensor::zeros([l], &device))
            .reshape([1, l])
    };
    let bias = Tensor::cat(both(&|g| bias_of(&g.input_transform)), 1)
        + Tensor::cat(both(&|g| bias_of(&g.hidden_transform)), 1);
    let bias = Tensor::cat(vec![bias, Tensor::zeros([1, eight_l], &device)], 1);
    let p: Tensor<3> = (h.reshape([b * n, hd]).matmul(proj) + bias).reshape([b, n, 2 * eight_l]);
    crate::fused::pair_bilstm_scan(p, links, hidden).reshape([b * n, t_len, 2 * l])
}

/// [`pair_bilstm`] composed of burn ops (any backend; the reference for the fused kernel).
pub fn pair_bilstm_composed(lstm: &BiLstm, h: Tensor<3>, links: Tensor<3>) -> Tensor<3> {
    let [b, n, hd] = h.dims();
    let t_len = n - 1;
    let device = h.device();
    let w = fused_bilstm(lstm, hd, 2.0);
    let eight_l = w.hidden.dims()[1];
    let two_l = eight_l / 4;
    let flat: Tensor<2> = h.reshape([b * n, hd]);
    let own = flat.clone().matmul(w.own) + w.bias.reshape([1, eight_l]);
    let partner_fwd: Tensor<3> = flat.clone().matmul(w.partner_fwd).reshape([b, n, eight_l]);
    let partner_rev: Tensor<3> = flat.matmul(w.partner_rev).reshape([b, n, eight_l]);
    // Step t's partner of agent i: j = t-th index ≠ i (forward), (T−1−t)-th (reverse).
    let partner = |s: usize| -> Tensor<1, Int> {
        let js: Vec<i64> = (0..n)
            .map(|i| (if s < i { s } else { s + 1 }) as i64)
            .collect();
        Tensor::from_data(TensorData::new(js, [n]), &device)
    };
    let link = |s: usize| -> Tensor<3> { links.clone().slice(s![.., .., s..s + 1]) };
    let mut hcat: Option<Tensor<2>> = None;
    let mut c: Option<Tensor<2>> = None;
    let mut states = Vec::with_capacity(t_len);
    for t in 0..t_len {
        let r = t_len - 1 - t;
        let x: Tensor<3> = partner_fwd.clone().select(1, partner(t)) * link(t)
            + partner_rev.clone().select(1, partner(r)) * link(r);
        let mut z = own.clone() + x.reshape([b * n, eight_l]);
        if let Some(hp) = &hcat {
            z = z + hp.clone().matmul(w.hidden.clone());
        }
        let gates = sigmoid(z);
        let i = gates.clone().slice(s![.., 0..two_l]);
        let o = gates.clone().slice(s![.., 2 * two_l..3 * two_l]);
        let g = gates
            .clone()
            .slice(s![.., 3 * two_l..4 * two_l])
            .mul_scalar(2.0)
            .sub_scalar(1.0);
        let cn = match c {
            Some(cp) => gates.slice(s![.., two_l..2 * two_l]) * cp + i * g,
            None => i * g,
        };
        let hn = o * tanh_via_sigmoid(cn.clone());
        states.push(hn.clone());
        hcat = Some(hn);
        c = Some(cn);
    }
    // Position p: the forward half of step p and the reverse half of step T−1−p.
    let l = two_l / 2;
    let half: Vec<f32> = (0..two_l).map(|k| (k < l) as u8 as f32).collect();
    let fwd_mask =
        Tensor::<1>::from_data(TensorData::new(half, [two_l]), &device).reshape([1, 1, two_l]);
    let rev_mask = fwd_mask.clone().neg().add_scalar(1.0);
    let by_step: Tensor<3> = Tensor::stack(states.clone(), 1);
    let reversed: Tensor<3> = Tensor::stack(states.into_iter().rev().collect(), 1);
    by_step * fwd_mask + reversed * rev_mask
}

/// The actor θ (shared by the UAVs, agent id in the input).
#[derive(Module, Debug)]
pub struct HcclActor {
    encoder: Linear,
    hard_lstm: BiLstm,
    hard_head: Linear,
    query: Linear,
    key: Linear,
    value: Linear,
    cog_in: Linear,
    cog_mu: Linear,
    cog_logstd: Linear,
    cog_decoder: Mlp,
    policy: Mlp,
}

/// Noise of one stochastic actor pass.
pub struct ActorNoise {
    /// Gumbel noise of the hard-attention logits `[B, N, N−1, 2]`.
    pub hard: Tensor<4>,
    /// Standard normal ε of the local cognition `[B·N, d_c]`.
    pub cognition: Tensor<2>,
}

/// What an actor pass returns.
pub struct ActorOut {
    /// Action logits `[B·N, 5]`.
    pub logits: Tensor<2>,
    /// Local cognition mean `[B·N, d_c]`.
    pub mu: Tensor<2>,
    /// Local cognition log σ `[B·N, d_c]` (clipped to [−5, 2]).
    pub logstd: Tensor<2>,
    /// Observation reconstruction from C^L `[B·N, obs_dim]`.
    pub recon: Tensor<2>,
    /// Kept links `W_h` `[B, N, N−1]` (0/1).
    pub links: Tensor<3>,
    /// Soft-attention weights `W_s` `[B, N, N−1]` (rows without links are 0).
    pub soft: Tensor<3>,
}

impl HcclActor {
    /// An actor for `n` UAVs with observations of `od` entries and `k` targets.
    pub fn new(cfg: &TrainConfig, n: usize, od: usize, k: usize, device: &Device) -> Self {
        let (h, att, lh, c) = (
            cfg.hidden,
            cfg.hccl_attention_dim,
            cfg.hccl_lstm_hidden,
            cfg.hccl_cognition_dim,
        );
        let lin = |i: usize, o: usize| LinearConfig::new(i, o).init(device);
        let nobias = |i: usize, o: usize| LinearConfig::new(i, o).with_bias(false).init(device);
        Self {
            encoder: lin(od + n, h),
            hard_lstm: BiLstmConfig::new(2 * h, lh, true).init(device),
            hard_head: lin(2 * lh, 2),
            query: nobias(h, att),
            key: nobias(h, att),
            value: lin(h, att),
            cog_in: lin(h + att, h),
            cog_mu: lin(h, c),
            cog_logstd: lin(h, c),
            cog_decoder: Mlp::new(&[c, h, od], device),
            policy: Mlp::new(&[h + att + c + 5 * k, h, A], device),
        }
    }

    /// A switched-off attention takes no part in any pass (hard: the Bi-LSTM and its head;
    /// soft: query and key): its parameters are frozen. (Left trainable, the optimiser re-created them as autodiff
    /// leaves on every update that no backward ever consumed, and burn's graph cleaner
    /// slowed each update down more and more: 8× after ~75 episodes.)
    fn frozen_unless(mut self, flags: CommFlags) -> Self {
        if !flags.hard {
            self.hard_lstm = self.hard_lstm.no_grad();
            self.hard_head = self.hard_head.no_grad();
        }
        if !flags.soft {
            self.query = self.query.no_grad();
            self.key = self.key.no_grad();
        }
        self
    }

    /// Sets the hard-attention logit bias to [0, +1] so links start mostly on (spec A22).
    fn with_link_bias(mut self) -> Self {
        let device = self.hard_head.weight.device();
        self.hard_head.bias = Some(Param::from_tensor(Tensor::<1>::from_data(
            TensorData::new(vec![0.0f32, 1.0], [2]),
            &device,
        )));
        self
    }

    /// The actor pass. `x` is `[B·N, od + N]`, `comm` `[B, N, N]`, `preds` `[B·N, 5K]`;
    /// `noise: None` is the deterministic pass (argmax links, C^L = μ).
    pub fn forward(
        &self,
        x: Tensor<2>,
        comm: Tensor<3>,
        preds: Tensor<2>,
        noise: Option<&ActorNoise>,
        flags: CommFlags,
    ) -> ActorOut {
        let [b, n, _] = comm.dims();
        let device = comm.device();
        let (js, pairs) = others(n, &device);
        let h2: Tensor<2> = relu(self.encoder.forward(x));
        let hd = h2.dims()[1];
        let h: Tensor<3> = h2.clone().reshape([b, n, hd]);
        let c_ij = off_diagonal(comm, &pairs); // [B, N, N−1]
                                               // Hard attention (eqs. 8–9).
        let links = if flags.hard {
            let seq = pair_bilstm(&self.hard_lstm, h.clone(), c_ij.clone());
            let lh2 = seq.dims()[2];
            let logits: Tensor<4> = self
                .hard_head
                .forward(seq.reshape([b * n * (n - 1), lh2]))
                .reshape([b, n, n - 1, 2]);
            let keep: Tensor<3> = match noise {
                Some(z) => gumbel_softmax_st(logits, z.hard.clone(), 1.0)
                    .slice(s![.., .., .., 1..2])
                    .reshape([b, n, n - 1]),
                None => {
                    let d = logits.clone().slice(s![.., .., .., 1..2])
                        - logits.slice(s![.., .., .., 0..1]);
                    d.greater_elem(0.0).float().reshape([b, n, n - 1])
                }
            };
            keep * c_ij.clone()
        } else {
            c_ij.clone()
        };
        // Soft attention (eq. 10) and the message (eq. 11).
        let att = self.query.weight.dims()[1];
        let v: Tensor<3> = relu(self.value.forward(h2.clone())).reshape([b, n, att]);
        let v_others: Tensor<3> = gather_others(v, &js).reshape([b * n, n - 1, att]);
        let weights = if flags.soft {
            let q: Tensor<3> = self.query.forward(h2.clone()).reshape([b, n, att]);
            let kx: Tensor<3> = self.key.forward(h2.clone()).reshape([b, n, att]);
            let scores =
                off_diagonal(q.matmul(kx.swap_dims(1, 2)), &pairs).div_scalar((att as f64).sqrt());
            let e = links.clone() * scores;
            let masked = e.mask_fill(c_ij.clone().lower_equal_elem(0.5), -1.0e9);
            // Rows without any link give a uniform softmax; the mask zeroes them.
            softmax(masked, 2) * c_ij.clone()
        } else {
            // Uniform over the kept links: W_s = 1 / #kept (the product W_h·W_s does the rest).
            c_ij.clone().div(links.clone().sum_dim(2).clamp_min(1.0))
        };
        let w_msg: Tensor<3> = (links.clone() * weights.clone()).reshape([b * n, 1, n - 1]);
        let m: Tensor<2> = w_msg.matmul(v_others).reshape([b * n, att]);
        // Local cognition (eqs. 16–18).
        let z = relu(
            self.cog_in
                .forward(Tensor::cat(vec![h2.clone(), m.clone()], 1)),
        );
        let mu = self.cog_mu.forward(z.clone());
        let logstd = self.cog_logstd.forward(z).clamp(-5.0, 2.0);
        let cog = match noise {
            Some(zn) => mu.clone() + logstd.clone().exp() * zn.cognition.clone(),
            None => mu.clone(),
        };
        let recon = self.cog_decoder.forward(cog.clone());
        let logits = self.policy.forward(Tensor::cat(vec![h2, m, cog, preds], 1));
        ActorOut {
            logits,
            mu,
            logstd,
            recon,
            links,
            soft: weights,
        }
    }
}

/// The centralised critic w with the global (group) cognition.
#[derive(Module, Debug)]
pub struct HcclCritic {
    l1: Linear,
    l2: Linear,
    cog_in: Linear,
    cog_mu: Linear,
    cog_logstd: Linear,
    cog_decoder: Mlp,
    q_head: Mlp,
}

/// What a critic pass returns.
pub struct CriticOut {
    /// `Q_i` `[B·N, 1]`.
    pub q: Tensor<2>,
    /// Global cognition mean `[B·N, d_c]`.
    pub mu: Tensor<2>,
    /// Global cognition log σ `[B·N, d_c]`.
    pub logstd: Tensor<2>,
    /// `[ô_i; â_i]` reconstruction `[B·N, od + 5]`.
    pub recon: Tensor<2>,
    /// Reconstruction target `[o_i; a_i]`.
    pub recon_target: Tensor<2>,
}

impl HcclCritic {
    /// A critic for `n` UAVs, observation `od`, state `sd`.
    pub fn new(cfg: &TrainConfig, n: usize, od: usize, sd: usize, device: &Device) -> Self {
        let (hc, h, c) = (cfg.critic_hidden, cfg.hidden, cfg.hccl_cognition_dim);
        let lin = |i: usize, o: usize| LinearConfig::new(i, o).init(device);
        Self {
            l1: lin(sd + A * n + n, hc),
            l2: lin(hc, hc),
            cog_in: lin(n * od + A * n + 2 * n, h),
            cog_mu: lin(h, c),
            cog_logstd: lin(h, c),
            cog_decoder: Mlp::new(&[c, h, od + A], device),
            q_head: Mlp::new(&[hc + c, h, 1], device),
        }
    }

    /// `Q_i(s, A_i; G)` for every row i: `state` `[B, sd]`, `joint` `[B·N, 5N]` (the joint
    /// action agent i is judged on), `obs` `[B, N, od]`, `groups` `[B, N, N]` (1 = same
    /// group, diagonal 1); `noise: None` uses C^G = μ.
    pub fn forward(
        &self,
        state: Tensor<2>,
        joint: Tensor<2>,
        obs: Tensor<3>,
        groups: Tensor<3>,
        noise: Option<Tensor<2>>,
    ) -> CriticOut {
        let [b, n, od] = obs.dims();
        let device = obs.device();
        let sd = state.dims()[1];
        let rows = b * n;
        let ids: Tensor<2> = Tensor::<2>::eye(n, &device)
            .reshape([1, n, n])
            .repeat_dim(0, b)
            .reshape([rows, n]);
        let s_rows: Tensor<2> = state
            .reshape([b, 1, sd])
            .repeat_dim(1, n)
            .reshape([rows, sd]);
        let e = relu(
            self.l1
                .forward(Tensor::cat(vec![s_rows, joint.clone(), ids.clone()], 1)),
        );
        let e = relu(self.l2.forward(e));
        // G_i = [g_ij o_j …, g_ij a_j …, g_i·, id_i] (eq. 19, 23).
        let g4: Tensor<4> = groups.clone().reshape([b, n, n, 1]);
        let go: Tensor<2> =
            (g4.clone() * obs.clone().reshape([b, 1, n, od])).reshape([rows, n * od]);
        let joint3: Tensor<4> = joint.reshape([b, n, n, A]);
        let ga: Tensor<2> = (joint3.clone() * g4).reshape([rows, n * A]);
        let gi: Tensor<2> = groups.reshape([rows, n]);
        let zg = relu(self.cog_in.forward(Tensor::cat(vec![go, ga, gi, ids], 1)));
        let mu = self.cog_mu.forward(zg.clone());
        let logstd = self.cog_logstd.forward(zg).clamp(-5.0, 2.0);
        let cog = match noise {
            Some(eps) => mu.clone() + logstd.clone().exp() * eps,
            None => mu.clone(),
        };
        let recon = self.cog_decoder.forward(cog.clone());
        let eye: Tensor<4> = Tensor::<2>::eye(n, &device).reshape([1, n, n, 1]);
        let own_action: Tensor<2> = (joint3 * eye).sum_dim(2).reshape([rows, A]);
        let recon_target = Tensor::cat(vec![obs.reshape([rows, od]), own_action], 1).detach();
        let q = self.q_head.forward(Tensor::cat(vec![e, cog], 1));
        CriticOut {
            q,
            mu,
            logstd,
            recon,
            recon_target,
        }
    }
}

/// The opponent predictor φ (graph attention + LSTM over visible targets + head).
#[derive(Module, Debug)]
pub struct Predictor {
    uav_embed: Linear,
    target_embed: Linear,
    w: Linear,
    att_dst: Linear,
    att_src: Linear,
    lstm: Lstm,
    head: Mlp,
}

/// The predictor's inputs for `R` agent rows, built from observations alone.
#[derive(Debug, Clone, Default)]
pub struct PredInputs {
    /// `[R, N, 4]`: self `[0, 0, v/vmax]`, then the other UAVs `[Δp/R_comm, v_j/vmax]` (0 if
    /// out of range).
    pub uav_nodes: Vec<f32>,
    /// `[R, N]`: 1 for self and in-range UAVs.
    pub uav_mask: Vec<f32>,
    /// `[R, K, 4]`: `x^tar = [Δp/R_det, v/vmax_t]` (0 if not visible).
    pub target_nodes: Vec<f32>,
    /// `[R, K]`: 1 where visible.
    pub target_mask: Vec<f32>,
}

/// Builds [`PredInputs`] from observation rows `[R, od]` of the roundup layout (spec §4.2).
pub fn pred_inputs(obs: &[f32], od: usize, n: usize, k: usize) -> PredInputs {
    let rows = obs.len() / od;
    let mut p = PredInputs {
        uav_nodes: vec![0.0; rows * n * 4],
        uav_mask: vec![0.0; rows * n],
        target_nodes: vec![0.0; rows * k * 4],
        target_mask: vec![0.0; rows * k],
    };
    let tb = 4 + 5 * (n - 1);
    for r in 0..rows {
        let o = &obs[r * od..(r + 1) * od];
        let u = &mut p.uav_nodes[r * n * 4..(r + 1) * n * 4];
        u[2] = o[2];
        u[3] = o[3];
        p.uav_mask[r * n] = 1.0;
        for sl in 0..n - 1 {
            let b = 4 + 5 * sl;
            if o[b] > 0.5 {
                let dst = &mut u[(sl + 1) * 4..(sl + 2) * 4];
                dst[0] = o[b + 1];
                dst[1] = o[b + 2];
                // The observation holds (v_j − v_i)/(2 vmax); the node wants v_j/vmax.
                dst[2] = 2.0 * o[b + 3] + o[2];
                dst[3] = 2.0 * o[b + 4] + o[3];
                p.uav_mask[r * n + sl + 1] = 1.0;
            }
        }
        for j in 0..k {
            let b = tb + 5 * j;
            if o[b] > 0.5 {
                p.target_nodes[(r * k + j) * 4..(r * k + j + 1) * 4]
                    .copy_from_slice(&o[b + 1..b + 5]);
                p.target_mask[r * k + j] = 1.0;
            }
        }
    }
    p
}

impl Predictor {
    /// A predictor of width `g`.
    pub fn new(g: usize, device: &Device) -> Self {
        let nobias = |i: usize, o: usize| LinearConfig::new(i, o).with_bias(false).init(device);
        Self {
            uav_embed: LinearConfig::new(4, g).init(device),
            target_embed: LinearConfig::new(4, g).init(device),
            w: nobias(g, g),
            att_dst: nobias(g, 1),
            att_src: nobias(g, 1),
            lstm: LstmConfig::new(g, g, true).init(device),
            head: Mlp::new(&[g + 4, g, 4], device),
        }
    }

    /// Predicted next `[Δp/R_det, v/vmax_t]` of every target `[R, K, 4]` (0 where not visible).
    pub fn forward(&self, p: &PredInputs, n: usize, k: usize, device: &Device) -> Tensor<3> {
        let rows = p.uav_mask.len() / n;
        let t3 = |v: &[f32], a: usize, c: usize| {
            Tensor::<3>::from_data(TensorData::new(v.to_vec(), [rows, a, c]), device)
        };
        let uav = t3(&p.uav_nodes, n, 4);
        let tar = t3(&p.target_nodes, k, 4);
        let tmask: Tensor<3> = t3(&p.target_mask, k, 1);
        let mask: Tensor<3> = Tensor::cat(vec![t3(&p.uav_mask, 1, n), t3(&p.target_mask, 1, k)], 2); // [R,1,N+K]
        let g = self.w.weight.dims()[0];
        let hu = relu(self.uav_embed.forward(uav.reshape([rows * n, 4]))).reshape([rows, n, g]);
        let ht = relu(
            self.target_embed
                .forward(tar.clone().reshape([rows * k, 4])),
        )
        .reshape([rows, k, g]);
        let all: Tensor<3> = Tensor::cat(vec![hu, ht], 1); // [R, N+K, G]
        let wh: Tensor<3> =
            self.w
                .forward(all.reshape([rows * (n + k), g]))
                .reshape([rows, n + k, g]);
        let wt: Tensor<3> = wh.clone().slice(s![.., n..n + k, ..]);
        let dst: Tensor<3> = self
            .att_dst
            .forward(wt.reshape([rows * k, g]))
            .reshape([rows, k, 1]);
        let src: Tensor<3> = self
            .att_src
            .forward(wh.clone().reshape([rows * (n + k), g]))
            .reshape([rows, 1, n + k]);
        let e = leaky_relu(dst + src, 0.2).mask_fill(mask.lower_equal_elem(0.5), -1.0e9);
        let alpha = softmax(e, 2); // [R, K, N+K]; self is always a candidate
        let hk = elu(alpha.matmul(wh), 1.0); // [R, K, G] (eq. 31, corrected as GAT)
                                             // LSTM over the visible targets in index order: an invisible target leaves the state.
        let mut state = LstmState::new(
            Tensor::<2>::zeros([rows, g], device),
            Tensor::<2>::zeros([rows, g], device),
        );
        let mut outs = vec![];
        for j in 0..k {
            let x: Tensor<3> = hk.clone().slice(s![.., j..j + 1, ..]);
            let (out, next) = self.lstm.forward(x, Some(state.clone()));
            let m: Tensor<2> = tmask.clone().slice(s![.., j..j + 1, ..]).reshape([rows, 1]);
            let keep = m.clone().neg().add_scalar(1.0);
            state = LstmState::new(
                next.cell * m.clone() + state.cell * keep.clone(),
                next.hidden * m + state.hidden * keep,
            );
            outs.push(out.reshape([rows, g]));
        }
        let gj: Tensor<3> = Tensor::stack(outs, 1); // [R, K, G]
        let delta = self
            .head
            .forward(Tensor::cat(vec![gj, tar.clone()], 2).reshape([rows * k, g + 4]))
            .reshape([rows, k, 4]);
        (tar + delta) * tmask
    }
}

/// Labels of the predictor for batch rows (b, i): `[(p_j' − p_i)/R_det, v_j'/vmax_t]` from the
/// global states at t and t+1 (layout of spec §4.2), `[B·N, K, 4]`.
pub fn pred_labels(
    state: &[f32],
    next_state: &[f32],
    sd: usize,
    n: usize,
    k: usize,
    l_over_rdet: f32,
) -> Vec<f32> {
    let b = state.len() / sd;
    let mut out = vec![0.0; b * n * k * 4];
    for bi in 0..b {
        let s = &state[bi * sd..(bi + 1) * sd];
        let s1 = &next_state[bi * sd..(bi + 1) * sd];
        for i in 0..n {
            for j in 0..k {
                let t = 4 * n + 5 * j;
                let o = &mut out[((bi * n + i) * k + j) * 4..((bi * n + i) * k + j + 1) * 4];
                o[0] = (s1[t + 1] - s[4 * i]) * l_over_rdet;
                o[1] = (s1[t + 2] - s[4 * i + 1]) * l_over_rdet;
                o[2] = s1[t + 3];
                o[3] = s1[t + 4];
            }
        }
    }
    out
}

/// Pairwise Gaussian KL `[B, N, N]`: entry (i, j) = KL(q_i ‖ q_j), summed over the latent.
fn pairwise_kl(mu: Tensor<2>, logstd: Tensor<2>, b: usize, n: usize) -> Tensor<3> {
    let c = mu.dims()[1];
    let m1: Tensor<4> = mu.clone().reshape([b, n, 1, c]);
    let m2: Tensor<4> = mu.reshape([b, 1, n, c]);
    let l1: Tensor<4> = logstd.clone().reshape([b, n, 1, c]);
    let l2: Tensor<4> = logstd.reshape([b, 1, n, c]);
    let var1 = l1.clone().mul_scalar(2.0).exp();
    let var2 = l2.clone().mul_scalar(2.0).exp();
    let kl = l2 - l1 + (var1 + (m1 - m2).powf_scalar(2.0)).div(var2.mul_scalar(2.0)) - 0.5;
    kl.sum_dim(3).reshape([b, n, n])
}

/// `KL(N(μ, σ²) ‖ N(0, I))` summed over the latent, averaged over rows: the VAE prior term
/// that keeps σ from collapsing (without it σ^G fell to 0.02 and SCD, divided by σ^G², grew to
/// 1e4 and drowned the policy gradient; see docs/hccl.md).
fn prior_kl(mu: Tensor<2>, logstd: Tensor<2>) -> Tensor<1> {
    let var = logstd.clone().mul_scalar(2.0).exp();
    ((mu.powf_scalar(2.0) + var).mul_scalar(0.5) - logstd - 0.5)
        .sum_dim(1)
        .mean()
}

/// Mean over rows (b, i) of the masked average `Σ_j w_ij KL_ij / Σ_j w_ij` (0 where a row has
/// no weight): GCD with `w` = same group, TCD with `w` = same group and linked.
fn masked_mean_kl(kl: Tensor<3>, weights: Tensor<3>) -> Tensor<1> {
    let count = weights.clone().sum_dim(2).clamp_min(1.0);
    (kl * weights).sum_dim(2).div(count).mean().reshape([1])
}

/// Tensors shared by one update's critic and actor losses.
struct Ctx {
    b: usize,
    obs: Tensor<3>,
    obs_next: Tensor<3>,
    comm: Tensor<3>,
    state: Tensor<2>,
    state_next: Tensor<2>,
    actions: Tensor<2>,
    actions_next: Tensor<2>,
    groups: Tensor<3>,
    groups_next: Tensor<3>,
    rewards: Tensor<2>,
    not_done: Tensor<2>,
}

struct CriticTerms {
    td: Tensor<1>,
    gcd: Tensor<1>,
    rec: Tensor<1>,
    prior: Tensor<1>,
    q: Tensor<2>,
    mu: Tensor<2>,
    logstd: Tensor<2>,
}

struct ActorTerms {
    pg: Tensor<1>,
    scd: Tensor<1>,
    tcd: Tensor<1>,
    rec: Tensor<1>,
    prior: Tensor<1>,
    reg: Tensor<1>,
    out: ActorOut,
}

/// Every loss term of one update (spec §4.4), for the gradient-routing tests.
pub struct LossTerms {
    /// Predictor MSE (None without opponent reasoning).
    pub pred: Option<Tensor<1>>,
    /// Critic TD error.
    pub td: Tensor<1>,
    /// GCD: global-cognition consistency within groups.
    pub gcd: Tensor<1>,
    /// Global cognition reconstruction.
    pub recon_global: Tensor<1>,
    /// Policy-gradient loss `−Q_i`.
    pub pg: Tensor<1>,
    /// SCD: local ‖ sg(global) cognition.
    pub scd: Tensor<1>,
    /// TCD: local cognition consistency among linked same-group agents.
    pub tcd: Tensor<1>,
    /// Local cognition reconstruction.
    pub recon_local: Tensor<1>,
    /// VAE prior KL of the local cognition.
    pub prior_local: Tensor<1>,
    /// VAE prior KL of the global cognition.
    pub prior_global: Tensor<1>,
}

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
    od: usize,
    sd: usize,
    l_over_rdet: f32,
    device: Device,
    nets: HcclNets,
    target: HcclTargets,
    acting: HcclNets,
    actor_optim: ModuleOptimizer,
    critic_optim: ModuleOptimizer,
    pred_optim: ModuleOptimizer,
    noise: ChaCha8Rng,
    partitioner: Partitioner,
    updates: u64,
    /// Cumulative seconds per update phase ([`PHASES`]).
    phase_s: [f64; 5],
}

/// Names of the phases timed by [`Hccl::phase_seconds`].
pub const PHASES: [&str; 5] = [
    "actor+target passes, groups",
    "predictor",
    "critic",
    "actor loss",
    "targets",
];

fn normal_noise(rng: &mut ChaCha8Rng, len: usize) -> Vec<f32> {
    (0..len)
        .map(|_| roundup_env::rng::normal(rng) as f32)
        .collect()
}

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
            actor: HcclActor::new(cfg, n, od, k, device),
            critic: HcclCritic::new(cfg, n, od, sd, device),
            predictor: Predictor::new(cfg.hccl_gat_dim, device),
        };
        let mut noise = init_rng.clone();
        noise.set_stream(init_rng.get_stream().wrapping_add(1_000));
        let mut nets = xavier_init(nets, init_rng);
        nets.actor = nets.actor.with_link_bias().frozen_unless(CommFlags {
            hard: cfg.hard_attention,
            soft: cfg.soft_attention,
        });
        let target = HcclTargets {
            actor: nets.actor.clone(),
            critic: nets.critic.clone(),
        };
        let target = soft_update(target.clone(), &target, 1.0);
        Self {
            cfg: cfg.clone(),
            n,
            k,
            od,
            sd,
            l_over_rdet: (sc.world.half_width / sc.uav.detection_range) as f32,
            device: device.clone(),
            acting: nets.valid(),
            target,
            nets,
            actor_optim: AdamConfig::new().init(),
            critic_optim: AdamConfig::new().init(),
            pred_optim: AdamConfig::new().init(),
            noise,
            partitioner: Partitioner::new(n, k.max(1)),
            updates: 0,
            phase_s: [0.0; 5],
        }
    }

    fn flags(&self) -> CommFlags {
        CommFlags {
            hard: self.cfg.hard_attention,
            soft: self.cfg.soft_attention,
        }
    }

    /// Cumulative seconds spent in each update phase ([`PHASES`]).
    pub fn phase_seconds(&self) -> [f64; 5] {
        self.phase_s
    }

    /// The policy inputs from the predictor `[R, 5K]`: predicted next states (0 if not visible)
    /// and the visibility mask; zeros without opponent reasoning.
    fn policy_preds(&self, predictor: &Predictor, obs: &[f32]) -> (Tensor<2>, Option<Tensor<3>>) {
        let (n, k, od) = (self.n, self.k, self.od);
        let rows = obs.len() / od;
        if !self.cfg.opponent_reasoning {
            return (Tensor::zeros([rows, 5 * k], &self.device), None);
        }
        let p = pred_inputs(obs, od, n, k);
        let pred = predictor.forward(&p, n, k, &self.device);
        let mask = tensor2(&p.target_mask, rows, k, &self.device);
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

    fn policy_pass(
        &self,
        obs: &[f32],
        comm: &[u8],
        rng: Option<&mut ChaCha8Rng>,
    ) -> (Vec<f32>, ActorOut) {
        let (n, od) = (self.n, self.od);
        let d = &self.device;
        let x = tensor2(&with_ids(obs, n, n, od), n, od + n, d);
        let c = Tensor::<3>::from_data(
            TensorData::new(comm.iter().map(|&v| v as f32).collect(), [1, n, n]),
            d,
        );
        let (preds, _) = self.policy_preds(&self.acting.predictor, obs);
        let noise = rng.map(|rng| ActorNoise {
            hard: Tensor::<4>::from_data(
                TensorData::new(gumbel_noise(rng, n * (n - 1) * 2), [1, n, n - 1, 2]),
                d,
            ),
            cognition: tensor2(
                &normal_noise(rng, n * self.cfg.hccl_cognition_dim),
                n,
                self.cfg.hccl_cognition_dim,
                d,
            ),
        });
        let out = self
            .acting
            .actor
            .forward(x, c, preds, noise.as_ref(), self.flags());
        (to_vec(out.logits.clone()), out)
    }

    /// Local cognition means `[N, d_c]` of the deterministic pass (for heat maps).
    pub fn local_cognition(&self, obs: &[f32], comm: &[u8]) -> Vec<f32> {
        to_vec(self.policy_pass(obs, comm, None).1.mu)
    }

    /// Groups `[B, N, N]` (1 = same group) and the labels, from cognition means `[B·N, d_c]`
    /// (or, for the nearest-target ablation, from the positions in the states).
    fn groups(&self, mu: Tensor<2>, state: &[f32], b: usize) -> (Tensor<3>, Vec<u8>) {
        let (n, k, sd) = (self.n, self.k, self.sd);
        let labels: Vec<u8> = match self.cfg.assignment {
            Assignment::Cognition => {
                let mu = to_vec(mu);
                let dc = self.cfg.hccl_cognition_dim;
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
            Tensor::<3>::from_data(TensorData::new(g, [b, n, n]), &self.device),
            labels,
        )
    }

    /// Every agent row judged on the same joint action `[B, 5N]` → `[B·N, 5N]`.
    fn same_joint(&self, joint: Tensor<2>) -> Tensor<2> {
        let b = joint.dims()[0];
        let n = self.n;
        joint
            .reshape([b, 1, A * n])
            .repeat_dim(1, n)
            .reshape([b * n, A * n])
    }

    fn actor_noise(&mut self, b: usize) -> ActorNoise {
        let (n, c, d) = (self.n, self.cfg.hccl_cognition_dim, self.device.clone());
        ActorNoise {
            hard: Tensor::<4>::from_data(
                TensorData::new(
                    gumbel_noise(&mut self.noise, b * n * (n - 1) * 2),
                    [b, n, n - 1, 2],
                ),
                &d,
            ),
            cognition: tensor2(&normal_noise(&mut self.noise, b * n * c), b * n, c, &d),
        }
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

    /// The predictor's loss on `batch` and, from the same pass (so before its step), the
    /// intrinsic signal R_in per agent row (eq. 33–34) and the policy's prediction inputs at
    /// t (as [`Self::policy_preds`], detached). `None` without opponent reasoning.
    fn predictor_loss(&self, batch: &Batch) -> Option<(Tensor<1>, Vec<f32>, Tensor<2>)> {
        if !self.cfg.opponent_reasoning {
            return None;
        }
        let (n, k, od, sd) = (self.n, self.k, self.od, self.sd);
        let rows = batch.size * n;
        let d = &self.device;
        let p = pred_inputs(&batch.obs, od, n, k);
        let pred = self.nets.predictor.forward(&p, n, k, d);
        let labels = Tensor::<3>::from_data(
            TensorData::new(
                pred_labels(&batch.state, &batch.next_state, sd, n, k, self.l_over_rdet),
                [rows, k, 4],
            ),
            d,
        );
        let vis = tensor2(&p.target_mask, rows, k, d);
        let policy_input = Tensor::cat(
            vec![pred.clone().detach().reshape([rows, 4 * k]), vis.clone()],
            1,
        );
        let err: Tensor<2> = ((pred - labels) * vis.clone().reshape([rows, k, 1]))
            .powf_scalar(2.0)
            .sum_dim(2)
            .reshape([rows, k]);
        let r_in = to_vec(
            err.clone()
                .detach()
                .sum_dim(1)
                .div(vis.clone().sum_dim(1).clamp_min(1.0)),
        );
        let loss = err.sum().div(vis.sum().clamp_min(1.0)).reshape([1]);
        Some((loss, r_in, policy_input))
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
        let acting_pred = self.nets.predictor.valid();
        // Predictions at t come from the predictor pass of this update (before its step).
        let preds = preds.unwrap_or_else(|| self.policy_preds(&acting_pred, &batch.obs).0);
        let (preds_next, _) = self.policy_preds(&acting_pred, &batch.next_obs);
        let t3 = |v: &[f32], c: usize| {
            Tensor::<3>::from_data(TensorData::new(v.to_vec(), [b, n, c]), &d)
        };
        let x = tensor2(&with_ids(&batch.obs, rows, n, od), rows, od + n, &d);
        let x_next = tensor2(&with_ids(&batch.next_obs, rows, n, od), rows, od + n, &d);
        let comm = t3(&batch.comm, n);
        let comm_next = t3(&batch.next_comm, n);
        let noise = self.actor_noise(b);
        let ao = self.nets.actor.forward(
            x,
            comm.clone(),
            preds.clone().detach(),
            Some(&noise),
            self.flags(),
        );
        let next =
            self.target
                .actor
                .forward(x_next, comm_next, preds_next.detach(), None, self.flags());
        let (groups, labels) = self.groups(ao.mu.clone().detach(), &batch.state, b);
        let (groups_next, _) = self.groups(next.mu.detach(), &batch.next_state, b);
        self.group_sizes(&labels, b, m);
        let g_next = tensor2(&gumbel_noise(&mut self.noise, rows * A), rows, A, &d);
        let a_next = gumbel_softmax_st(next.logits, g_next, 1.0)
            .detach()
            .reshape([b, A * n]);
        let sign = (self.cfg.intrinsic_sign * self.cfg.lambda_in) as f32;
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
            obs: t3(&batch.obs, od),
            obs_next: t3(&batch.next_obs, od),
            comm,
            state: tensor2(&batch.state, b, sd, &d),
            state_next: tensor2(&batch.next_state, b, sd, &d),
            actions: tensor2(&one_hot(&batch.actions), b, A * n, &d),
            actions_next: a_next,
            groups,
            groups_next,
            rewards: tensor2(&r, b, n, &d),
            not_done: tensor2(
                &batch.terminal.iter().map(|t| 1.0 - t).collect::<Vec<_>>(),
                b,
                1,
                &d,
            ),
        };
        (ctx, ao)
    }

    /// L_TD (eq. 21–22), GCD (eq. 19/23) and the global reconstruction, on the current critic.
    fn critic_terms(&mut self, c: &Ctx) -> CriticTerms {
        let (b, n) = (c.b, self.n);
        let rows = b * n;
        let d = self.device.clone();
        let dc = self.cfg.hccl_cognition_dim;
        let q_next: Tensor<2> = self
            .target
            .critic
            .forward(
                c.state_next.clone(),
                self.same_joint(c.actions_next.clone()),
                c.obs_next.clone(),
                c.groups_next.clone(),
                None,
            )
            .q
            .detach()
            .reshape([b, n]);
        let y = c.rewards.clone() + q_next.mul(c.not_done.clone()).mul_scalar(self.cfg.gamma);
        let eps = tensor2(&normal_noise(&mut self.noise, rows * dc), rows, dc, &d);
        let co = self.nets.critic.forward(
            c.state.clone(),
            self.same_joint(c.actions.clone()),
            c.obs.clone(),
            c.groups.clone(),
            Some(eps),
        );
        let q: Tensor<2> = co.q.clone().reshape([b, n]);
        let td = (q.clone() - y.detach()).powf_scalar(2.0).mean();
        let eye: Tensor<3> = Tensor::<2>::eye(n, &d).reshape([1, n, n]);
        let gcd = masked_mean_kl(
            pairwise_kl(co.mu.clone(), co.logstd.clone(), b, n),
            c.groups.clone() - eye,
        );
        let rec = (co.recon - co.recon_target)
            .powf_scalar(2.0)
            .sum_dim(1)
            .mean();
        let prior = prior_kl(co.mu.clone(), co.logstd.clone());
        CriticTerms {
            td,
            gcd,
            rec,
            prior,
            q,
            mu: co.mu,
            logstd: co.logstd,
        }
    }

    /// L_PG (eq. 26), SCD (eq. 17/24), TCD (eq. 18/25), the local reconstruction and the
    /// logit regulariser, on the current actor and critic.
    fn actor_terms(
        &mut self,
        c: &Ctx,
        out: ActorOut,
        global_mu: Tensor<2>,
        global_logstd: Tensor<2>,
    ) -> ActorTerms {
        let (b, n, od) = (c.b, self.n, self.od);
        let rows = b * n;
        let d = self.device.clone();
        let g = tensor2(&gumbel_noise(&mut self.noise, rows * A), rows, A, &d);
        let a_pi: Tensor<3> = gumbel_softmax_st(out.logits.clone(), g, 1.0).reshape([b, n, A]);
        // Agent i's row: the buffer joint action with block i replaced by its own sample.
        let eye4: Tensor<4> = Tensor::<2>::eye(n, &d).reshape([1, n, n, 1]);
        let buf: Tensor<4> = c.actions.clone().reshape([b, 1, n, A]);
        let mine: Tensor<4> = a_pi.reshape([b, n, 1, A]);
        let joint: Tensor<2> =
            (buf.clone() - buf * eye4.clone() + mine * eye4).reshape([rows, n * A]);
        // Frozen copy: L_PG moves θ only, so the critic's weight gradients are not computed.
        let q_pi = self
            .nets
            .critic
            .clone()
            .no_grad()
            .forward(
                c.state.clone(),
                joint,
                c.obs.clone(),
                c.groups.clone(),
                None,
            )
            .q;
        let pg = q_pi.mean().neg();
        let scd = crate::nn::gaussian_kl(
            out.mu.clone(),
            out.logstd.clone(),
            global_mu.detach(),
            global_logstd.detach(),
        )
        .mean();
        let eye: Tensor<3> = Tensor::<2>::eye(n, &d).reshape([1, n, n]);
        let linked_same_group = (c.groups.clone() - eye) * c.comm.clone();
        let tcd = masked_mean_kl(
            pairwise_kl(out.mu.clone(), out.logstd.clone(), b, n),
            linked_same_group,
        );
        let rec = (out.recon.clone() - c.obs.clone().reshape([rows, od]))
            .powf_scalar(2.0)
            .sum_dim(1)
            .mean();
        let reg = out.logits.clone().powf_scalar(2.0).mean().mul_scalar(1e-3);
        let prior = prior_kl(out.mu.clone(), out.logstd.clone());
        ActorTerms {
            pg,
            scd,
            tcd,
            rec,
            prior,
            reg,
            out,
        }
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

    /// One HCCL update (spec §4.4); returns its metrics.
    pub fn update(&mut self, batch: &Batch) -> Metrics {
        let (b, n, dc) = (batch.size, self.n, self.cfg.hccl_cognition_dim);
        let d = self.device.clone();
        let mut m = Metrics::default();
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
            let mut grads = GradientsParams::from_grads(loss.backward(), &self.nets.predictor);
            clip_grad_norm(&self.nets.predictor, &mut grads, self.cfg.grad_clip);
            self.nets.predictor =
                self.pred_optim
                    .step(self.cfg.lr, self.nets.predictor.clone(), grads);
            r_in = ri;
        }
        self.phase_s[1] += t.elapsed().as_secs_f64();
        // 0. Groups and the shared tensors.
        let t = Instant::now();
        let (ctx, ao) = self.context(batch, &r_in, preds, &mut m);
        self.phase_s[0] += t.elapsed().as_secs_f64();
        // 2.–3. Critic: TD on r = R_ex ± λ_in R_in, GCD, global reconstruction.
        let t = Instant::now();
        let ct = self.critic_terms(&ctx);
        let critic_loss = ct.td.clone()
            + ct.gcd.clone().mul_scalar(self.cfg.lambda_gcd)
            + ct.rec.clone().mul_scalar(self.cfg.lambda_rec)
            + ct.prior.clone().mul_scalar(self.cfg.lambda_prior);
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
        let mut grads = GradientsParams::from_grads(critic_loss.backward(), &self.nets.critic);
        let critic_norm = clip_grad_norm(&self.nets.critic, &mut grads, self.cfg.grad_clip);
        self.nets.critic = self
            .critic_optim
            .step(self.cfg.lr, self.nets.critic.clone(), grads);
        m.set("diag/grad_norm", critic_norm);
        self.phase_s[2] += t.elapsed().as_secs_f64();
        // 4. Actor, through the updated critic.
        let t = Instant::now();
        let at = self.actor_terms(&ctx, ao, global_mu, global_logstd);
        let actor_loss = at.pg.clone()
            + at.scd.clone().mul_scalar(self.cfg.lambda_scd)
            + at.tcd.clone().mul_scalar(self.cfg.lambda_tcd)
            + at.rec.clone().mul_scalar(self.cfg.lambda_rec)
            + at.prior.clone().mul_scalar(self.cfg.lambda_prior)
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
        let mut grads = GradientsParams::from_grads(actor_loss.backward(), &self.nets.actor);
        let actor_norm = clip_grad_norm(&self.nets.actor, &mut grads, self.cfg.grad_clip);
        self.nets.actor = self
            .actor_optim
            .step(self.cfg.lr, self.nets.actor.clone(), grads);
        m.set("diag/actor_grad_norm", actor_norm);
        self.phase_s[3] += t.elapsed().as_secs_f64();
        // 5. Polyak targets.
        let t = Instant::now();
        self.target.actor = soft_update(self.target.actor.clone(), &self.nets.actor, self.cfg.tau);
        self.target.critic =
            soft_update(self.target.critic.clone(), &self.nets.critic, self.cfg.tau);
        self.acting = self.nets.valid();
        self.updates += 1;
        self.phase_s[4] += t.elapsed().as_secs_f64();
        m
    }

    /// The networks (tests and checkpoints).
    pub fn nets(&self) -> &HcclNets {
        &self.nets
    }
}

impl Learner for Hccl {
    fn act(&self, obs: &[f32], comm: &[u8], epsilon: f64, rng: &mut ChaCha8Rng, out: &mut [u8]) {
        let stochastic = epsilon > 0.0;
        let logits = if stochastic {
            self.policy_logits(obs, comm, Some(rng))
        } else {
            self.policy_logits(obs, comm, None)
        };
        for (i, a) in out.iter_mut().enumerate() {
            let row = &logits[i * A..(i + 1) * A];
            *a = if stochastic {
                // The Gumbel-max sample of softmax(ℓ) (the rollout's exploration).
                let g = gumbel_noise(rng, A);
                (0..A)
                    .max_by(|&x, &y| (row[x] + g[x]).total_cmp(&(row[y] + g[y])))
                    .unwrap_or(0) as u8
            } else {
                (0..A)
                    .max_by(|&x, &y| row[x].total_cmp(&row[y]))
                    .unwrap_or(0) as u8
            };
        }
    }

    fn update(&mut self, batch: &Batch) -> Metrics {
        Hccl::update(self, batch)
    }

    fn end_episode(&mut self, _episode: usize) {}

    fn updates(&self) -> u64 {
        self.updates
    }

    fn save(&self, path: &Path) -> Result<()> {
        save_module(&self.nets, path)
    }

    fn load(&mut self, path: &Path) -> Result<()> {
        self.nets = load_module(&self.nets, path)?;
        self.nets.actor = self.nets.actor.clone().frozen_unless(self.flags());
        self.target.actor = soft_update(self.target.actor.clone(), &self.nets.actor, 1.0);
        self.target.critic = soft_update(self.target.critic.clone(), &self.nets.critic, 1.0);
        self.acting = self.nets.valid();
        Ok(())
    }

    fn save_checkpoint(&self, dir: &Path) -> Result<()> {
        let state = HcclState {
            updates: self.updates,
            noise: RngState::capture(&self.noise),
        };
        let optims = [
            ("actor_optim", &self.actor_optim),
            ("critic_optim", &self.critic_optim),
            ("pred_optim", &self.pred_optim),
        ];
        save_learner_checkpoint(dir, &self.nets, &self.target, &optims, &state)
    }

    fn local_cognition(&self, obs: &[f32], comm: &[u8]) -> Option<Vec<f32>> {
        Some(Hccl::local_cognition(self, obs, comm))
    }

    fn load_checkpoint(&mut self, dir: &Path) -> Result<()> {
        let (nets, target, optims, state): (_, _, _, HcclState) = load_learner_checkpoint(
            dir,
            &self.nets,
            &self.target,
            &["actor_optim", "critic_optim", "pred_optim"],
        )?;
        self.nets = nets;
        self.nets.actor = self.nets.actor.clone().frozen_unless(self.flags());
        self.target = target.no_grad();
        let mut optims = optims;
        let mut next = || optims.next().expect("one optimiser per name");
        (self.actor_optim, self.critic_optim, self.pred_optim) = (next(), next(), next());
        self.acting = self.nets.valid();
        self.updates = state.updates;
        self.noise = state.noise.restore();
        Ok(())
    }
}

/// The learner's non-tensor state in a checkpoint.
#[derive(serde::Serialize, serde::Deserialize)]
struct HcclState {
    updates: u64,
    noise: RngState,
}
