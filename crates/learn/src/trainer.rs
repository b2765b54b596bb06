//! The one training loop of every algorithm (spec §4.5, A40), and greedy evaluation.
//!
//! rollout (ε-greedy; the learnability study's switches enter through one hook,
//! [`crate::experiments`]) → replay → one update every `train_every`
//! steps after `warmup` → the learner's end-of-episode work (hard target copies every
//! `target_update_episodes`) → greedy evaluation every `eval_every`
//! episodes on fixed evaluation seeds → a final greedy evaluation. Metrics go to the run
//! directory (`metrics.csv`, `eval.jsonl`, `summary.json`); weights to `model.safetensors`.
//!
//! Every `checkpoint_every` episodes (and at the end) a full checkpoint is written
//! atomically: learner (weights with parameter ids, target nets, Adam state, noise streams),
//! replay buffer, exploration and sampling streams, counters and log lengths. [`resume`]
//! continues from it exactly: the same next updates, the same logs.

use std::collections::VecDeque;
use std::ops::ControlFlow;
use std::path::Path;
use std::time::Instant;

use burn::prelude::*;
use rand_chacha::ChaCha8Rng;
use roundup_env::rng::{mix_seed, stream, RngState, Stream};
use roundup_env::{RoundupEnv, ScenarioConfig};
use serde::{Deserialize, Serialize};

use crate::config::{TargetMode, TrainConfig};
use crate::error::{LearnError, Result};
pub use crate::eval::{evaluate, evaluate_repeat, evaluate_with, EVAL_SEED};
use crate::experiments::{EpisodePlan, Experiments};
use crate::learner::Learner;
use crate::memory::check_memory;
use crate::metrics::Metrics;
use crate::persist::{load_json, save_json};
use crate::registry::{build, build_target_learner};
use crate::replay::{bootstrap, learner_rewards, Batch, NStep, ReplayBuffer, TransitionRef};
use crate::run::{
    checkpoint_dir, read_run, write_atomic, LogLengths, Manifest, RunDir, RunLock,
    CHECKPOINT_COMPLETE, MODEL_MANIFEST,
};
pub use crate::run::{EvalResult, RunSummary, TimeSplit};

/// Progress reported after every training episode (for a progress bar; the library prints
/// nothing itself).
#[derive(Debug, Clone, Copy)]
pub struct Progress {
    /// Episodes done.
    pub episode: usize,
    /// Episodes in total.
    pub episodes: usize,
    /// Training success rate, 100-episode moving average.
    pub success_rate: f64,
    /// Environment steps per second so far.
    pub sps: f64,
}

/// The training loop's own state; a checkpoint stores it as `trainer.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct LoopState {
    /// Training episodes finished.
    episodes_done: usize,
    /// Environment steps taken.
    env_steps: u64,
    /// Successes of the last (up to) 100 episodes.
    recent: VecDeque<bool>,
    /// The exploration stream.
    explore: RngState,
    /// The replay-sampling stream.
    sampler: RngState,
    /// Metrics of the last update (logged with every episode).
    last_update: Metrics,
    /// Log lengths at the checkpoint.
    logs: LogLengths,
    /// Wall-clock seconds spent before this process took over.
    wall_s: f64,
    /// Where the seconds went, up to the checkpoint (zeros in checkpoints made before it
    /// was recorded).
    #[serde(default)]
    time: TimeSplit,
    /// Learned targets: their exploration and sampling streams.
    #[serde(default)]
    target_streams: Option<(RngState, RngState)>,
}

/// The learned targets' side of a run (`targets = "learned"`): a MADDPG learner over the K
/// targets, its replay of target transitions, and its streams.
struct TargetSide {
    learner: Box<dyn Learner>,
    buffer: ReplayBuffer,
    explore: ChaCha8Rng,
    sampler: ChaCha8Rng,
    obs: Vec<f32>,
    actions: Vec<u8>,
    rewards: Vec<f32>,
    no_comm: Vec<u8>,
    state: Vec<f32>,
    batch: Batch,
}

