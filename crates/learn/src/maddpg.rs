//! MADDPG (Lowe et al. 2017) with discrete actions via straight-through Gumbel-softmax
//! (epymarl's PyTorch version), parameters shared across UAVs with a one-hot id.
//! Spec §2.3 and §4.7: actor MLP 64-64 on `x_i = [o_i; id_i]`; centralised critic MLP
//! 128-128 on `[s; A; id_i]` with the one-hot joint action A; individual rewards.
//!
//! * Critic: `y_i = r_i + d·Q'_i(s', a')` (d = the row's bootstrap factor, γ^k or 0 at a
//!   terminal state) with `a'_j` hard Gumbel samples of
//!   the target actor at `o'_j`; loss `mean (Q_i(s, a_buf) − y_i)²`.
//! * Actor: `−mean Q_i(s, [a_1^buf … â_i … a_N^buf]) + 1e-3·mean(ℓ²)`, â_i the
//!   straight-through Gumbel sample of the current actor (other agents' actions from the
//!   buffer).
//! * Polyak targets, τ = `tau`. Rollout samples from the policy; evaluation takes argmax.

use std::path::Path;

use burn::module::Module;
use burn::prelude::*;
use burn::tensor::s;
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use roundup_env::rng::RngState;

use crate::config::TrainConfig;
use crate::error::Result;
use crate::learner::Learner;
use crate::metrics::Metrics;
use crate::nn::{
    gumbel_noise, gumbel_softmax_st, one_hot, soft_update, state_joint_id_layer, tensor2, to_vec,
    with_ids, xavier_init, Mlp,
};
use crate::optim::Adam;
use crate::persist::{load_learner_checkpoint, load_module, save_learner_checkpoint, save_module};
use crate::replay::Batch;

/// Actor and critic.
#[derive(Module, Debug)]
pub struct MaddpgNets {
    /// Shared actor: logits over the 5 actions.
    pub actor: Mlp,
    /// Shared centralised critic: `Q_i(s, A, id_i)`.
    pub critic: Mlp,
}

/// The MADDPG learner (see the module doc).
pub struct Maddpg {
    cfg: TrainConfig,
    n: usize,
    /// Actions per agent.
    a: usize,
    od: usize,
    sd: usize,
    device: Device,
    nets: MaddpgNets,
    target: MaddpgNets,
    acting: Mlp,
    actor_optim: Adam,
    critic_optim: Adam,
    noise: ChaCha8Rng,
    updates: u64,
}

impl Maddpg {
    /// A learner for `n` agents with `a` actions each.
    pub fn new(
        cfg: &TrainConfig,
        n: usize,
        a: usize,
        od: usize,
        sd: usize,
        device: &Device,
        init_rng: ChaCha8Rng,
    ) -> Self {
        let (h, hc) = (cfg.hidden, cfg.maddpg.critic_hidden);
        let nets = MaddpgNets {
            actor: Mlp::new(&[od + n, h, h, a], device),
            critic: Mlp::new(&[sd + a * n + n, hc, hc, 1], device),
        };
        let mut noise = init_rng.clone();
        noise.set_stream(init_rng.get_stream().wrapping_add(1_000));
        let nets = xavier_init(nets, init_rng);
        // On the inner (autodiff-free) device: never trained, so nothing of its passes needs
        // recording.
        let target = nets.valid();
        Self {
            cfg: cfg.clone(),
            n,
            a,
            od,
            sd,
            device: device.clone(),
            acting: nets.actor.valid(),
            target,
            nets,
            actor_optim: Adam::new(),
            critic_optim: Adam::new(),
            noise,
            updates: 0,
        }
    }

    /// `Q_i(s, A, id_i)` `[B·N, 1]` of `critic` for every agent row: `joint` is `[B·N, 5N]`
    /// (row `b·N + i`: the joint action agent i is judged on) or `[B, 5N]` (every agent judged
    /// on the same one). The first layer is formed block by block ([`state_joint_id_layer`]:
    /// the state's product once per sample, not once per agent row), the same function as the
    /// MLP on the concatenated rows `[s; A; id_i]`.
    fn critic_q(&self, critic: &Mlp, state: Tensor<2>, joint: Tensor<2>) -> Tensor<2> {
        critic.forward_with_first(|first| state_joint_id_layer(first, state, joint, self.n))
    }

