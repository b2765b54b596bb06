//! The centralised critic w (eqs. 16–20) with the global cognition of a UAV's group.

use super::*;

/// The centralised critic w with the global (group) cognition.
#[derive(Module, Debug)]
pub struct HcclCritic {
    pub(crate) l1: Linear,
    pub(crate) l2: Linear,
    pub(crate) cog_in: Linear,
    pub(crate) cog_mu: Linear,
    pub(crate) cog_logstd: Linear,
    pub(crate) cog_decoder: Mlp,
    pub(crate) q_head: Mlp,
}

/// What a critic pass returns.
pub struct CriticOut {
    /// `Q_i` `[B·N, 1]`.
    pub q: Tensor<2>,
    /// Global cognition mean `[B·N, d_c]`.
    pub mu: Tensor<2>,
    /// Global cognition log σ `[B·N, d_c]`.
    pub logstd: Tensor<2>,
    /// The global cognition C^G the Q head read `[B·N, d_c]`; [`HcclCritic::reconstruct`]
    /// decodes it (only the TD pass needs it).
    pub cog: Tensor<2>,
}

impl HcclCritic {
    /// A critic for `n` UAVs with `a` actions each, observation `od`, state `sd`.
    pub fn new(
        cfg: &TrainConfig,
        n: usize,
        od: usize,
        sd: usize,
        a: usize,
        device: &Device,
    ) -> Self {
        let (hc, h, c) = (cfg.maddpg.critic_hidden, cfg.hidden, cfg.hccl.cognition_dim);
        let lin = |i: usize, o: usize| LinearConfig::new(i, o).init(device);
        Self {
            l1: lin(sd + a * n + n, hc),
            l2: lin(hc, hc),
            cog_in: lin(n * od + a * n + 2 * n, h),
            cog_mu: lin(h, c),
            cog_logstd: lin(h, c),
            cog_decoder: Mlp::new(&[c, h, od + a], device),
            q_head: Mlp::new(&[hc + c, h, 1], device),
        }
    }

    /// `[ô_i; â_i]` decoded from a pass's global cognition `[B·N, d_c] → [B·N, od + a]`.
    pub fn reconstruct(&self, cog: Tensor<2>) -> Tensor<2> {
        self.cog_decoder.forward(cog)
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
        let (e, zg) = self.inputs(state, joint, obs, groups);
        let mu = self.cog_mu.forward(zg.clone());
        let logstd = self.cog_logstd.forward(zg).clamp(-5.0, 2.0);
        let cog = match noise {
            Some(eps) => mu.clone() + logstd.clone().exp() * eps,
            None => mu.clone(),
        };
        let q = self.q_head.forward(Tensor::cat(vec![e, cog.clone()], 1));
        CriticOut { q, mu, logstd, cog }
    }