impl TargetSide {
    fn new(cfg: &TrainConfig, env: &RoundupEnv, device: &Device) -> Self {
        let (k, tod, sd) = (env.n_targets(), env.target_obs_dim(), env.state_dim());
        Self {
            learner: build_target_learner(cfg, env, device),
            buffer: ReplayBuffer::new(cfg.buffer_size, k, tod, sd),
            explore: stream(mix_seed(cfg.seed, 4), Stream::Policy),
            sampler: stream(mix_seed(cfg.seed, 5), Stream::Policy),
            obs: vec![0.0; k * tod],
            actions: vec![0; k],
            rewards: vec![0.0; k],
            no_comm: vec![0; k * k],
            state: vec![0.0; sd],
            batch: Batch::default(),
        }
    }
}

/// The scenario as trained: with learned targets its strategy is `external`.
fn scenario_for(cfg: &TrainConfig, scenario: &ScenarioConfig) -> ScenarioConfig {
    let mut s = scenario.clone();
    if cfg.targets == TargetMode::Learned {
        s.target.strategy = roundup_env::config::TargetStrategy::External;
    }
    s
}

/// Loads a trained run: its configs, the UAV learner and, for learned targets, theirs.
#[allow(clippy::type_complexity)]
pub fn load_trained(
    run_dir: &Path,
    device: &Device,
) -> Result<(
    TrainConfig,
    ScenarioConfig,
    Box<dyn Learner>,
    Option<Box<dyn Learner>>,
)> {
    // A run being trained rewrites its model and then its checksums: a mismatch while its
    // lock is held is that moment, so the load is tried again (for up to 10 s) before the
    // model is called damaged.
    let mut tries = 0;
    loop {
        match load_verified(run_dir, device) {
            Err(LearnError::BadRun { .. }) if tries < 50 && RunLock::held(run_dir) => {
                tries += 1;
                std::thread::sleep(std::time::Duration::from_millis(200));
            }
            other => return other,
        }
    }
}

/// The checksums a trained run's model and configs are verified against: the run's
/// [`MODEL_MANIFEST`], else (runs made before it) the last checkpoint's manifest.
fn model_checksums(run_dir: &Path) -> Result<Manifest> {
    let top = run_dir.join(MODEL_MANIFEST);
    if top.exists() {
        let text =
            roundup_env::limits::read_text_bounded(&top, roundup_env::limits::MAX_CONFIG_BYTES)
                .map_err(|source| LearnError::Io {
                    path: top.display().to_string(),
                    source,
                })?;
        return serde_json::from_str(&text).map_err(|e| LearnError::BadRun {
            path: run_dir.display().to_string(),
            detail: format!("{MODEL_MANIFEST}: not a manifest: {e}"),
        });
    }
    match checkpoint_dir(run_dir) {
        Some(ck) => Manifest::read(run_dir, &ck),
        // Not a run directory at all (missing, or no configs): that is the error to give.
        None if read_run(run_dir).is_err() => read_run(run_dir).map(|_| Manifest::default()),
        None => Err(LearnError::BadRun {
            path: run_dir.display().to_string(),
            detail: format!(
                "no checksums of the model ({MODEL_MANIFEST} or checkpoint/manifest.json): it cannot be verified; use a run directory written by `roundup train`"),
        }),
    }
}

/// One try of [`load_trained`]: verify, load, and verify again (the files loaded are the
/// files checked, also when a checkpoint lands in between).
#[allow(clippy::type_complexity)]
fn load_verified(
    run_dir: &Path,
    device: &Device,
) -> Result<(
    TrainConfig,
    ScenarioConfig,
    Box<dyn Learner>,
    Option<Box<dyn Learner>>,
)> {
    let sums = model_checksums(run_dir)?;
    let verify = || sums.verify(run_dir, run_dir, |rel| !rel.starts_with("checkpoint/"));
    verify()?;
    let (cfg, scenario) = read_run(run_dir)?;
    let env = RoundupEnv::new(scenario.clone())?;
    let mut learner = build(&cfg, &env, device, stream(0, Stream::Policy));
    learner.load(&run_dir.join("model.safetensors"))?;
    let targets = if cfg.targets == TargetMode::Learned {
        let mut t = build_target_learner(&cfg, &env, device);
        t.load(&run_dir.join("model_targets.safetensors"))?;
        Some(t)
    } else {
        None
    };
    verify()?;
    Ok((cfg, scenario, learner, targets))
}

