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
        let n_a = self.a;
        for (i, a) in out.iter_mut().enumerate() {
            let row = &logits[i * n_a..(i + 1) * n_a];
            *a = if stochastic {
                // The Gumbel-max sample of softmax(ℓ) (the rollout's exploration).
                let g = gumbel_noise(rng, n_a);
                (0..n_a)
                    .max_by(|&x, &y| (row[x] + g[x]).total_cmp(&(row[y] + g[y])))
                    .unwrap_or(0) as u8
            } else {
                (0..n_a)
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
        self.target.actor = self.nets.actor.valid();
        self.target.critic = self.nets.critic.valid();
        self.refresh_acting();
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
        // Loaded onto the inner device, where the target networks live.
        self.target = target.valid();
        let mut optims = optims;
        let mut next = || optims.next().expect("one optimiser per name");
        (self.actor_optim, self.critic_optim, self.pred_optim) = (next(), next(), next());
        self.refresh_acting();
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

#[cfg(test)]
mod tests {
    use rand::SeedableRng;
    use roundup_env::registry::roundup_scenario;

    use super::*;
    use crate::config::Algo;

    /// The logits on the old acting route: inputs on the training (autodiff) device, the
    /// Bi-LSTM's weights laid out in the pass.
    fn old_route_logits(h: &Hccl, obs: &[f32], comm: &[u8], seed: Option<u64>) -> Vec<f32> {
        let mut rng = seed.map(ChaCha8Rng::seed_from_u64);
        h.policy_pass_on(obs, comm, rng.as_mut(), &h.device, None).0
    }

    /// Regression (the acting speed-up): acting on autodiff-free copies and inputs with
    /// cached fused weights gives the logits of the old path (inputs on the autodiff device,
    /// weights laid out per pass) up to float rounding — autodiff's ops feed burn-flex's
    /// matmuls other layouts, so a few logits differ in the last digit — before and after an
    /// update (a stale cache would be off by the update's change), greedy and sampled, with
    /// and without hard attention.
    #[test]
    fn acting_without_autodiff_inputs_gives_the_same_logits() {
        let close = |a: &[f32], b: &[f32], what: &str| {
            assert_eq!(a.len(), b.len());
            for (x, y) in a.iter().zip(b) {
                assert!(
                    (x - y).abs() <= 1e-6 * (1.0 + y.abs()),
                    "{what}: {x} against {y}"
                );
            }
        };
        for hard in [true, false] {
            let mut cfg = TrainConfig {
                algo: Algo::Hccl,
                ..Default::default()
            };
            cfg.hccl.hard_attention = hard;
            let mut env = RoundupEnv::new(roundup_scenario("s2-simple-v3").unwrap()).unwrap();
            let (n, od, sd) = (env.n_uavs(), env.obs_dim(), env.state_dim());
            let mut h = Hccl::new(
                &cfg,
                &env,
                &crate::cpu_device(),
                ChaCha8Rng::seed_from_u64(5),
            );
            let mut rng = ChaCha8Rng::seed_from_u64(4);
            let mut actions = vec![0u8; n];
            env.reset(1).unwrap();
            let mut frames = vec![];
            for _ in 0..40 {
                frames.push((env.obs().to_vec(), env.comm().to_vec()));
                env.random_actions(&mut rng, &mut actions);
                env.step(&actions).unwrap();
            }
            let pool = crate::bench::batches(16, n, od, sd);
            let mut before: Vec<f32> = vec![];
            for round in 0..2 {
                let mut now = vec![];
                for (o, c) in frames.iter().step_by(13) {
                    let greedy = h.policy_logits(o, c, None);
                    close(&greedy, &old_route_logits(&h, o, c, None), "greedy");
                    let sampled = h.policy_logits(o, c, Some(&mut ChaCha8Rng::seed_from_u64(9)));
                    close(&sampled, &old_route_logits(&h, o, c, Some(9)), "sampled");
                    now.extend(greedy);
                }
                if round == 1 {
                    let moved = now
                        .iter()
                        .zip(&before)
                        .map(|(a, b)| (a - b).abs())
                        .fold(0.0, f32::max);
                    assert!(
                        moved > 1e-4,
                        "the update moved the logits by {moved} only (hard {hard})"
                    );
                }
                before = now;
                for b in pool.iter().take(3) {
                    h.update(b);
                }
            }
        }
    }
}