    /// The outputs of the critic's input layers: the state–action embedding e `[B·N, hc]`
    /// (two layers) and the group layer z^G `[B·N, h]` of the global cognition.
    fn inputs(
        &self,
        state: Tensor<2>,
        joint: Tensor<2>,
        obs: Tensor<3>,
        groups: Tensor<3>,
    ) -> (Tensor<2>, Tensor<2>) {
        let [b, n, od] = obs.dims();
        let rows = b * n;
        let a = joint.dims()[1] / n;
        // Both input layers are linear in inputs that repeat across a sample's N rows, so
        // they are formed block by block from their weights' row blocks instead of on the
        // concatenated rows (the same function, about a third of a critic pass's FLOPs fewer):
        // l1 on [s; A_i; id_i] = s·W_s (once per sample) + A_i·W_A + W_id[i] + b.
        let e = relu(state_joint_id_layer(&self.l1, state, joint.clone(), n));
        let e = relu(self.l2.forward(e));
        // G_i = [g_ij o_j …, g_ij a_j …, g_i·, id_i] (eq. 19, 23): the observation block is
        // Σ_j g_ij (o_j·W_o[j]), i.e. each o_j projected once and mixed by the groups.
        let h = self.cog_in.weight.dims()[1];
        let wc = self.cog_in.weight.val();
        let wc_obs: Tensor<3> = wc.clone().slice(s![0..n * od, ..]).reshape([n, od, h]);
        let wc_act_group = wc.clone().slice(s![n * od..n * od + a * n + n, ..]);
        let wc_id = wc.slice(s![n * od + a * n + n..n * od + a * n + 2 * n, ..]);
        // [N, B, od] · [N, od, h] → [N, B, h] → [B, N, h]: o_j·W_o[j].
        let proj: Tensor<3> = obs.clone().swap_dims(0, 1).matmul(wc_obs).swap_dims(0, 1);
        let from_obs: Tensor<3> = groups.clone().matmul(proj);
        let g4: Tensor<4> = groups.clone().reshape([b, n, n, 1]);
        let joint3: Tensor<4> = joint.reshape([b, n, n, a]);
        let ga: Tensor<2> = (joint3 * g4).reshape([rows, n * a]);
        let gi: Tensor<2> = groups.reshape([rows, n]);
        let from_act_group: Tensor<3> = Tensor::cat(vec![ga, gi], 1)
            .matmul(wc_act_group)
            .reshape([b, n, h]);
        let per_agent: Tensor<3> = (wc_id + bias_row(&self.cog_in)).reshape([1, n, h]);
        let zg = relu((from_obs + from_act_group + per_agent).reshape([rows, h]));
        (e, zg)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::parity::{assert_close, linear_grads};
    use burn::optim::GradientsParams;
    use rand::SeedableRng;

    /// The critic's two input layers on the concatenated rows, as written in eqs. 19 and 23
    /// (what [`HcclCritic::forward`] computed before it formed them block by block): `[e; z^G]`.
    fn reference_inputs(
        c: &HcclCritic,
        state: Tensor<2>,
        joint: Tensor<2>,
        obs: Tensor<3>,
        groups: Tensor<3>,
    ) -> Tensor<2> {
        let [b, n, od] = obs.dims();
        let device = obs.device();
        let sd = state.dims()[1];
        let rows = b * n;
        let a = joint.dims()[1] / n;
        let ids: Tensor<2> = Tensor::<2>::eye(n, &device)
            .reshape([1, n, n])
            .repeat_dim(0, b)
            .reshape([rows, n]);
        let s_rows: Tensor<2> = state
            .reshape([b, 1, sd])
            .repeat_dim(1, n)
            .reshape([rows, sd]);
        let e = relu(c.l1.forward(Tensor::cat(vec![s_rows, joint.clone(), ids.clone()], 1)));
        let e = relu(c.l2.forward(e));
        let g4: Tensor<4> = groups.clone().reshape([b, n, n, 1]);
        let go: Tensor<2> =
            (g4.clone() * obs.clone().reshape([b, 1, n, od])).reshape([rows, n * od]);
        let ga: Tensor<2> = (joint.reshape([b, n, n, a]) * g4).reshape([rows, n * a]);
        let gi: Tensor<2> = groups.reshape([rows, n]);
        let zg = relu(c.cog_in.forward(Tensor::cat(vec![go, ga, gi, ids], 1)));
        Tensor::cat(vec![e, zg], 1)
    }

    #[test]
    fn blockwise_critic_inputs_match_the_concatenated_rows() {
        let device = Device::flex().autodiff();
        let (b, n, od, sd, a) = (3usize, 4usize, 7usize, 9usize, 5usize);
        let cfg = TrainConfig::default();
        let critic = crate::nn::xavier_init(
            HcclCritic::new(&cfg, n, od, sd, a, &device),
            ChaCha8Rng::seed_from_u64(1),
        );
        let mut noise = roundup_env::rng::NormalStream::new(ChaCha8Rng::seed_from_u64(2));
        let mut randn =
            |len: usize| -> Vec<f32> { (0..len).map(|_| noise.sample() as f32).collect() };
        let state = tensor2(&randn(b * sd), b, sd, &device);
        // Per-row joint actions that differ between the rows of a sample (as in the PG pass).
        let joint = tensor2(&randn(b * n * a * n), b * n, a * n, &device).require_grad();
        let obs = Tensor::<3>::from_data(TensorData::new(randn(b * n * od), [b, n, od]), &device);
        let labels = [0u8, 1, 0, 1, 0, 0, 1, 1, 0, 1, 1, 1];
        let g: Vec<f32> = (0..b * n * n)
            .map(|k| {
                let (bi, i, j) = (k / (n * n), (k / n) % n, k % n);
                (labels[bi * n + i] == labels[bi * n + j]) as u8 as f32
            })
            .collect();
        let groups = Tensor::<3>::from_data(TensorData::new(g, [b, n, n]), &device);
        let hc = cfg.maddpg.critic_hidden;
        let weights = tensor2(
            &randn(b * n * (hc + cfg.hidden)),
            b * n,
            hc + cfg.hidden,
            &device,
        );
        let run = |blockwise: bool| {
            let inputs = if blockwise {
                let (e, zg) =
                    critic.inputs(state.clone(), joint.clone(), obs.clone(), groups.clone());
                Tensor::cat(vec![e, zg], 1)
            } else {
                reference_inputs(
                    &critic,
                    state.clone(),
                    joint.clone(),
                    obs.clone(),
                    groups.clone(),
                )
            };
            let loss = (inputs.clone() * weights.clone()).sum();
            let grads = loss.backward();
            let gj = to_vec(joint.grad(&grads).expect("joint gradient"));
            let gp = GradientsParams::from_grads(grads, &critic);
            let gw = linear_grads(&gp, &[&critic.l1, &critic.l2, &critic.cog_in]);
            (to_vec(inputs), gj, gw)
        };
        let (o1, gj1, gw1) = run(false);
        let (o2, gj2, gw2) = run(true);
        assert_close(&o1, &o2, 1e-4, "layer outputs");
        assert_close(&gj1, &gj2, 1e-4, "joint-action gradient");
        assert_close(&gw1, &gw2, 1e-4, "weight gradient");
        assert!(gj1.iter().any(|&v| v != 0.0) && o1.iter().any(|&v| v > 0.0));
    }
}