/// Trains `cfg` on `scenario`, writing a run directory under `out_root`.
///
/// `progress` is called after every episode; returning `ControlFlow::Break` stops the run
/// as a kill would (nothing more is saved) and gives [`LearnError::Interrupted`]; the run
/// continues from its last checkpoint with [`resume`].
pub fn train(
    cfg: &TrainConfig,
    scenario: &ScenarioConfig,
    out_root: &Path,
    command_line: &str,
    device: &Device,
    progress: &mut dyn FnMut(Progress) -> ControlFlow<()>,
) -> Result<RunSummary> {
    cfg.validate()?;
    let scenario = &scenario_for(cfg, scenario);
    check_memory(cfg, scenario)?;
    check_call_action(cfg, scenario)?;
    // Everything that can refuse the run comes before its directory is made: a refused
    // run leaves nothing behind.
    let env = RoundupEnv::new(scenario.clone())?;
    let mut learner = build(
        cfg,
        &env,
        device,
        stream(mix_seed(cfg.seed, 1), Stream::Policy),
    );
    if !cfg.init_weights.is_empty() {
        let refuse = |why: String| LearnError::InvalidConfig {
            field: "init_weights".into(),
            value: cfg.init_weights.clone(),
            allowed: format!(
                "a model file (model.safetensors) of a {} learner of these sizes ({why})",
                cfg.algo.name()
            ),
        };
        let path = Path::new(&cfg.init_weights);
        match std::fs::metadata(path) {
            Ok(m) if m.is_file() => {}
            Ok(_) => return Err(refuse("not a regular file".into())),
            Err(e) => return Err(refuse(e.to_string())),
        }
        learner.load(path).map_err(|e| refuse(e.to_string()))?;
    }
    let mut run = RunDir::create(out_root, cfg, scenario, command_line)?;
    let buffer = ReplayBuffer::new(
        cfg.buffer_size,
        env.n_uavs(),
        env.obs_dim(),
        env.state_dim(),
    );
    let state = LoopState {
        episodes_done: 0,
        env_steps: 0,
        recent: VecDeque::with_capacity(100),
        explore: RngState::capture(&stream(mix_seed(cfg.seed, 2), Stream::Policy)),
        sampler: RngState::capture(&stream(mix_seed(cfg.seed, 3), Stream::Policy)),
        last_update: Metrics::default(),
        logs: run.lengths()?,
        wall_s: 0.0,
        time: TimeSplit::default(),
        target_streams: None,
    };
    let targets = (cfg.targets == TargetMode::Learned).then(|| TargetSide::new(cfg, &env, device));
    run_loop(
        cfg, scenario, run, env, learner, buffer, targets, state, progress,
    )
}

