//! What the training loop needs from an algorithm, so one loop serves them all.

use std::path::Path;

use burn::module::Module;
use burn::optim::{ModuleOptimizer, OptimizerRecord};
use burn::store::{BurnpackStore, ModuleSnapshot, SafetensorsStore};
use rand_chacha::ChaCha8Rng;
use roundup_env::RoundupEnv;

use crate::config::{Algo, TrainConfig};
use crate::error::{LearnError, Result};
use crate::maddpg::Maddpg;
use crate::metrics::Metrics;
use crate::q_learning::QLearner;
use crate::replay::Batch;
use crate::Device;

/// A learning algorithm as seen by the training loop.
pub trait Learner {
    /// Actions for one joint observation `[N, obs_dim]` with comm adjacency `[N, N]`.
    /// `epsilon` is the training episode's exploration rate (ε-greedy methods use it,
    /// stochastic policies explore whenever it is > 0); 0 means greedy evaluation.
    fn act(&self, obs: &[f32], comm: &[u8], epsilon: f64, rng: &mut ChaCha8Rng, out: &mut [u8]);
    /// One gradient update on `batch`; returns its metrics.
    fn update(&mut self, batch: &Batch) -> Metrics;
    /// Called after every training episode (1-based count), e.g. for hard target copies.
    fn end_episode(&mut self, episode: usize);
    /// Gradient updates taken so far.
    fn updates(&self) -> u64;
    /// Saves the weights atomically (safetensors).
    fn save(&self, path: &Path) -> Result<()>;
    /// Loads weights written by [`Learner::save`].
    fn load(&mut self, path: &Path) -> Result<()>;
    /// Writes everything needed to continue training bit for bit into the directory `dir`:
    /// online and target weights (with their parameter ids), optimiser state, internal random
    /// streams and counters.
    fn save_checkpoint(&self, dir: &Path) -> Result<()>;
    /// Restores what [`Learner::save_checkpoint`] wrote.
    fn load_checkpoint(&mut self, dir: &Path) -> Result<()>;
    /// The agents' local cognition means `[N, d_c]` for one joint observation, for learners
    /// that have one (HCCL); `None` otherwise.
    fn local_cognition(&self, _obs: &[f32], _comm: &[u8]) -> Option<Vec<f32>> {
        None
    }
}

fn bad(path: &Path, detail: String) -> LearnError {
    LearnError::BadRun {
        path: path.display().to_string(),
        detail,
    }
}

/// Saves a module with burn's burnpack store, which, unlike safetensors, keeps the parameter
/// ids that the optimiser state is keyed by.
pub fn save_pack<M: Module + ModuleSnapshot>(m: &M, path: &Path) -> Result<()> {
    let mut store = BurnpackStore::from_file(path)
        .auto_extension(false)
        .overwrite(true);
    m.save_into(&mut store)
        .map_err(|e| bad(path, format!("cannot save module: {e:?}")))
}

/// Loads a module saved by [`save_pack`] into a copy of `m` (parameter ids included).
pub fn load_pack<M: Module + ModuleSnapshot + Clone>(m: &M, path: &Path) -> Result<M> {
    if !path.exists() {
        return Err(bad(path, "missing from the checkpoint".into()));
    }
    let mut store = BurnpackStore::from_file(path).auto_extension(false);
    let mut out = m.clone();
    out.load_from(&mut store)
        .map_err(|e| bad(path, format!("cannot load module: {e:?}")))?;
    Ok(out)
}

/// Saves an optimiser's state (Adam moments and step counts).
pub fn save_optim(o: &ModuleOptimizer, path: &Path) -> Result<()> {
    o.to_record()
        .save(path)
        .map_err(|e| bad(path, format!("cannot save optimiser state: {e:?}")))
}

/// Restores an optimiser's state saved by [`save_optim`].
pub fn load_optim(o: ModuleOptimizer, path: &Path) -> Result<ModuleOptimizer> {
    let record = OptimizerRecord::load(path)
        .map_err(|e| bad(path, format!("cannot load optimiser state: {e:?}")))?;
    Ok(o.load_record(record))
}

/// Writes a small JSON state file.
pub fn save_json<T: serde::Serialize>(v: &T, path: &Path) -> Result<()> {
    let text = serde_json::to_string_pretty(v).map_err(|e| bad(path, e.to_string()))?;
    crate::run::write_atomic(path, text.as_bytes())
}

/// Reads a JSON state file written by [`save_json`].
pub fn load_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T> {
    let text = std::fs::read_to_string(path).map_err(|e| bad(path, e.to_string()))?;
    serde_json::from_str(&text).map_err(|e| bad(path, e.to_string()))
}

/// Saves a module atomically with burn's safetensors store.
pub fn save_module<M: Module + ModuleSnapshot>(m: &M, path: &Path) -> Result<()> {
    let mut store = SafetensorsStore::from_file(path).overwrite(true);
    m.save_into(&mut store).map_err(|e| LearnError::BadRun {
        path: path.display().to_string(),
        detail: format!("cannot save weights: {e:?}"),
    })
}

/// Loads a module saved by [`save_module`] into a copy of `m`.
pub fn load_module<M: Module + ModuleSnapshot + Clone>(m: &M, path: &Path) -> Result<M> {
    if !path.exists() {
        return Err(LearnError::BadRun {
            path: path.display().to_string(),
            detail: "no weights file".into(),
        });
    }
    let mut store = SafetensorsStore::from_file(path);
    let mut out = m.clone();
    out.load_from(&mut store).map_err(|e| LearnError::BadRun {
        path: path.display().to_string(),
        detail: format!("cannot load weights: {e:?}"),
    })?;
    Ok(out)
}

/// Builds the learner of `cfg.algo` for the environment's sizes.
pub fn build(
    cfg: &TrainConfig,
    env: &RoundupEnv,
    device: &Device,
    init_rng: ChaCha8Rng,
) -> Box<dyn Learner> {
    let (n, od, sd) = (env.n_uavs(), env.obs_dim(), env.state_dim());
    match cfg.algo {
        Algo::Maddpg => Box::new(Maddpg::new(cfg, n, od, sd, device, init_rng)),
        Algo::Hccl => Box::new(crate::hccl::Hccl::new(cfg, env, device, init_rng)),
        _ => Box::new(QLearner::new(cfg, n, od, sd, device, init_rng)),
    }
}
