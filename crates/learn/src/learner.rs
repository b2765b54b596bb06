//! What the training loop needs from an algorithm, so one loop serves them all. Only the
//! trait lives here; saving helpers are in [`crate::persist`], the algorithm registry in
//! [`crate::registry`].

use std::path::Path;

use rand_chacha::ChaCha8Rng;

use crate::error::Result;
use crate::metrics::Metrics;
use crate::replay::Batch;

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