/// Continues the run in `run_dir` from its last checkpoint, bit for bit as if it had not
/// been interrupted; `episodes` (if given) extends a run to that many episodes in total.
pub fn resume(
    run_dir: &Path,
    episodes: Option<usize>,
    device: &Device,
    progress: &mut dyn FnMut(Progress) -> ControlFlow<()>,
) -> Result<RunSummary> {
    let bad = |detail: String| LearnError::BadRun {
        path: run_dir.display().to_string(),
        detail,
    };
    if !run_dir.is_dir() {
        return Err(bad("no such directory".into()));
    }
    // Nothing on disk changes until the checkpoint is loaded and verified: the lock first
    // (its pid is written only by RunDir::reopen), then checksums, then the loads.
    if !run_dir.join("config.resolved.toml").is_file() {
        // A directory another process is still creating holds its lock already.
        if run_dir.join("lock").exists() {
            drop(RunLock::acquire(run_dir)?);
        }
        return Err(bad(
            "not a run directory (no config.resolved.toml); pass a directory made by `roundup train`"
                .into(),
        ));
    }
    let lock = RunLock::acquire(run_dir)?;
    let ck = checkpoint_dir(run_dir).ok_or_else(|| {
        let every = read_run(run_dir)
            .map(|(c, _)| c.checkpoint_every.to_string())
            .unwrap_or_else(|_| "?".into());
        bad(format!(
            "no checkpoint to resume from (one is written every checkpoint_every = {every} episodes); \
             start the run again"
        ))
    })?;
    let manifest = Manifest::read(run_dir, &ck)?;
    // A carried run (`roundup pack`) has its replay packed: rebuilt below and checked
    // against the manifest's checksum of the replay.bin it was packed from.
    let replay_path = ck.join("replay.bin");
    let packed = !replay_path.exists() && ck.join(crate::replay_pack::PACK_FILE).exists();
    // The checkpoint's files and the configs; the model files are only the portable copy.
    manifest.verify(run_dir, &ck, |rel| {
        !rel.starts_with("model") && !(packed && rel == "checkpoint/replay.bin")
    })?;
    let (mut cfg, scenario) = read_run(run_dir)?;
    let state: LoopState = load_json(&ck.join(CHECKPOINT_COMPLETE))?;
    if let Some(e) = episodes {
        cfg.episodes = e;
    }
    cfg.validate()?;
    if state.episodes_done >= cfg.episodes {
        return Err(bad(format!(
            "already trained for {} episodes; pass --episodes with more than that to extend it",
            state.episodes_done
        )));
    }
    let env = RoundupEnv::new(scenario.clone())?;
    let mut learner = build(
        &cfg,
        &env,
        device,
        stream(mix_seed(cfg.seed, 1), Stream::Policy),
    );
    learner.load_checkpoint(&ck)?;
    let bytes = if packed {
        crate::replay_pack::unpack_checked(&ck, &manifest, &cfg, &scenario)?
    } else {
        std::fs::read(&replay_path).map_err(|source| LearnError::Io {
            path: replay_path.display().to_string(),
            source,
        })?
    };
    let buffer = ReplayBuffer::from_bytes(&bytes)
        .ok_or_else(|| bad(format!("{} is not a replay buffer", replay_path.display())))?;
    let targets = if cfg.targets == TargetMode::Learned {
        let mut t = TargetSide::new(&cfg, &env, device);
        t.learner.load_checkpoint(&ck.join("targets"))?;
        let p = ck.join("replay_targets.bin");
        let bytes = std::fs::read(&p).map_err(|source| LearnError::Io {
            path: p.display().to_string(),
            source,
        })?;
        t.buffer = ReplayBuffer::from_bytes(&bytes)
            .ok_or_else(|| bad(format!("{} is not a replay buffer", p.display())))?;
        let (e, s) = state
            .target_streams
            .ok_or_else(|| bad("the checkpoint has no target streams".into()))?;
        t.explore = e.restore();
        t.sampler = s.restore();
        Some(t)
    } else {
        None
    };
    // Verified and loaded; `reopen` checks the logs and opens them before it changes
    // anything, so a refusal up to here leaves the directory as it was.
    let run = RunDir::reopen(run_dir, &state.logs, lock)?;
    if episodes.is_some() {
        write_atomic(
            &run_dir.join("config.resolved.toml"),
            cfg.to_toml_string().as_bytes(),
        )?;
        Manifest::update_entry(run_dir, &ck, "config.resolved.toml")?;
    }
    run_loop(
        &cfg, &scenario, run, env, learner, buffer, targets, state, progress,
    )
}

/// Writes a full checkpoint (learner, replay, loop state) and the portable weights.
fn checkpoint(
    run: &mut RunDir,
    learner: &dyn Learner,
    buffer: &ReplayBuffer,
    targets: Option<&TargetSide>,
    state: &mut LoopState,
    explore: &ChaCha8Rng,
    sampler: &ChaCha8Rng,
) -> Result<()> {
    state.logs = run.lengths()?;
    state.explore = RngState::capture(explore);
    state.sampler = RngState::capture(sampler);
    state.target_streams =
        targets.map(|t| (RngState::capture(&t.explore), RngState::capture(&t.sampler)));
    learner.save(&run.path().join("model.safetensors"))?;
    if let Some(t) = targets {
        t.learner
            .save(&run.path().join("model_targets.safetensors"))?;
    }
    run.write_checkpoint(|dir| {
        learner.save_checkpoint(dir)?;
        write_atomic(&dir.join("replay.bin"), &buffer.to_bytes())?;
        if let Some(t) = targets {
            let sub = dir.join("targets");
            std::fs::create_dir_all(&sub).map_err(|source| LearnError::Io {
                path: sub.display().to_string(),
                source,
            })?;
            t.learner.save_checkpoint(&sub)?;
            write_atomic(&dir.join("replay_targets.bin"), &t.buffer.to_bytes())?;
        }
        save_json(&*state, &dir.join(CHECKPOINT_COMPLETE))
    })
}

