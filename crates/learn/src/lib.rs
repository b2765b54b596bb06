//! # roundup-learn
//!
//! Multi-agent reinforcement learning for the roundup simulator, on burn (flex CPU backend
//! by default, chosen at run time through the `Device`).
//!
//! * [`nn`]: building blocks (MLP, seeded init, polyak updates, global-norm clipping,
//!   Gumbel-softmax ST, Gaussian KL).
//! * [`optim`]: Adam with global-norm clipping in one pass per parameter (burn's step,
//!   bit for bit, in burn's record format).
//! * [`replay`]: the replay buffer.
//! * [`q_learning`]: IDQN / VDN / QMIX / CommNet / NCC-VDN: one learner, pluggable agent
//!   network and mixer.
//! * [`maddpg`]: MADDPG with Gumbel straight-through actors.
//! * [`hccl`]: HCCL, the paper's method (dynamic communication, hierarchical cognitive
//!   consistency, opponent graph reasoning).
//! * [`fused`]: the fused Bi-LSTM recurrence of HCCL's hard attention (a burn backend
//!   extension for flex, with its backward).
//! * [`partition`]: balanced partitions of the UAVs into subtask groups.
//! * [`learner`]: the interface the training loop drives; [`registry`]: the one place an
//!   algorithm is registered; [`persist`]: saving, loading and the checkpoint layout.
//! * [`imitate`]: behaviour cloning / DAgger of the scripted heuristic from the UAVs'
//!   observations (does the observation suffice?).
//! * [`trainer`]: the training loop; [`eval`]: greedy evaluation; [`run`]: the run
//!   directory; [`memory`]: the memory estimate a run is admitted by.
#![warn(missing_docs)]

pub mod bench;
pub mod config;
pub mod error;
pub mod eval;
mod experiments;
pub mod fused;
pub mod fused_lstm;
pub mod fused_predictor;
pub mod hccl;
pub mod imitate;
pub mod learner;
pub mod maddpg;
pub mod memory;
pub mod metrics;
pub mod nn;
pub mod optim;
pub mod partition;
pub mod persist;
pub mod q_learning;
pub mod registry;
pub mod replay;
pub mod replay_pack;
pub mod run;
pub mod tensorboard;
pub mod trainer;

pub use config::{
    Algo, Assignment, CommNetConfig, HcclConfig, MaddpgConfig, NccConfig, QmixConfig, TargetMode,
    TrainConfig,
};
pub use error::{LearnError, Result};

pub use burn::prelude::Device;

/// The default training device: burn's flex CPU backend with autodiff.
pub fn cpu_device() -> Device {
    Device::flex().autodiff()
}
