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
    /// `[ô_i; â_i]` reconstruction `[B·N, od + 5]`.
    pub recon: Tensor<2>,
    /// Reconstruction target `[o_i; a_i]`.
    pub recon_target: Tensor<2>,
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
        let a = joint.dims()[1] / n;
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
        let joint3: Tensor<4> = joint.reshape([b, n, n, a]);
        let ga: Tensor<2> = (joint3.clone() * g4).reshape([rows, n * a]);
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
        let own_action: Tensor<2> = (joint3 * eye).sum_dim(2).reshape([rows, a]);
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
