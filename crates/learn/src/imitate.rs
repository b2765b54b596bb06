//! Behaviour cloning and DAgger of the scripted heuristic team from the UAVs' own
//! observations (issue 9, "are the observations enough?").
//!
//! The heuristic (spec §4.8) reads the true world state; the learners see only `o_i`
//! (spec §4.2: own state, UAVs within R_comm, targets and obstacles within R_det). If a
//! policy of the learners' form — the shared agent MLP `[o_i; onehot(i)] → 64 → 64 → 5` of
//! VDN — can imitate the heuristic's actions well enough to round the targets up, the
//! observations suffice and the learners' problem is credit assignment and exploration; if
//! not, something the heuristic uses is missing from `o_i`.
//!
//! Iteration 0 rolls out the heuristic and records `(o_i, a_i*)`; iteration k ≥ 1 (DAgger,
//! Ross et al. 2011) rolls out the current policy, mixed with the heuristic with
//! probability `β_k = beta0^k` per step, and labels every visited state with the
//! heuristic's action there. After each iteration the policy is trained by cross entropy on
//! the aggregate and evaluated greedily on the fixed evaluation seeds of the learners.

use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::prelude::*;
use burn::tensor::activation::log_softmax;
use burn::tensor::{Int, TensorData};
use rand::RngExt;
use roundup_env::rng::{mix_seed, stream, Stream};
use roundup_env::scripted::{HeuristicTeam, Team};
use roundup_env::{RoundupEnv, ScenarioConfig, N_ACTIONS};
use serde::{Deserialize, Serialize};

use crate::error::{LearnError, Result};
use crate::eval::evaluate_policy;
use crate::nn::{tensor2, to_vec, with_ids, xavier_init, Mlp};
use crate::persist::save_module;
use crate::q_learning::{AgentNet, QNets};
use crate::run::EvalResult;

/// Settings of an imitation run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ImitateConfig {
    /// Seed of the collection episodes, the mixing coin and the network initialisation.
    pub seed: u64,
    /// DAgger iterations after the behaviour-cloning one (0 = behaviour cloning only).
    pub dagger_iters: usize,
    /// Episodes collected per iteration.
    pub episodes: usize,
    /// Gradient steps after each iteration, on minibatches from the aggregate.
    pub steps: usize,
    /// Minibatch size in (UAV, step) rows.
    pub batch_size: usize,
    /// Adam learning rate.
    pub lr: f64,
    /// Hidden width of the agent MLP (the learners' 64).
    pub hidden: usize,
    /// β of DAgger's first policy iteration; iteration k uses `beta0^k`.
    pub beta0: f64,
    /// Greedy evaluation episodes after each iteration.
    pub eval_episodes: usize,
}

impl Default for ImitateConfig {
    fn default() -> Self {
        Self {
            seed: 0,
            dagger_iters: 4,
            episodes: 100,
            steps: 4000,
            batch_size: 256,
            lr: 1e-3,
            hidden: 64,
            beta0: 0.5,
            eval_episodes: 200,
        }
    }
}

impl ImitateConfig {
    fn validate(&self) -> Result<()> {
        let bad = |field: &str, value: String, allowed: &str| LearnError::InvalidConfig {
            field: field.into(),
            value,
            allowed: allowed.into(),
        };
        for (f, v) in [
            ("episodes", self.episodes),
            ("steps", self.steps),
            ("batch_size", self.batch_size),
            ("hidden", self.hidden),
            ("eval_episodes", self.eval_episodes),
        ] {
            if !(1..=1_000_000).contains(&v) {
                return Err(bad(f, v.to_string(), "an integer in [1, 1000000]"));
            }
        }
        if !(self.lr > 0.0 && self.lr < 1.0) {
            return Err(bad("lr", self.lr.to_string(), "a number in (0, 1)"));
        }
        if !(0.0..=1.0).contains(&self.beta0) {
            return Err(bad("beta0", self.beta0.to_string(), "a number in [0, 1]"));
        }
        if self.dagger_iters > 100 {
            return Err(bad(
                "dagger_iters",
                self.dagger_iters.to_string(),
                "an integer in [0, 100]",
            ));
        }
        Ok(())
    }
}

/// What one iteration gave.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IterReport {
    /// 0 = behaviour cloning, k ≥ 1 = DAgger iteration k.
    pub iter: usize,
    /// β of the collection (1 = the heuristic acted).
    pub beta: f64,
    /// Labelled rows in the aggregate.
    pub rows: usize,
    /// Agreement with the heuristic's labels on the aggregate after training.
    pub train_accuracy: f64,
    /// Success of the collection episodes' acting team (heuristic or mixture).
    pub collect_success: f64,
    /// Greedy evaluation of the policy alone.
    pub eval: EvalResult,
}

struct Policy {
    net: Mlp,
    /// `net` without autodiff, refreshed after each training phase (acting and evaluation
    /// read it every step).
    acting: Mlp,
    n: usize,
    od: usize,
    device: Device,
}

impl Policy {
    fn greedy(&self, obs: &[f32], out: &mut [u8]) {
        let x = tensor2(
            &with_ids(obs, self.n, self.n, self.od),
            self.n,
            self.od + self.n,
            &self.device,
        );
        let logits = to_vec(self.acting.forward(x));
        for (i, a) in out.iter_mut().enumerate() {
            let row = &logits[i * N_ACTIONS..(i + 1) * N_ACTIONS];
            *a = (0..N_ACTIONS)
                .max_by(|&x, &y| row[x].total_cmp(&row[y]))
                .unwrap_or(0) as u8;
        }
    }
}