    /// `Q_i(s, A_i, id_i)` `[B·N, 1]` where `A_i` is the buffer's joint action `a_buf` `[B, 5N]`
    /// with agent i's block replaced by `a_pi` `[B, N, 5]` (the actor loss). [`Self::critic_q`]
    /// on those rows, formed as the buffer's first layer (once per sample) plus
    /// `(â_i − a_i)·W_A[i]`, agent i's block of the joint-action weights: no `[B·N, 5N]` rows.
    fn own_action_q(
        &self,
        critic: &Mlp,
        state: Tensor<2>,
        a_buf: Tensor<2>,
        a_pi: Tensor<3>,
    ) -> Tensor<2> {
        let (n, na, sd) = (self.n, self.a, self.sd);
        let [b, _] = a_buf.dims();
        let delta: Tensor<3> = a_pi - a_buf.clone().reshape([b, n, na]);
        critic.forward_with_first(|first| {
            let hc = first.weight.dims()[1];
            let w_blocks: Tensor<3> = first
                .weight
                .val()
                .slice(s![sd..sd + na * n, ..])
                .reshape([n, na, hc]);
            // [N, B, 5] · [N, 5, hc] → [N, B, hc] → [B, N, hc].
            let own: Tensor<3> = delta.swap_dims(0, 1).matmul(w_blocks).swap_dims(0, 1);
            state_joint_id_layer(first, state, a_buf, n) + own.reshape([b * n, hc])
        })
    }
}

impl Learner for Maddpg {
    fn act(&self, obs: &[f32], _comm: &[u8], epsilon: f64, rng: &mut ChaCha8Rng, out: &mut [u8]) {
        let (n, od, na) = (self.n, self.od, self.a);
        let x = tensor2(&with_ids(obs, n, n, od), n, od + n, &self.device);
        let logits = to_vec(self.acting.forward(x));
        for (i, a) in out.iter_mut().enumerate() {
            let row = &logits[i * na..(i + 1) * na];
            let u: f64 = rng.random::<f64>();
            *a = if epsilon > 0.0 {
                // Sample from softmax(ℓ) (the Gumbel sample of the rollout).
                let m = row.iter().cloned().fold(f32::NEG_INFINITY, f32::max);
                let p: Vec<f64> = row.iter().map(|&l| ((l - m) as f64).exp()).collect();
                let total: f64 = p.iter().sum();
                let mut acc = 0.0;
                let mut pick = na - 1;
                for (k, pk) in p.iter().enumerate() {
                    acc += pk / total;
                    if u < acc {
                        pick = k;
                        break;
                    }
                }
                pick as u8
            } else {
                (0..na)
                    .max_by(|&x, &y| row[x].total_cmp(&row[y]))
                    .unwrap_or(0) as u8
            };
        }
    }

    fn update(&mut self, batch: &Batch) -> Metrics {
        let (b, n, od, sd, na) = (batch.size, self.n, self.od, self.sd, self.a);
        let rows = b * n;
        let d = self.device.clone();
        let x = tensor2(&with_ids(&batch.obs, rows, n, od), rows, od + n, &d);
        // The bootstrap side on the inner device, where the targets live.
        let di = d.clone().inner();
        let x_next = tensor2(&with_ids(&batch.next_obs, rows, n, od), rows, od + n, &di);
        let s = tensor2(&batch.state, b, sd, &d);
        let s_next = tensor2(&batch.next_state, b, sd, &di);
        let a_buf = tensor2(&one_hot(&batch.actions, na), b, na * n, &d);
        // Critic.
        let g_next = tensor2(&gumbel_noise(&mut self.noise, rows * na), rows, na, &di);
        let a_next =
            gumbel_softmax_st(self.target.actor.forward(x_next), g_next, 1.0).reshape([b, na * n]);
        let q_next: Tensor<2> = self
            .critic_q(&self.target.critic, s_next, a_next)
            .reshape([b, n]);
        let discount = tensor2(&batch.discount, b, 1, &di);
        let y = Tensor::from_inner(tensor2(&batch.rewards, b, n, &di) + q_next.mul(discount));
        let q: Tensor<2> = self
            .critic_q(&self.nets.critic, s.clone(), a_buf.clone())
            .reshape([b, n]);
        let critic_loss = (q.clone() - y).powf_scalar(2.0).mean();
        let td: f32 = critic_loss.clone().into_scalar();
        let critic_norm = self.critic_optim.minimise(
            &mut self.nets.critic,
            critic_loss,
            self.cfg.lr,
            self.cfg.grad_clip,
        );
        // Actor: replace agent i's buffer action by its ST Gumbel sample, per agent row.
        let logits = self.nets.actor.forward(x); // [B·N, 5]
        let g = tensor2(&gumbel_noise(&mut self.noise, rows * na), rows, na, &d);
        let a_pi: Tensor<3> = gumbel_softmax_st(logits.clone(), g, 1.0).reshape([b, n, na]);
        // Frozen copy: the actor loss moves θ only, so the critic's weight gradients (which
        // the backward would otherwise form and the step discard) are not computed.
        let q_pi = self.own_action_q(&self.nets.critic.clone().no_grad(), s, a_buf, a_pi);
        let reg = logits.powf_scalar(2.0).mean().mul_scalar(1e-3);
        let actor_loss = q_pi.mean().neg() + reg;
        let pg: f32 = actor_loss.clone().into_scalar();
        let actor_norm = self.actor_optim.minimise(
            &mut self.nets.actor,
            actor_loss,
            self.cfg.lr,
            self.cfg.grad_clip,
        );
        self.target = soft_update(self.target.clone(), &self.nets, self.cfg.maddpg.tau);
        self.acting = self.nets.actor.valid();
        self.updates += 1;
        let mut m = Metrics::default();
        m.set("losses/td", td as f64);
        m.set("losses/actor", pg as f64);
        m.set(
            "diag/q_taken",
            q.detach().mean().into_scalar::<f32>() as f64,
        );
        m.set("diag/grad_norm", critic_norm);
        m.set("diag/actor_grad_norm", actor_norm);
        m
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
        self.target = self.nets.valid();
        self.acting = self.nets.actor.valid();
        Ok(())
    }
    fn save_checkpoint(&self, dir: &Path) -> Result<()> {
        let state = MaddpgState {
            updates: self.updates,
            noise: RngState::capture(&self.noise),
        };
        let optims = [
            ("actor_optim", &self.actor_optim),
            ("critic_optim", &self.critic_optim),
        ];
        save_learner_checkpoint(dir, &self.nets, &self.target, &optims, &state)
    }
    fn load_checkpoint(&mut self, dir: &Path) -> Result<()> {
        let (nets, target, optims, state): (_, _, _, MaddpgState) = load_learner_checkpoint(
            dir,
            &self.nets,
            &self.target,
            &["actor_optim", "critic_optim"],
        )?;
        self.nets = nets;
        // Loaded onto the inner device, where the targets live.
        self.target = target.valid();
        let mut optims = optims;
        let mut next = || optims.next().expect("one optimiser per name");
        (self.actor_optim, self.critic_optim) = (next(), next());
        self.acting = self.nets.actor.valid();
        self.updates = state.updates;
        self.noise = state.noise.restore();
        Ok(())
    }
}

