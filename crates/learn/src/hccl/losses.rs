//! The divergences of the hierarchical cognitive consistency (SCD, TCD, GCD: eqs. 21–27),
//! the VAE prior term, and the terms an update assembles.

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

/// Tensors shared by one update's critic and actor losses.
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
