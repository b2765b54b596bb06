//! HCCL as the training loop drives it: acting, updates, saving and checkpoints.

use super::*;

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