/// The sixth action of `uav.backoff_call_steps` is one decision per step, credited as the
/// environment says (`taken_actions`): not with held decisions or the scripted back-off.
fn check_call_action(cfg: &TrainConfig, scenario: &ScenarioConfig) -> Result<()> {
    if scenario.uav.backoff_call_steps == 0 {
        return Ok(());
    }
    if cfg.action_repeat > 1 || cfg.unpin_episodes > 0 {
        return Err(LearnError::InvalidConfig {
            field: "uav.backoff_call_steps".into(),
            value: scenario.uav.backoff_call_steps.to_string(),
            allowed: "0 with action_repeat > 1 or unpin_episodes > 0".into(),
        });
    }
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn run_loop(
    cfg: &TrainConfig,
    scenario: &ScenarioConfig,
    run: RunDir,
    env: RoundupEnv,
    learner: Box<dyn Learner>,
    buffer: ReplayBuffer,
    targets: Option<TargetSide>,
    state: LoopState,
    progress: &mut dyn FnMut(Progress) -> ControlFlow<()>,
) -> Result<RunSummary> {
    let (n, od, sd) = (env.n_uavs(), env.obs_dim(), env.state_dim());
    let scratch = Scratch {
        explore: state.explore.restore(),
        sampler: state.sampler.restore(),
        batch: Batch::default(),
        actions: vec![0u8; n],
        obs: vec![0f32; n * od],
        st: vec![0f32; sd],
        comm: vec![0u8; n * n],
        macro_rewards: vec![0f32; n],
        shared: vec![0f32; n],
        // Every replay row goes through the n-step assembler (n = 1: as it comes); episodes
        // end at episode boundaries, where checkpoints are taken, so it never holds a row then.
        n_step: NStep::new(cfg.n_step),
    };
    Loop {
        cfg,
        scenario,
        t0: Instant::now(),
        steps_before: state.env_steps,
        full_perception: scenario.target.perception_range,
        experiments: Experiments::new(cfg, scenario)?,
        run,
        env,
        learner,
        buffer,
        targets,
        state,
        s: scratch,
    }
    .run(progress)
}

/// The rollout's scratch buffers and streams, reused from step to step.
struct Scratch {
    explore: ChaCha8Rng,
    sampler: ChaCha8Rng,
    batch: Batch,
    actions: Vec<u8>,
    obs: Vec<f32>,
    st: Vec<f32>,
    comm: Vec<u8>,
    /// The discounted reward sums of a held decision (`action_repeat`).
    macro_rewards: Vec<f32>,
    /// With `team_reward` > 0, the rewards the learner sees: each UAV's blended with the mean.
    shared: Vec<f32>,
    n_step: NStep,
}

/// What one training episode gave.
struct Episode {
    /// Every target rounded up.
    success: bool,
    /// The return, averaged over the UAVs.
    ret: f64,
    /// The reward components, summed over the steps and averaged over the UAVs.
    comps: [f64; roundup_env::reward::N_COMPONENTS],
}

impl Episode {
    /// Adds the rewards of the step `env` has just taken.
    fn add_step(&mut self, env: &RoundupEnv) {
        let n = env.n_uavs() as f64;
        self.ret += env.rewards().iter().map(|&r| r as f64).sum::<f64>() / n;
        for c in env.components() {
            for (s, v) in self.comps.iter_mut().zip(c.to_array()) {
                *s += v / n;
            }
        }
    }
}

/// One run of the training loop, from its first (or resumed) episode to its summary.
struct Loop<'a> {
    cfg: &'a TrainConfig,
    scenario: &'a ScenarioConfig,
    t0: Instant,
    steps_before: u64,
    full_perception: f64,
    experiments: Experiments,
    run: RunDir,
    env: RoundupEnv,
    learner: Box<dyn Learner>,
    buffer: ReplayBuffer,
    targets: Option<TargetSide>,
    state: LoopState,
    s: Scratch,
}

