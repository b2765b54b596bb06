//! The one place an algorithm is registered (as `roundup_env::registry` is for scenarios):
//! the learner of each [`Algo`] and the learner of co-trained targets. See docs/learn.md,
//! "Adding an algorithm".

use rand_chacha::ChaCha8Rng;
use roundup_env::rng::{mix_seed, stream, Stream};
use roundup_env::RoundupEnv;

use crate::config::{Algo, TrainConfig};
use crate::learner::Learner;
use crate::maddpg::Maddpg;
use crate::q_learning::{Mixer, QLearner};
use crate::Device;

/// Builds the learner of `cfg.algo` for the environment's sizes.
pub fn build(
    cfg: &TrainConfig,
    env: &RoundupEnv,
    device: &Device,
    init_rng: ChaCha8Rng,
) -> Box<dyn Learner> {
    let (n, od, sd) = (env.n_uavs(), env.obs_dim(), env.state_dim());
    let value = |mixer| -> Box<dyn Learner> {
        Box::new(QLearner::with_actions(
            cfg,
            mixer,
            n,
            env.n_actions(),
            od,
            sd,
            device,
            init_rng.clone(),
        ))
    };
    match cfg.algo {
        Algo::Idqn | Algo::CommNet => value(Mixer::None),
        Algo::Vdn | Algo::NccVdn => value(Mixer::Sum),
        Algo::Qmix => value(Mixer::Qmix),
        Algo::Maddpg => Box::new(Maddpg::new(
            cfg,
            n,
            env.n_actions(),
            od,
            sd,
            device,
            init_rng,
        )),
        Algo::Hccl => Box::new(crate::hccl::Hccl::new(cfg, env, device, init_rng)),
    }
}

/// The training config of the target learner: MADDPG with the run's common settings.
fn target_config(cfg: &TrainConfig) -> TrainConfig {
    TrainConfig {
        algo: Algo::Maddpg,
        ..cfg.clone()
    }
}

/// The MADDPG learner of the K targets (observations `target_obs`, the global state).
pub fn build_target_learner(
    cfg: &TrainConfig,
    env: &RoundupEnv,
    device: &Device,
) -> Box<dyn Learner> {
    Box::new(Maddpg::new(
        &target_config(cfg),
        env.n_targets(),
        roundup_env::N_ACTIONS,
        env.target_obs_dim(),
        env.state_dim(),
        device,
        stream(mix_seed(cfg.seed, 6), Stream::Policy),
    ))
}
