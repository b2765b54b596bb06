//! `roundup._core`: the roundup simulator (`roundup-env`) for Python. The Python package
//! (`python/roundup`) builds the PettingZoo `ParallelEnv` and the batched `VectorEnv` on top.
//!
//! Arrays cross the boundary as little-endian byte strings of the simulator's own contiguous
//! buffers (`[N, obs_dim]` f32, `[B, N, obs_dim]` f32, …): one copy per call, none per agent,
//! and `numpy.frombuffer` on the Python side; so the module needs no numpy at build time.

use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyBytes;
use roundup_env::record::EpisodeRecord;
use roundup_env::registry::{roundup_scenario, DEFAULT_SCENARIO, SCENARIOS};
use roundup_env::reward::COMPONENT_NAMES;
use roundup_env::{BatchEnv, EnvError, RoundupEnv, ScenarioConfig};
use roundup_learn::learner::Learner;

fn err(e: EnvError) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// The roundup scenario `scenario` (a registered id or a `.toml` path) with `key=value`
/// overrides, as the CLI's `--set` / `--scenario-set` apply them.
fn resolve(scenario: &str, overrides: &[String]) -> PyResult<ScenarioConfig> {
    roundup_scenario(scenario)
        .and_then(|c| c.with_overrides(overrides))
        .map_err(err)
}

fn f32_bytes<'py>(py: Python<'py>, v: &[f32]) -> Bound<'py, PyBytes> {
    PyBytes::new_with(py, 4 * v.len(), |buf| {
        for (dst, x) in buf.chunks_exact_mut(4).zip(v) {
            dst.copy_from_slice(&x.to_le_bytes());
        }
        Ok(())
    })
    .expect("writing into a fresh bytes object cannot fail")
}

fn bool_bytes<'py>(py: Python<'py>, v: &[bool]) -> Bound<'py, PyBytes> {
    let b: Vec<u8> = v.iter().map(|&x| x as u8).collect();
    PyBytes::new(py, &b)
}

/// One roundup environment (6 UAVs against 2 targets on the default scenario, …).
#[pyclass(module = "roundup._core")]
struct Env {
    env: RoundupEnv,
    /// The positions of the episode so far, kept only while recording is on (it is what
    /// `frame` draws: paths, captures, current positions).
    record: Option<EpisodeRecord>,
    recording: bool,
}

#[pymethods]
impl Env {
    #[new]
    #[pyo3(signature = (scenario = DEFAULT_SCENARIO, overrides = Vec::new()))]
    fn new(scenario: &str, overrides: Vec<String>) -> PyResult<Self> {
        let cfg = resolve(scenario, &overrides)?;
        Ok(Self {
            env: RoundupEnv::new(cfg).map_err(err)?,
            record: None,
            recording: false,
        })
    }

    /// Records positions from the next `reset` on (for `frame`); off by default, so that
    /// episodes nobody draws cost nothing.
    fn set_recording(&mut self, on: bool) {
        self.recording = on;
        if !on {
            self.record = None;
        }
    }

    /// Starts an episode from `seed` (the CLI resets episode e of `--seed S` from
    /// `mix_seed(S, e)`).
    fn reset(&mut self, seed: u64) -> PyResult<()> {
        self.env.reset(seed).map_err(err)?;
        self.record = self.recording.then(|| EpisodeRecord::start(&self.env));
        Ok(())
    }

    /// One step with the UAVs' actions (`N` bytes, each in 0..5); returns
    /// `(terminal, truncated, captured_now)`.
    fn step(&mut self, actions: &[u8]) -> PyResult<(bool, bool, usize)> {
        let out = self.env.step(actions).map_err(err)?;
        if let Some(r) = self.record.as_mut() {
            r.push(&self.env);
        }
        Ok((out.terminal, out.truncated, out.captured_now))
    }