/// The learner's non-tensor state in a checkpoint.
#[derive(serde::Serialize, serde::Deserialize)]
struct MaddpgState {
    updates: u64,
    noise: RngState,
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    /// [`Maddpg::own_action_q`] is [`Maddpg::critic_q`] on the rows whose block i is agent i's
    /// own action (what the actor loss computed before): values and the own actions' gradient.
    #[test]
    fn own_action_rows_equal_the_critic_on_the_replaced_joint_actions() {
        let device = Device::flex().autodiff();
        let (n, a, od, sd, b) = (4usize, 5usize, 6usize, 9usize, 3usize);
        let cfg = TrainConfig::default();
        let m = Maddpg::new(&cfg, n, a, od, sd, &device, ChaCha8Rng::seed_from_u64(7));
        let mut normal = roundup_env::rng::NormalStream::new(ChaCha8Rng::seed_from_u64(8));
        let mut randn =
            |len: usize| -> Vec<f32> { (0..len).map(|_| normal.sample() as f32).collect() };
        let state = tensor2(&randn(b * sd), b, sd, &device);
        let a_buf = tensor2(&randn(b * n * a), b, n * a, &device);
        let pi = randn(b * n * a);
        let critic = m.nets.critic.clone().no_grad();
        let run = |rows: bool| {
            let a_pi = Tensor::<3>::from_data(TensorData::new(pi.clone(), [b, n, a]), &device)
                .require_grad();
            let q = if rows {
                let eye: Tensor<4> = Tensor::<2>::eye(n, &device).reshape([1, n, n, 1]);
                let buf: Tensor<4> = a_buf.clone().reshape([b, 1, n, a]);
                let mine: Tensor<4> = a_pi.clone().reshape([b, n, 1, a]);
                let joint = (buf.clone() - buf * eye.clone() + mine * eye).reshape([b * n, n * a]);
                m.critic_q(&critic, state.clone(), joint)
            } else {
                m.own_action_q(&critic, state.clone(), a_buf.clone(), a_pi.clone())
            };
            let grads = (q.clone() * q.clone()).sum().backward();
            (
                to_vec(q),
                to_vec(a_pi.grad(&grads).expect("own-action gradient")),
            )
        };
        let (q1, g1) = run(true);
        let (q2, g2) = run(false);
        crate::nn::parity::assert_close(&q1, &q2, 1e-5, "Q");
        crate::nn::parity::assert_close(&g1, &g2, 1e-5, "own-action gradient");
        assert!(g1.iter().any(|&v| v != 0.0));
    }
}