impl Loop<'_> {
    /// Episodes, each followed by its logs, evaluation, checkpoint and progress; then the
    /// final evaluation and the summary.
    fn run(mut self, progress: &mut dyn FnMut(Progress) -> ControlFlow<()>) -> Result<RunSummary> {
        let cfg = self.cfg;
        for episode in self.state.episodes_done..cfg.episodes {
            if cfg.curriculum_episodes > 0 {
                let range = cfg.curriculum_perception(episode, self.full_perception);
                self.env.set_target_perception_range(range)?;
            }
            self.env.reset(mix_seed(cfg.seed, episode as u64))?;
            let plan = self.experiments.begin_episode(cfg, &self.env, episode);
            let eps = cfg.epsilon(episode);
            let played = self.play(&plan, eps)?;
            let rate = self.end_episode(episode, &plan, &played, eps)?;
            let last = episode + 1 == cfg.episodes;
            let flow = progress(Progress {
                episode: episode + 1,
                episodes: cfg.episodes,
                success_rate: rate,
                sps: self.sps(),
            });
            if flow.is_break() && !last {
                return Err(LearnError::Interrupted {
                    run_dir: self.run.path().display().to_string(),
                    episode: episode + 1,
                });
            }
        }
        self.finish()
    }

    /// Environment steps per second in this process so far.
    fn sps(&self) -> f64 {
        (self.state.env_steps - self.steps_before) as f64 / self.t0.elapsed().as_secs_f64()
    }

    /// Plays one training episode from the reset environment: act, step, store, update.
    fn play(&mut self, plan: &EpisodePlan, eps: f64) -> Result<Episode> {
        // The rollout's time less the actions' and the updates' is the environment's.
        let (t_play, before) = (Instant::now(), self.state.time);
        let played = self.play_steps(plan, eps);
        let t = &mut self.state.time;
        t.env_s += t_play.elapsed().as_secs_f64()
            - (t.act_s - before.act_s)
            - (t.update_s - before.update_s);
        played
    }

    /// The steps of [`Loop::play`].
    fn play_steps(&mut self, plan: &EpisodePlan, eps: f64) -> Result<Episode> {
        let mut ep = Episode {
            success: false,
            ret: 0.0,
            comps: [0.0; roundup_env::reward::N_COMPONENTS],
        };
        loop {
            let t_act = Instant::now();
            let s = &mut self.s;
            s.obs.copy_from_slice(self.env.obs());
            s.st.copy_from_slice(self.env.state());
            s.comm.copy_from_slice(self.env.comm());
            if !self.experiments.act(plan, &self.env, &mut s.actions) {
                self.learner
                    .act(&s.obs, &s.comm, eps, &mut s.explore, &mut s.actions);
            }
            self.experiments
                .override_actions(plan, &self.env, &mut s.actions);
            self.state.time.act_s += t_act.elapsed().as_secs_f64();
            let out = if self.targets.is_some() {
                self.step_with_targets(eps)?
            } else if self.cfg.action_repeat > 1 {
                let (done, terminal) = self.step_held(&mut ep)?;
                if done {
                    ep.success = terminal;
                    return Ok(ep);
                }
                continue;
            } else {
                self.env.step(&self.s.actions)?
            };
            // What the UAVs did, as the replay credits it (a called back-off moves UAVs).
            let s = &mut self.s;
            s.actions.copy_from_slice(self.env.taken_actions());
            self.state.env_steps += 1;
            ep.add_step(&self.env);
            let row = TransitionRef {
                obs: &s.obs,
                state: &s.st,
                comm: &s.comm,
                actions: &s.actions,
                rewards: learner_rewards(self.cfg.team_reward, self.env.rewards(), &mut s.shared),
                next_obs: self.env.obs(),
                next_state: self.env.state(),
                next_comm: self.env.comm(),
                discount: bootstrap(self.cfg, out.terminal, 1),
            };
            s.n_step.push(&mut self.buffer, &row, out.done());
            self.maybe_update();
            if out.done() {
                ep.success = out.terminal;
                return Ok(ep);
            }
        }
    }

    /// One update of the learner (and of learned targets) when this step is due one.
    fn maybe_update(&mut self) {
        let cfg = self.cfg;
        if self.buffer.len() < cfg.warmup
            || !self.state.env_steps.is_multiple_of(cfg.train_every as u64)
        {
            return;
        }
        let t_update = Instant::now();
        self.buffer
            .sample_into(&mut self.s.sampler, cfg.batch_size, &mut self.s.batch);
        self.state.last_update = self.learner.update(&self.s.batch);
        if let Some(t) = self.targets.as_mut() {
            t.buffer
                .sample_into(&mut t.sampler, cfg.batch_size, &mut t.batch);
            let tm = t.learner.update(&t.batch);
            if let Some(v) = tm.get("losses/td") {
                self.state.last_update.set("targets/losses_td", v);
            }
            if let Some(v) = tm.get("losses/actor") {
                self.state.last_update.set("targets/losses_actor", v);
            }
        }
        self.state.time.update_s += t_update.elapsed().as_secs_f64();
    }

    /// One step with learned targets: they act from their own observations and store their
    /// own transition.
    fn step_with_targets(&mut self, eps: f64) -> Result<roundup_env::StepOutcome> {
        let t = self.targets.as_mut().expect("learned targets");
        t.obs.copy_from_slice(self.env.target_obs());
        t.state.copy_from_slice(self.env.state());
        t.learner
            .act(&t.obs, &t.no_comm, eps, &mut t.explore, &mut t.actions);
        let out = self.env.step_with_targets(&self.s.actions, &t.actions)?;
        self.env.target_rewards(&mut t.rewards);
        t.buffer.push(&TransitionRef {
            obs: &t.obs,
            state: &t.state,
            comm: &t.no_comm,
            actions: &t.actions,
            rewards: &t.rewards,
            next_obs: self.env.target_obs(),
            next_state: self.env.state(),
            next_comm: &t.no_comm,
            discount: bootstrap(self.cfg, out.terminal, 1),
        });
        Ok(out)
    }

    /// One decision held for up to `action_repeat` steps: a macro-transition with the
    /// discounted sum of its rewards, bootstrapping with γ^taken. Returns (done, terminal).
    fn step_held(&mut self, ep: &mut Episode) -> Result<(bool, bool)> {
        let cfg = self.cfg;
        self.s.macro_rewards.iter_mut().for_each(|r| *r = 0.0);
        let mut discount = 1.0f64;
        let mut taken = 0;
        let out = loop {
            let out = self.env.step(&self.s.actions)?;
            taken += 1;
            for (m, &r) in self.s.macro_rewards.iter_mut().zip(self.env.rewards()) {
                *m += (discount * r as f64) as f32;
            }
            discount *= cfg.gamma;
            ep.add_step(&self.env);
            if out.done() || taken == cfg.action_repeat {
                break out;
            }
        };
        let s = &mut self.s;
        let row = TransitionRef {
            obs: &s.obs,
            state: &s.st,
            comm: &s.comm,
            actions: &s.actions,
            rewards: learner_rewards(cfg.team_reward, &s.macro_rewards, &mut s.shared),
            next_obs: self.env.obs(),
            next_state: self.env.state(),
            next_comm: self.env.comm(),
            discount: bootstrap(cfg, out.terminal, taken),
        };
        s.n_step.push(&mut self.buffer, &row, out.done());
        for _ in 0..taken {
            self.state.env_steps += 1;
            self.maybe_update();
        }
        Ok((out.done(), out.terminal))
    }

    /// The episode's end: the learner's end-of-episode work, the episode's charts, a periodic
    /// evaluation and a checkpoint when due. Returns the training success rate.
    fn end_episode(
        &mut self,
        episode: usize,
        plan: &EpisodePlan,
        ep: &Episode,
        eps: f64,
    ) -> Result<f64> {
        let cfg = self.cfg;
        self.learner.end_episode(episode + 1);
        let state = &mut self.state;
        state.episodes_done = episode + 1;
        if !plan.teaching {
            if state.recent.len() == 100 {
                state.recent.pop_front();
            }
            state.recent.push_back(ep.success);
        }
        let rate = success_rate(&state.recent);
        let env = &self.env;
        let mut m = state.last_update.clone();
        m.set("charts/episode_return", ep.ret);
        m.set("charts/episode_steps", env.t() as f64);
        m.set("charts/success", ep.success as u8 as f64);
        self.experiments.log(cfg, plan, env, &mut m);
        if self.scenario.uav.backoff_call_steps > 0 {
            m.set("charts/backoff_moves", env.backoff_moves() as f64);
        }
        m.set(
            "charts/targets_captured",
            env.active().iter().filter(|a| !**a).count() as f64,
        );
        m.set("charts/success_rate", rate);
        m.set("charts/epsilon", eps);
        m.set(
            "charts/target_perception",
            env.config().target.perception_range,
        );
        m.set("charts/sps", self.sps());
        for (name, v) in roundup_env::reward::COMPONENT_NAMES.iter().zip(ep.comps) {
            m.set(component_metric(name), v);
        }
        self.run.log(self.state.env_steps, episode + 1, &m)?;
        if (episode + 1).is_multiple_of(cfg.eval_every) {
            let t_eval = Instant::now();
            let ev = self.evaluate(cfg.eval_episodes)?;
            self.state.time.eval_s += t_eval.elapsed().as_secs_f64();
            self.run
                .log_eval(self.state.env_steps, episode + 1, &ev, false)?;
        }
        let last = episode + 1 == cfg.episodes;
        if last || (cfg.checkpoint_every > 0 && (episode + 1).is_multiple_of(cfg.checkpoint_every))
        {
            let (wall, t_checkpoint) = (self.state.wall_s, Instant::now());
            self.state.wall_s = wall + self.t0.elapsed().as_secs_f64();
            checkpoint(
                &mut self.run,
                self.learner.as_ref(),
                &self.buffer,
                self.targets.as_ref(),
                &mut self.state,
                &self.s.explore,
                &self.s.sampler,
            )?;
            self.state.wall_s = wall;
            // Counted from the next checkpoint on (a checkpoint cannot hold its own time).
            self.state.time.checkpoint_s += t_checkpoint.elapsed().as_secs_f64();
        }
        Ok(rate)
    }

    /// A greedy evaluation of the current team (and learned targets) on `episodes` fixed
    /// evaluation episodes.
    fn evaluate(&self, episodes: usize) -> Result<EvalResult> {
        evaluate_repeat(
            self.learner.as_ref(),
            self.targets.as_ref().map(|t| t.learner.as_ref()),
            self.scenario,
            episodes,
            self.cfg.action_repeat,
        )
    }

    /// The final greedy evaluation, logged apart, and the run's summary.
    fn finish(mut self) -> Result<RunSummary> {
        let cfg = self.cfg;
        let t_eval = Instant::now();
        let final_eval = self.evaluate(cfg.final_eval_episodes)?;
        self.state.time.eval_s += t_eval.elapsed().as_secs_f64();
        self.run
            .log_eval(self.state.env_steps, cfg.episodes, &final_eval, true)?;
        let summary = RunSummary {
            algo: cfg.algo.name().into(),
            scenario: self.scenario.id.clone(),
            seed: cfg.seed,
            episodes: cfg.episodes,
            final_eval,
            train_success_last100: success_rate(&self.state.recent),
            env_steps: self.state.env_steps,
            updates: self.learner.updates(),
            wall_s: self.state.wall_s + self.t0.elapsed().as_secs_f64(),
            time: self.state.time,
            run_dir: self.run.path().to_path_buf(),
        };
        self.run.finish(&summary)?;
        Ok(summary)
    }
}

