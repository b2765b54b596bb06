//! The actor θ (eqs. 7–15): encoder, Bi-LSTM hard attention with straight-through Gumbel,
//! soft attention and message, local cognition, policy.

use super::*;

/// Which parts of the communication are on (ablation switches).
#[derive(Debug, Clone, Copy)]
pub struct CommFlags {
    /// Bi-LSTM hard attention (false: `W_h = c_ij`).
    pub hard: bool,
    /// Soft attention (false: uniform weights over the kept links).
    pub soft: bool,
    /// Message weights `W_h·W_s` renormalised to sum 1 over the kept links (false: the
    /// softmax runs over every comm neighbour, so a row's weights sum to less than 1 when
    /// sampled links are dropped, and messages are larger with argmax links at evaluation).
    pub renormalise: bool,
}

/// The actor θ (shared by the UAVs, agent id in the input).
#[derive(Module, Debug)]
pub struct HcclActor {
    pub(crate) encoder: Linear,
    pub(crate) hard_lstm: BiLstm,
    pub(crate) hard_head: Linear,
    pub(crate) query: Linear,
    pub(crate) key: Linear,
    pub(crate) value: Linear,
    pub(crate) cog_in: Linear,
    pub(crate) cog_mu: Linear,
    pub(crate) cog_logstd: Linear,
    pub(crate) cog_decoder: Mlp,
    pub(crate) policy: Mlp,
}

/// Noise of one stochastic actor pass.
pub struct ActorNoise {
    /// Gumbel noise of the hard-attention logits `[B, N, N−1, 2]`.
    pub hard: Tensor<4>,
    /// Standard normal ε of the local cognition `[B·N, d_c]`.
    pub cognition: Tensor<2>,
}

impl ActorNoise {
    /// Draws the noise of a pass over `b` joint observations of `n` UAVs: the Gumbel noise
    /// first, then the cognition ε (one stream, this order, everywhere).
    pub fn draw(rng: &mut ChaCha8Rng, b: usize, n: usize, d_c: usize, device: &Device) -> Self {
        let hard = Tensor::<4>::from_data(
            TensorData::new(gumbel_noise(rng, b * n * (n - 1) * 2), [b, n, n - 1, 2]),
            device,
        );
        let cognition = tensor2(&normal_noise(rng, b * n * d_c), b * n, d_c, device);
        Self { hard, cognition }
    }
}

/// What an actor pass returns.
pub struct ActorOut {
    /// Action logits `[B·N, 5]`.
    pub logits: Tensor<2>,
    /// Local cognition mean `[B·N, d_c]`.
    pub mu: Tensor<2>,
    /// Local cognition log σ `[B·N, d_c]` (clipped to [−5, 2]).
    pub logstd: Tensor<2>,
    /// The local cognition C^L the policy read `[B·N, d_c]` (sampled, or μ in the
    /// deterministic pass); [`HcclActor::reconstruct`] decodes it. The decoder runs only where
    /// a loss needs it: the target and acting passes never read a reconstruction.
    pub cog: Tensor<2>,
    /// Kept links `W_h` `[B, N, N−1]` (0/1).
    pub links: Tensor<3>,
    /// Soft-attention weights `W_s` `[B, N, N−1]` (rows without links are 0).
    pub soft: Tensor<3>,
}

impl HcclActor {
    /// An actor for `n` UAVs with observations of `od` entries and `k` targets.
    pub fn new(
        cfg: &TrainConfig,
        n: usize,
        od: usize,
        k: usize,
        a: usize,
        device: &Device,
    ) -> Self {
        let (h, att, lh, c) = (
            cfg.hidden,
            cfg.hccl.attention_dim,
            cfg.hccl.lstm_hidden,
            cfg.hccl.cognition_dim,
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
            policy: Mlp::new(&[h + att + c + 5 * k, h, a], device),
        }
    }

    /// A switched-off attention takes no part in any pass (hard: the Bi-LSTM and its head;
    /// soft: query and key): its parameters are frozen. (Left trainable, the optimiser re-created them as autodiff
    /// leaves on every update that no backward ever consumed, and burn's graph cleaner
    /// slowed each update down more and more: 8× after ~75 episodes.)
    pub(crate) fn frozen_unless(mut self, flags: CommFlags) -> Self {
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
    pub(crate) fn with_link_bias(mut self) -> Self {
        let device = self.hard_head.weight.device();
        self.hard_head.bias = Some(Param::from_tensor(Tensor::<1>::from_data(
            TensorData::new(vec![0.0f32, 1.0], [2]),
            &device,
        )));
        self
    }

    /// The observation reconstructed from a pass's local cognition `[B·N, d_c] → [B·N, od]`.
    pub fn reconstruct(&self, cog: Tensor<2>) -> Tensor<2> {
        self.cog_decoder.forward(cog)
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
        self.forward_with(x, comm, preds, noise, flags, None)
    }

    /// [`HcclActor::forward`] with the Bi-LSTM's weights already in the fused kernel's
    /// layout (`pair: Some`, made by [`PairWeights::of`] from this actor's `hard_lstm`).
    pub(crate) fn forward_with(
        &self,
        x: Tensor<2>,
        comm: Tensor<3>,
        preds: Tensor<2>,
        noise: Option<&ActorNoise>,
        flags: CommFlags,
        pair: Option<&PairWeights>,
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
            let seq = match pair {
                Some(w) => pair_bilstm_fused_with(w, h.clone(), c_ij.clone()),
                None => pair_bilstm(&self.hard_lstm, h.clone(), c_ij.clone()),
            };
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
        let mut w_msg: Tensor<3> = links.clone() * weights.clone();
        if flags.renormalise {
            // Straight-through links stay differentiable in the normaliser too.
            w_msg = w_msg.clone().div(w_msg.sum_dim(2).clamp_min(1e-6));
        }
        let w_msg: Tensor<3> = w_msg.reshape([b * n, 1, n - 1]);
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
        let logits = self
            .policy
            .forward(Tensor::cat(vec![h2, m, cog.clone(), preds], 1));
        ActorOut {
            logits,
            mu,
            logstd,
            cog,
            links,
            soft: weights,
        }
    }
}