    /// The CLI's trajectory figure of the episode so far (`roundup simulate --render`'s
    /// `trajectory.png`), `width`×`height` RGB bytes, row-major from the top-left.
    #[pyo3(signature = (width = 480, height = 480))]
    fn frame<'py>(
        &self,
        py: Python<'py>,
        width: u32,
        height: u32,
    ) -> PyResult<Bound<'py, PyBytes>> {
        let rec = self.record.as_ref().ok_or_else(|| {
            PyValueError::new_err("no episode recorded: call set_recording(True), then reset")
        })?;
        let title = format!("{} · t = {}", rec.scenario, rec.steps());
        let rgb = roundup_render::frame_rgb(rec, &title, width, height)
            .map_err(|e| PyValueError::new_err(e.to_string()))?;
        Ok(PyBytes::new(py, &rgb))
    }

    /// Observations, f32 `[N, obs_dim]`.
    fn obs<'py>(&self, py: Python<'py>) -> Bound<'py, PyBytes> {
        f32_bytes(py, self.env.obs())
    }
    /// Global state, f32 `[state_dim]`.
    fn state<'py>(&self, py: Python<'py>) -> Bound<'py, PyBytes> {
        f32_bytes(py, self.env.state())
    }
    /// Rewards of the last step, f32 `[N]` (R_ex of eq. 36).
    fn rewards<'py>(&self, py: Python<'py>) -> Bound<'py, PyBytes> {
        f32_bytes(py, self.env.rewards())
    }
    /// Communication adjacency, u8 `[N, N]`.
    fn comm<'py>(&self, py: Python<'py>) -> Bound<'py, PyBytes> {
        PyBytes::new(py, self.env.comm())
    }
    /// Target visibility, u8 `[N, K]`.
    fn visible<'py>(&self, py: Python<'py>) -> Bound<'py, PyBytes> {
        PyBytes::new(py, self.env.visible())
    }
    /// Which targets are still active, u8 `[K]`.
    fn active<'py>(&self, py: Python<'py>) -> Bound<'py, PyBytes> {
        bool_bytes(py, self.env.active())
    }
    /// Reward components of the last step per UAV, in `component_names()` order (unweighted).
    fn components(&self) -> Vec<Vec<f64>> {
        self.env
            .components()
            .iter()
            .map(|c| c.to_array().to_vec())
            .collect()
    }
    /// The step at which each target was rounded up (None while active).
    fn captured_at(&self) -> Vec<Option<usize>> {
        self.env.captured_at().to_vec()
    }
    /// Positions `(uavs, targets, obstacles)`, each a list of `(x, y)`.
    #[allow(clippy::type_complexity)]
    fn positions(&self) -> (Vec<(f64, f64)>, Vec<(f64, f64)>, Vec<(f64, f64)>) {
        let l = |v: &[[f64; 2]]| v.iter().map(|p| (p[0], p[1])).collect();
        (
            l(self.env.uav_pos()),
            l(self.env.target_pos()),
            l(self.env.obstacle_pos()),
        )
    }
    /// Body radii `(uav, target, obstacle)`.
    fn radii(&self) -> (f64, f64, f64) {
        let c = self.env.config();
        (c.uav.radius, c.target.radius, c.obstacle.radius)
    }
    /// The resolved scenario as TOML.
    fn scenario_toml(&self) -> String {
        self.env.config().to_toml_string()
    }
    #[getter]
    fn scenario_id(&self) -> String {
        self.env.config().id.clone()
    }
    #[getter]
    fn t(&self) -> usize {
        self.env.t()
    }
    #[getter]
    fn n_uavs(&self) -> usize {
        self.env.n_uavs()
    }
    /// Actions per UAV: 5 moves, 6 with the call action (`uav.backoff_call_steps`).
    #[getter]
    fn n_actions(&self) -> usize {
        self.env.n_actions()
    }
    #[getter]
    fn n_targets(&self) -> usize {
        self.env.n_targets()
    }
    #[getter]
    fn n_obstacles(&self) -> usize {
        self.env.n_obstacles()
    }
    #[getter]
    fn obs_dim(&self) -> usize {
        self.env.obs_dim()
    }
    #[getter]
    fn state_dim(&self) -> usize {
        self.env.state_dim()
    }
    #[getter]
    fn max_steps(&self) -> usize {
        self.env.config().max_steps
    }
    #[getter]
    fn arena_half_width(&self) -> f64 {
        self.env.config().world.half_width
    }
}

/// `num_envs` roundup environments stepped together with auto-reset (environment b's
/// episode e is reset from `mix_seed(seed, b·2³² + e)`), stepped on all cores.
#[pyclass(module = "roundup._core")]
struct VectorEnv {
    batch: BatchEnv,
    n: usize,
    a: usize,
    od: usize,
    sd: usize,
}

#[pymethods]
impl VectorEnv {
    #[new]
    #[pyo3(signature = (scenario = DEFAULT_SCENARIO, num_envs = 1, seed = 0, overrides = Vec::new(), parallel = true))]
    fn new(
        scenario: &str,
        num_envs: usize,
        seed: u64,
        overrides: Vec<String>,
        parallel: bool,
    ) -> PyResult<Self> {
        let cfg = resolve(scenario, &overrides)?;
        if parallel {
            // rayon hangs or panics on a thread count far beyond the machine.
            roundup_env::limits::check_thread_env().map_err(err)?;
        }
        let proto = RoundupEnv::new(cfg.clone()).map_err(err)?;
        Ok(Self {
            batch: BatchEnv::new(&cfg, num_envs, seed, parallel).map_err(err)?,
            n: proto.n_uavs(),
            a: proto.n_actions(),
            od: proto.obs_dim(),
            sd: proto.state_dim(),
        })
    }