/// Runs behaviour cloning then `dagger_iters` DAgger iterations on `scenario` (scripted
/// targets); `report` is called after each iteration.
///
/// With `save_model`, the final policy is written there as the weights of a VDN/IDQN learner
/// (its agent network, no mixer), which `init_weights` of a training run loads: the cloned
/// policy's logits become the initial Q-values, so its greedy policy is the clone's.
pub fn imitate(
    cfg: &ImitateConfig,
    scenario: &ScenarioConfig,
    device: &Device,
    save_model: Option<&std::path::Path>,
    report: &mut dyn FnMut(&IterReport),
) -> Result<Vec<IterReport>> {
    cfg.validate()?;
    let mut env = RoundupEnv::new(scenario.clone())?;
    let (n, od) = (env.n_uavs(), env.obs_dim());
    let width = od + n;
    // Before anything is allocated: the MLP (parameters, gradients, Adam moments, autodiff
    // spares: 8 copies), a minibatch's activations, and the aggregate of every iteration's rows.
    let h = cfg.hidden as u128;
    let params = (width as u128 + h + N_ACTIONS as u128 + 2) * h;
    let rows = (cfg.dagger_iters as u128 + 1)
        * cfg.episodes as u128
        * scenario.max_steps as u128
        * n as u128;
    let bytes = 4 * (8 * params + 8 * cfg.batch_size as u128 * (width as u128 + 2 * h))
        + rows * (4 * width as u128 + 1);
    roundup_env::limits::check_fits(
        "hidden / episodes",
        format!("{} / {}", cfg.hidden, cfg.episodes),
        bytes,
    )?;
    let net = xavier_init(
        Mlp::new(&[width, cfg.hidden, cfg.hidden, N_ACTIONS], device),
        stream(mix_seed(cfg.seed, 11), Stream::Policy),
    );
    let mut policy = Policy {
        acting: net.valid(),
        net,
        n,
        od,
        device: device.clone(),
    };
    let mut optim: ModuleOptimizer = AdamConfig::new().init();
    let mut coin = stream(mix_seed(cfg.seed, 12), Stream::Policy);
    let mut sampler = stream(mix_seed(cfg.seed, 13), Stream::Policy);
    let mut expert = HeuristicTeam::new();
    let (mut xs, mut ys): (Vec<f32>, Vec<i64>) = (vec![], vec![]);
    let (mut labels, mut own) = (vec![0u8; n], vec![0u8; n]);
    let mut reports = vec![];
    for iter in 0..=cfg.dagger_iters {
        let beta = cfg.beta0.powi(iter as i32);
        let mut wins = 0usize;
        for e in 0..cfg.episodes {
            env.reset(mix_seed(cfg.seed, (iter * cfg.episodes + e) as u64))?;
            expert.reset(&env);
            loop {
                expert.act(&env, &mut labels);
                xs.extend_from_slice(&with_ids(env.obs(), n, n, od));
                ys.extend(labels.iter().map(|&a| a as i64));
                let act = if coin.random::<f64>() < beta {
                    &labels
                } else {
                    policy.greedy(env.obs(), &mut own);
                    &own
                };
                let out = env.step(act)?;
                if out.done() {
                    wins += out.terminal as usize;
                    break;
                }
            }
        }
        let rows = ys.len();
        for _ in 0..cfg.steps {
            let idx: Vec<usize> = (0..cfg.batch_size)
                .map(|_| sampler.random_range(0..rows))
                .collect();
            let mut bx = Vec::with_capacity(cfg.batch_size * width);
            for &i in &idx {
                bx.extend_from_slice(&xs[i * width..(i + 1) * width]);
            }
            let by: Vec<i64> = idx.iter().map(|&i| ys[i]).collect();
            let x = tensor2(&bx, cfg.batch_size, width, device);
            let y = Tensor::<2, Int>::from_data(TensorData::new(by, [cfg.batch_size, 1]), device);
            let logp = log_softmax(policy.net.forward(x), 1);
            let loss = logp.gather(1, y).mean().neg();
            let grads = GradientsParams::from_grads(loss.backward(), &policy.net);
            policy.net = optim.step(cfg.lr, policy.net, grads);
        }
        policy.acting = policy.net.valid();
        // Agreement on the aggregate, in chunks.
        let mut agree = 0usize;
        let chunk = 8192;
        let valid = &policy.acting;
        for start in (0..rows).step_by(chunk) {
            let end = (start + chunk).min(rows);
            let x = tensor2(&xs[start * width..end * width], end - start, width, device);
            let logits = to_vec(valid.forward(x));
            for (r, row) in logits.chunks(N_ACTIONS).enumerate() {
                let a = (0..N_ACTIONS)
                    .max_by(|&p, &q| row[p].total_cmp(&row[q]))
                    .unwrap_or(0);
                agree += (a as i64 == ys[start + r]) as usize;
            }
        }
        let rep = IterReport {
            iter,
            beta,
            rows,
            train_accuracy: agree as f64 / rows as f64,
            collect_success: wins as f64 / cfg.episodes as f64,
            eval: evaluate_policy(scenario, cfg.eval_episodes, None, &mut |env, _, out| {
                policy.greedy(env.obs(), out)
            })?,
        };
        report(&rep);
        reports.push(rep);
    }
    if let Some(path) = save_model {
        let nets = QNets {
            agent: AgentNet::Mlp(policy.acting.clone()),
            mixer: None,
        };
        save_module(&nets, path)?;
    }
    Ok(reports)
}
