//! # roundup-env
//!
//! The simulator of the HCCL paper ("Multi-UAV Roundup Inspired by Hierarchical Cognition
//! Consistency Learning Based on an Interaction Mechanism", Drones 2023): a 2D continuous
//! arena where UAVs must round up faster, evasive targets among obstacles (paper §5.1,
//! eqs. 35–41; the concrete defaults are those of the design spec §4.1–4.2).
//!
//! * [`RoundupEnv`]: one environment; [`BatchEnv`]: B environments stepped together.
//! * [`ScenarioConfig`]: every constant, loadable from TOML; [`registry`]: versioned ids.
//! * [`scripted`]: the `random` and `heuristic` UAV teams; [`unpin`]: a joint back-off
//!   from targets pinned at a wall, played over any team's actions.
//! * [`backoff`]: the wall test and the back-off move, and the optional sixth action that
//!   calls a back-off (`uav.backoff_call_steps`).
//! * [`mpe_tag`]: MPE `simple_tag`, reproducing `mpe2` 1.1.1 exactly (parity-tested).
//!
//! This crate has no neural-network dependency, so its tests build in seconds.
#![warn(missing_docs)]

pub mod backoff;
pub mod batch;
pub mod config;
pub mod env;
pub mod error;
pub mod limits;
pub mod mpe_tag;
pub mod neighbours;
pub mod physics;
pub mod record;
pub mod registry;
pub mod reward;
pub mod rng;
pub mod roundup;
pub mod scripted;
pub mod targets;
pub mod unpin;

pub use batch::BatchEnv;
pub use config::{PinProfile, ScenarioConfig, SuccessOn, TargetStrategy};
pub use env::{RoundupEnv, StepOutcome, N_ACTIONS};
pub use error::{EnvError, Result};