    /// Steps every environment with `[B, N]` actions (row-major bytes); ended ones reset.
    fn step(&mut self, actions: &[u8]) -> PyResult<()> {
        self.batch.step(actions).map_err(err)
    }
    /// Observations f32 `[B, N, obs_dim]` (after any auto-reset).
    fn obs<'py>(&self, py: Python<'py>) -> Bound<'py, PyBytes> {
        f32_bytes(py, self.batch.obs())
    }
    /// Global states f32 `[B, state_dim]`.
    fn state<'py>(&self, py: Python<'py>) -> Bound<'py, PyBytes> {
        f32_bytes(py, self.batch.state())
    }
    /// Rewards of the last step f32 `[B, N]`.
    fn rewards<'py>(&self, py: Python<'py>) -> Bound<'py, PyBytes> {
        f32_bytes(py, self.batch.rewards())
    }
    /// Terminal flags of the last step u8 `[B]` (all targets rounded up).
    fn terminal<'py>(&self, py: Python<'py>) -> Bound<'py, PyBytes> {
        bool_bytes(py, self.batch.terminal())
    }
    /// Truncation flags of the last step u8 `[B]` (time limit).
    fn truncated<'py>(&self, py: Python<'py>) -> Bound<'py, PyBytes> {
        bool_bytes(py, self.batch.truncated())
    }
    /// Episodes that ended in the last step: `(env index, success, steps, mean return)`.
    fn ended(&self) -> Vec<(usize, bool, usize, f64)> {
        self.batch
            .ended()
            .iter()
            .enumerate()
            .filter_map(|(i, e)| e.map(|e| (i, e.success, e.steps, e.mean_return)))
            .collect()
    }
    #[getter]
    fn num_envs(&self) -> usize {
        self.batch.len()
    }
    #[getter]
    fn n_uavs(&self) -> usize {
        self.n
    }
    /// Actions per UAV: 5 moves, 6 with the call action (`uav.backoff_call_steps`).
    #[getter]
    fn n_actions(&self) -> usize {
        self.a
    }
    #[getter]
    fn obs_dim(&self) -> usize {
        self.od
    }
    #[getter]
    fn state_dim(&self) -> usize {
        self.sd
    }
}

/// MPE `simple_tag` (`mpe-tag-v0`, reproducing `mpe2` 1.1.1): adversaries first, then good
/// agents, as mpe2 orders them.
#[pyclass(module = "roundup._core")]
struct MpeTag {
    env: roundup_env::mpe_tag::MpeTag,
}

#[pymethods]
impl MpeTag {
    #[new]
    #[pyo3(signature = (adversaries = 3, good = 1, obstacles = 2, max_cycles = 25))]
    fn new(adversaries: usize, good: usize, obstacles: usize, max_cycles: usize) -> PyResult<Self> {
        let cfg = roundup_env::mpe_tag::MpeTagConfig {
            adversaries,
            good,
            obstacles,
            max_cycles,
        };
        Ok(Self {
            env: roundup_env::mpe_tag::MpeTag::new(cfg).map_err(err)?,
        })
    }

    /// Starts an episode from `seed` (this crate's stream, not numpy's).
    fn reset(&mut self, seed: u64) {
        self.env.reset(seed)
    }

    /// One step with discrete actions (one byte per agent: 0 no-op, 1 −x, 2 +x, 3 −y, 4 +y);
    /// returns whether the episode is truncated (`max_cycles` reached).
    fn step(&mut self, actions: &[u8]) -> PyResult<bool> {
        self.env.step_discrete(actions).map_err(err)
    }

    /// Observation of agent `i`, f32 `[obs_dims[i]]`.
    fn obs<'py>(&self, py: Python<'py>, i: usize) -> PyResult<Bound<'py, PyBytes>> {
        if i >= self.env.n_agents() {
            return Err(PyValueError::new_err(format!(
                "agent index {i}: allowed 0..{}",
                self.env.n_agents()
            )));
        }
        Ok(f32_bytes(py, self.env.obs(i)))
    }
    /// Every observation concatenated in agent order (mpe2's `state()`).
    fn state<'py>(&self, py: Python<'py>) -> Bound<'py, PyBytes> {
        f32_bytes(py, self.env.all_obs())
    }
    /// Rewards of the last step, in agent order.
    fn rewards(&self) -> Vec<f64> {
        self.env.rewards().to_vec()
    }
    /// Positions of the agents, then of the landmarks.
    fn positions(&self) -> Vec<(f64, f64)> {
        self.env.positions().iter().map(|p| (p[0], p[1])).collect()
    }
    #[getter]
    fn obs_dims(&self) -> Vec<usize> {
        (0..self.env.n_agents())
            .map(|i| self.env.obs_dim(i))
            .collect()
    }
    #[getter]
    fn n_adversaries(&self) -> usize {
        self.env.config().adversaries
    }
    #[getter]
    fn n_agents(&self) -> usize {
        self.env.n_agents()
    }
    #[getter]
    fn max_cycles(&self) -> usize {
        self.env.config().max_cycles
    }
    #[getter]
    fn t(&self) -> usize {
        self.env.t()
    }
}