fn success_rate(recent: &VecDeque<bool>) -> f64 {
    recent.iter().filter(|&&s| s).count() as f64 / recent.len().max(1) as f64
}

fn component_metric(name: &str) -> &'static str {
    match name {
        "dist" => "rewards/dist",
        "coll" => "rewards/coll",
        "cross" => "rewards/cross",
        "round" => "rewards/round",
        "shape" => "rewards/shape",
        "pin" => "rewards/pin",
        _ => "rewards/succ",
    }
}

#[cfg(test)]
mod tests {
    use super::learner_rewards;

    #[test]
    fn team_reward_blends_each_uavs_reward_with_the_mean_and_keeps_the_sum() {
        let own = [1.0f32, -3.0, 0.5, 2.5];
        let mut shared = [9.0f32; 4];
        assert_eq!(learner_rewards(0.0, &own, &mut shared), &own);
        let team = learner_rewards(1.0, &own, &mut shared).to_vec();
        assert_eq!(team, vec![0.25f32; 4]);
        assert_eq!(team.iter().sum::<f32>(), own.iter().sum::<f32>());
        // Half and half: halfway between each UAV's own reward and the mean.
        let blend = learner_rewards(0.5, &own, &mut shared).to_vec();
        assert_eq!(blend, vec![0.625f32, -1.375, 0.375, 1.375]);
    }
}
