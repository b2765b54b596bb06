//! The losses of an update: the divergences of the hierarchical cognitive consistency (SCD,
//! TCD, GCD: eqs. 21–27), the VAE prior term, the predictor's MSE (eq. 33), the critic's
//! terms (TD, eqs. 21–22; GCD; reconstruction) and the actor's (PG, SCD, TCD, eq. 27), each
//! over the update's [`Ctx`]. [`Hccl::update`] assembles and applies them.

use super::*;

/// Pairwise Gaussian KL `[B, N, N]`: entry (i, j) = KL(q_i ‖ q_j), summed over the latent.
pub(crate) fn pairwise_kl(mu: Tensor<2>, logstd: Tensor<2>, b: usize, n: usize) -> Tensor<3> {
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
pub(crate) fn prior_kl(mu: Tensor<2>, logstd: Tensor<2>) -> Tensor<1> {
    let var = logstd.clone().mul_scalar(2.0).exp();
    ((mu.powf_scalar(2.0) + var).mul_scalar(0.5) - logstd - 0.5)
        .sum_dim(1)
        .mean()
}

/// Mean over rows (b, i) of the masked average `Σ_j w_ij KL_ij / Σ_j w_ij` (0 where a row has
/// no weight): GCD with `w` = same group, TCD with `w` = same group and linked.
pub(crate) fn masked_mean_kl(kl: Tensor<3>, weights: Tensor<3>) -> Tensor<1> {
    let count = weights.clone().sum_dim(2).clamp_min(1.0);
    (kl * weights).sum_dim(2).div(count).mean().reshape([1])
}

/// Tensors shared by one update's critic and actor losses. The bootstrap side (`*_next`,
/// `rewards`, `discount`) is on the inner device: it only forms the TD target y.
pub(crate) struct Ctx {
    pub(crate) b: usize,
    pub(crate) obs: Tensor<3>,
    pub(crate) obs_next: Tensor<3>,
    pub(crate) comm: Tensor<3>,
    pub(crate) state: Tensor<2>,
    pub(crate) state_next: Tensor<2>,
    pub(crate) actions: Tensor<2>,
    pub(crate) actions_next: Tensor<2>,
    pub(crate) groups: Tensor<3>,
    pub(crate) groups_next: Tensor<3>,
    pub(crate) rewards: Tensor<2>,
    /// `[B, 1]`: the bootstrap factor of each row (γ^k, 0 at a true terminal state).
    pub(crate) discount: Tensor<2>,
}

pub(crate) struct CriticTerms {
    pub(crate) td: Tensor<1>,
    pub(crate) gcd: Tensor<1>,
    pub(crate) rec: Tensor<1>,
    pub(crate) prior: Tensor<1>,
    pub(crate) q: Tensor<2>,
    pub(crate) mu: Tensor<2>,
    pub(crate) logstd: Tensor<2>,
}

pub(crate) struct ActorTerms {
    pub(crate) pg: Tensor<1>,
    pub(crate) scd: Tensor<1>,
    pub(crate) tcd: Tensor<1>,
    pub(crate) rec: Tensor<1>,
    pub(crate) prior: Tensor<1>,
    pub(crate) reg: Tensor<1>,
    pub(crate) out: ActorOut,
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

impl Hccl {
    /// The predictor's loss on `batch` and, from the same pass (so before its step), the
    /// intrinsic signal R_in per agent row (eq. 33–34) and the policy's prediction inputs at
    /// t (as [`Self::policy_preds`], detached). `None` without opponent reasoning.
    pub(super) fn predictor_loss(&self, batch: &Batch) -> Option<(Tensor<1>, Vec<f32>, Tensor<2>)> {
        if !self.cfg.hccl.opponent_reasoning {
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
        // Only targets still active at t+1 have a motion to predict: a target rounded up at
        // this step stops dead, which no predictor can foresee, and its error would make R_in
        // penalise exactly the UAVs that made the capture (issue 9, part 5).
        let judged = vis * tensor2(&labels_alive(&batch.next_state, self.sd, n, k), rows, k, d);
        let err: Tensor<2> = ((pred - labels) * judged.clone().reshape([rows, k, 1]))
            .powf_scalar(2.0)
            .sum_dim(2)
            .reshape([rows, k]);
        let r_in = to_vec(
            err.clone()
                .detach()
                .sum_dim(1)
                .div(judged.clone().sum_dim(1).clamp_min(1.0)),
        );
        let loss = err.sum().div(judged.sum().clamp_min(1.0)).reshape([1]);
        Some((loss, r_in, policy_input))
    }

    /// L_TD (eq. 21–22), GCD (eq. 19/23) and the global reconstruction, on the current critic.
    pub(super) fn critic_terms(&mut self, c: &Ctx) -> CriticTerms {
        let (b, n) = (c.b, self.n);
        let rows = b * n;
        let d = self.device.clone();
        let dc = self.cfg.hccl.cognition_dim;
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
            .reshape([b, n]);
        // On the inner device (the bootstrap side of Ctx): y enters the TD loss as a constant.
        let y = Tensor::from_inner(c.rewards.clone() + q_next.mul(c.discount.clone()));
        let eps = tensor2(&normal_noise(&mut self.noise, rows * dc), rows, dc, &d);
        let co = self.nets.critic.forward(
            c.state.clone(),
            self.same_joint(c.actions.clone()),
            c.obs.clone(),
            c.groups.clone(),
            Some(eps),
        );
        let q: Tensor<2> = co.q.clone().reshape([b, n]);
        let td = (q.clone() - y).powf_scalar(2.0).mean();
        let eye: Tensor<3> = Tensor::<2>::eye(n, &d).reshape([1, n, n]);
        let gcd = masked_mean_kl(
            pairwise_kl(co.mu.clone(), co.logstd.clone(), b, n),
            c.groups.clone() - eye,
        );
        // The target `[o_i; a_i]`: every row of the TD pass is judged on the buffer's joint
        // action, so row i's own action is block i of it.
        let recon_target = Tensor::cat(
            vec![
                c.obs.clone().reshape([rows, self.od]),
                c.actions.clone().reshape([rows, self.a]),
            ],
            1,
        );
        let rec = (self.nets.critic.reconstruct(co.cog) - recon_target)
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
    pub(super) fn actor_terms(
        &mut self,
        c: &Ctx,
        out: ActorOut,
        global_mu: Tensor<2>,
        global_logstd: Tensor<2>,
    ) -> ActorTerms {
        let (b, n, od, a) = (c.b, self.n, self.od, self.a);
        let rows = b * n;
        let d = self.device.clone();
        let g = tensor2(&gumbel_noise(&mut self.noise, rows * a), rows, a, &d);
        let a_pi: Tensor<3> = gumbel_softmax_st(out.logits.clone(), g, 1.0).reshape([b, n, a]);
        // Agent i's row: the buffer joint action with block i replaced by its own sample.
        let eye4: Tensor<4> = Tensor::<2>::eye(n, &d).reshape([1, n, n, 1]);
        let buf: Tensor<4> = c.actions.clone().reshape([b, 1, n, a]);
        let mine: Tensor<4> = a_pi.reshape([b, n, 1, a]);
        let joint: Tensor<2> =
            (buf.clone() - buf * eye4.clone() + mine * eye4).reshape([rows, n * a]);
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
        let recon = self.nets.actor.reconstruct(out.cog.clone());
        let rec = (recon - c.obs.clone().reshape([rows, od]))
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
}