/// `(id, description)` of every registered scenario.
#[pyfunction]
fn scenarios() -> Vec<(&'static str, &'static str)> {
    SCENARIOS.to_vec()
}

/// The reset seed of episode `index` under master seed `seed` (as the CLI derives it).
#[pyfunction]
fn mix_seed(seed: u64, index: u64) -> u64 {
    roundup_env::rng::mix_seed(seed, index)
}

/// Names of the reward components, in the order of `Env.components()`.
#[pyfunction]
fn component_names() -> Vec<&'static str> {
    COMPONENT_NAMES.to_vec()
}

/// A trained team loaded from a run directory of `roundup train` (or a model directory of
/// `models/`): its learner acts on joint observations as `roundup eval` plays it (verified
/// weights, the run's own config).
#[pyclass(module = "roundup._core", unsendable)]
struct Team {
    learner: Box<dyn Learner>,
    n: usize,
    obs_dim: usize,
    algo: String,
    scenario: String,
    rng: rand_chacha::ChaCha8Rng,
}

#[pymethods]
impl Team {
    #[new]
    fn new(path: &str, seed: u64) -> PyResult<Self> {
        let device = roundup_learn::cpu_device();
        let (cfg, scenario, learner, _targets) =
            roundup_learn::trainer::load_trained(std::path::Path::new(path), &device)
                .map_err(|e| PyValueError::new_err(e.to_string()))?;
        let env = RoundupEnv::new(scenario.clone()).map_err(err)?;
        Ok(Self {
            learner,
            n: env.n_uavs(),
            obs_dim: env.obs_dim(),
            algo: cfg.algo.name().into(),
            scenario: scenario.id.clone(),
            rng: roundup_env::rng::stream(seed, roundup_env::rng::Stream::Policy),
        })
    }

    /// Actions of `b` joint observations: `obs` `[B, N, obs_dim]` little-endian f32 bytes,
    /// `comm` `[B, N, N]` u8 bytes (the communication adjacency); `epsilon` as `roundup eval
    /// --epsilon` (0 = greedy). Returns `[B, N]` actions.
    fn act(&mut self, obs: &[u8], comm: &[u8], b: usize, epsilon: f64) -> PyResult<Vec<u8>> {
        let (n, od) = (self.n, self.obs_dim);
        if obs.len() != 4 * b * n * od || comm.len() != b * n * n {
            return Err(PyValueError::new_err(format!(
                "obs must be [{b}, {n}, {od}] float32 and comm [{b}, {n}, {n}] uint8"
            )));
        }
        let o: Vec<f32> = obs
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        let mut out = vec![0u8; b * n];
        for i in 0..b {
            self.learner.act(
                &o[i * n * od..(i + 1) * n * od],
                &comm[i * n * n..(i + 1) * n * n],
                epsilon,
                &mut self.rng,
                &mut out[i * n..(i + 1) * n],
            );
        }
        Ok(out)
    }

    #[getter]
    fn n_agents(&self) -> usize {
        self.n
    }
    #[getter]
    fn obs_dim(&self) -> usize {
        self.obs_dim
    }
    #[getter]
    fn algo(&self) -> String {
        self.algo.clone()
    }
    #[getter]
    fn scenario_id(&self) -> String {
        self.scenario.clone()
    }
}

/// The native module.
#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Env>()?;
    m.add_class::<VectorEnv>()?;
    m.add_class::<MpeTag>()?;
    m.add_class::<Team>()?;
    m.add("EVAL_SEED", roundup_learn::eval::EVAL_SEED)?;
    m.add_function(wrap_pyfunction!(scenarios, m)?)?;
    m.add_function(wrap_pyfunction!(mix_seed, m)?)?;
    m.add_function(wrap_pyfunction!(component_names, m)?)?;
    m.add("N_ACTIONS", roundup_env::N_ACTIONS)?;
    m.add("DEFAULT_SCENARIO", DEFAULT_SCENARIO)?;
    m.add("VERSION", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
