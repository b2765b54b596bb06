//! The run directory `runs/<scenario>__<algo>__<seed>__<unix-time>/`:
//!
//! | file | contents |
//! |---|---|
//! | `config.resolved.toml` | the training config after overrides |
//! | `scenario.resolved.toml` | the scenario, every key |
//! | `meta.json` | git revision, crate versions, command line, start time |
//! | `metrics.csv` | long format `env_step,episode,name,value` (one row per metric per episode) |
//! | `eval.jsonl` | one JSON object per greedy evaluation |
//! | `model.safetensors` | weights (written atomically) |
//! | `checkpoint/` | everything `--resume` needs: weights with parameter ids, target networks, optimiser state, replay buffer, random streams, loop counters, log lengths |
//! | `summary.json` | the final figures |
//! | `events.out.tfevents.*` | the same metrics for TensorBoard (`tensorboard --logdir runs/`) |
//! | `lock` | the pid of the process that trains in it (an exclusive advisory lock while it lives) |
//!
//! Small files are written atomically (temporary file, fsync, rename).
//!
//! What a run directory guarantees: one process at a time trains in it (a second `train
//! --resume` is refused with the holder's pid); every checkpoint carries `manifest.json`
//! with the CRC-32C and length of each of its files, of the model files and of
//! `config.resolved.toml`/`scenario.resolved.toml`, checked before anything is loaded (a
//! damaged or edited file is named, never used); a log shorter than its checkpoint
//! recorded is refused, not padded; and a refused resume changes nothing on disk.

use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use roundup_env::ScenarioConfig;
use serde::{Deserialize, Serialize};

use crate::config::TrainConfig;
use crate::error::bad_run;
use crate::error::{LearnError, Result};
use crate::metrics::Metrics;
use crate::persist::io;
pub use crate::persist::write_atomic;
use crate::tensorboard::{crc32c, EventWriter};

/// Result of a greedy evaluation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EvalResult {
    /// Episodes played.
    pub episodes: usize,
    /// Fraction with every target rounded up.
    pub success_rate: f64,
    /// Mean steps over successful episodes (NaN, serialised as null, if none).
    pub mean_steps: Option<f64>,
    /// Mean over episodes of the summed mean-per-UAV reward.
    pub mean_return: f64,
    /// Mean number of targets rounded up per episode (success needs all of them; absent,
    /// read as 0, in runs made before it was recorded).
    #[serde(default)]
    pub mean_captured: f64,
    /// Fraction of episodes that ran out of time with an active target pressed against a
    /// wall (a coordinate at ±half width): such a target cannot be strictly inside the hull
    /// of UAVs that are themselves inside the arena, so it cannot be rounded up while it
    /// stays there (absent, read as 0, in runs made before it was recorded).
    #[serde(default)]
    pub pinned_at_end: f64,
    /// Mean UAV-steps per episode moved by back-offs the team called
    /// (`uav.backoff_call_steps`; 0 without the call action or in older runs).
    #[serde(default)]
    pub backoff_moves: f64,
    /// Fraction of episodes in which an active target stayed against a wall for at least
    /// [`crate::eval::PIN_HOLD_STEPS`] consecutive steps at some time, freed later or not
    /// (absent, read as 0, in runs made before it was recorded).
    #[serde(default)]
    pub pinned_ever: f64,
    /// Of the episodes with such a pin, the fraction that still ended with every target
    /// rounded up: the team got the pinned target off the wall (it cannot be rounded up
    /// there). None where no episode had a pin, or in runs made before it was recorded.
    #[serde(default)]
    pub freed_after_pin: Option<f64>,
    /// Of the episodes that ran out of time, the mean share of UAVs beyond their detection
    /// range of every target still active at the last step: UAVs that have lost the targets
    /// left to catch ([`crate::eval::lost_share`]). None where no episode ran out of time,
    /// or in runs made before it was recorded.
    #[serde(default)]
    pub lost_at_end: Option<f64>,
}

/// What a finished run reports (also written to `summary.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunSummary {
    /// Algorithm name.
    pub algo: String,
    /// Scenario id.
    pub scenario: String,
    /// Master seed.
    pub seed: u64,
    /// Training episodes.
    pub episodes: usize,
    /// Final greedy evaluation.
    pub final_eval: EvalResult,
    /// Training success rate over the last 100 episodes.
    pub train_success_last100: f64,
    /// Environment steps taken in training.
    pub env_steps: u64,
    /// Gradient updates taken.
    pub updates: u64,
    /// Wall-clock seconds of the whole run (training and evaluations).
    pub wall_s: f64,
    /// Where those seconds went (zeros in runs made before it was recorded).
    #[serde(default)]
    pub time: TimeSplit,
    /// The run directory.
    pub run_dir: PathBuf,
}

/// Where a run's wall-clock went: seconds in each part of the training loop, summed over
/// the processes that ran it (a resumed run adds its own). What they leave of `wall_s` is
/// the bookkeeping: resets, logs, progress.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct TimeSplit {
    /// Choosing the actions: the learner's `act` (and an experiment's scripted actions).
    pub act_s: f64,
    /// The rest of the rollout: environment steps (learned targets' actions included) and
    /// storing the transitions.
    pub env_s: f64,
    /// Sampling the batches and the learners' updates (learned targets' included).
    pub update_s: f64,
    /// The periodic and the final greedy evaluations.
    pub eval_s: f64,
    /// Checkpoints and the portable weights.
    pub checkpoint_s: f64,
}

/// How long each log file was when a checkpoint was taken: a resumed run cuts them back to
/// these lengths, so what an interrupted run logged after its last checkpoint is replaced,
/// not duplicated.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct LogLengths {
    /// Bytes of `metrics.csv`.
    pub metrics: u64,
    /// Bytes of `eval.jsonl`.
    pub eval: u64,
    /// File name of the TensorBoard event file.
    pub events_file: String,
    /// Bytes of the event file.
    pub events: u64,
    /// CRC-32C of `metrics.csv`'s first `metrics` bytes (absent in checkpoints before it was
    /// recorded): a resumed run must not continue a log that was changed.
    #[serde(default)]
    pub metrics_crc32c: Option<u32>,
    /// CRC-32C of `eval.jsonl`'s first `eval` bytes.
    #[serde(default)]
    pub eval_crc32c: Option<u32>,
}

/// The checkpoint directory of a run: `checkpoint/`, or `checkpoint.old/` when a kill came
/// between the two renames of [`RunDir::write_checkpoint`]. `None` if there is none.
pub fn checkpoint_dir(run: &Path) -> Option<PathBuf> {
    ["checkpoint", "checkpoint.old"]
        .into_iter()
        .map(|d| run.join(d))
        .find(|d| d.join(CHECKPOINT_COMPLETE).exists())
}

/// The file written last into a checkpoint: its presence marks the checkpoint complete.
pub const CHECKPOINT_COMPLETE: &str = "trainer.json";

/// The checksums of a checkpoint, written into it after its files.
pub const MANIFEST: &str = "manifest.json";

/// The metric names of a periodic greedy evaluation: success, mean steps, return, captured.
pub const EVAL_METRICS: [&str; 4] = [
    "eval/success_rate",
    "eval/mean_steps",
    "eval/mean_return",
    "eval/targets_captured",
];

/// The metric names of the final evaluation (logged apart from the periodic ones).
pub const FINAL_EVAL_METRICS: [&str; 4] = [
    "final_eval/success_rate",
    "final_eval/mean_steps",
    "final_eval/mean_return",
    "final_eval/targets_captured",
];

/// The checksums of a run's configs and model files, at the top of the run directory
/// (written with every checkpoint, after it).
pub const MODEL_MANIFEST: &str = "model.manifest.json";

/// Files of the run directory itself that a checkpoint's manifest covers (when present).
const RUN_FILES: [&str; 4] = [
    "config.resolved.toml",
    "scenario.resolved.toml",
    "model.safetensors",
    "model_targets.safetensors",
];

/// One file's length and CRC-32C.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct FileSum {
    /// Bytes.
    pub len: u64,
    /// CRC-32C of the bytes.
    pub crc32c: u32,
}

/// `manifest.json`: path (relative to the run directory) → checksum.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Manifest {
    /// Every covered file.
    pub files: std::collections::BTreeMap<String, FileSum>,
}

/// CRC-32C of the first `len` bytes of `path`.
fn prefix_crc(path: &Path, len: u64) -> Result<u32> {
    use std::io::Read;
    let mut bytes = Vec::with_capacity(len as usize);
    File::open(path)
        .and_then(|f| f.take(len).read_to_end(&mut bytes))
        .map_err(io(path))?;
    Ok(crc32c(&bytes))
}

fn file_sum(path: &Path) -> Result<FileSum> {
    let bytes = std::fs::read(path).map_err(io(path))?;
    Ok(FileSum {
        len: bytes.len() as u64,
        crc32c: crc32c(&bytes),
    })
}

impl Manifest {
    /// Reads the manifest of checkpoint `ck` (a directory inside `run`).
    pub fn read(run: &Path, ck: &Path) -> Result<Manifest> {
        let p = ck.join(MANIFEST);
        let text = roundup_env::limits::read_text_bounded(&p, roundup_env::limits::MAX_CONFIG_BYTES).map_err(|e| {
            bad_run(
                run,
                format!(
                    "{}: {e} (a checkpoint without checksums cannot be trusted; it predates them or was damaged)",
                    p.display()
                ),
            )
        })?;
        serde_json::from_str(&text)
            .map_err(|e| bad_run(run, format!("{}: not a manifest: {e}", p.display())))
    }

    /// Checks the files of the manifest whose relative path satisfies `which`, the
    /// checkpoint's own files read from `ck` (it may be `checkpoint.old/`); the error names
    /// the first damaged or missing file.
    pub fn verify(&self, run: &Path, ck: &Path, which: impl Fn(&str) -> bool) -> Result<()> {
        for (rel, want) in self.files.iter().filter(|(r, _)| which(r)) {
            let p = match rel.strip_prefix("checkpoint/") {
                Some(inner) => ck.join(inner),
                None => run.join(rel),
            };
            let got = file_sum(&p)
                .map_err(|_| bad_run(run, format!("{rel} is missing (the checkpoint lists it)")))?;
            if &got != want {
                return Err(bad_run(
                    run,
                    format!(
                        "{rel} is damaged or was changed after the checkpoint: {} bytes, CRC-32C {:08x}; the manifest recorded {} bytes, {:08x}",
                        got.len, got.crc32c, want.len, want.crc32c
                    ),
                ));
            }
        }
        Ok(())
    }

    /// Records (or replaces) the checksum of `rel` in the manifest file of checkpoint `ck`
    /// and in the run's [`MODEL_MANIFEST`] (a deliberate change, e.g. the config of an
    /// extended run).
    pub fn update_entry(run: &Path, ck: &Path, rel: &str) -> Result<()> {
        let sum = file_sum(&run.join(rel))?;
        let mut m = Manifest::read(run, ck)?;
        m.files.insert(rel.to_string(), sum.clone());
        write_atomic(
            &ck.join(MANIFEST),
            serde_json::to_string_pretty(&m)
                .unwrap_or_default()
                .as_bytes(),
        )?;
        let top = run.join(MODEL_MANIFEST);
        if top.exists() {
            let text =
                roundup_env::limits::read_text_bounded(&top, roundup_env::limits::MAX_CONFIG_BYTES)
                    .map_err(io(&top))?;
            let mut m: Manifest = serde_json::from_str(&text)
                .map_err(|e| bad_run(run, format!("{MODEL_MANIFEST}: not a manifest: {e}")))?;
            m.files.insert(rel.to_string(), sum);
            write_atomic(
                &top,
                serde_json::to_string_pretty(&m)
                    .unwrap_or_default()
                    .as_bytes(),
            )?;
        }
        Ok(())
    }
}

/// Holds the exclusive lock of a run directory while it lives.
#[derive(Debug)]
pub struct RunLock {
    _file: File,
    path: PathBuf,
}

impl RunLock {
    /// Takes the lock of run directory `dir` or says which process holds it.
    pub fn acquire(dir: &Path) -> Result<RunLock> {
        let p = dir.join("lock");
        let f = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&p)
            .map_err(io(&p))?;
        // A lock can outlive its holder for a moment: a process that forks (e.g. to run
        // `git`) lends the descriptor to the child until it execs. So a busy lock is tried
        // again for up to 2 s before the directory is called in use.
        let mut tries = 0;
        let outcome = loop {
            match f.try_lock() {
                Err(std::fs::TryLockError::WouldBlock) if tries < 20 => {
                    tries += 1;
                    std::thread::sleep(std::time::Duration::from_millis(100));
                }
                other => break other,
            }
        };
        match outcome {
            Ok(()) => {}
            Err(std::fs::TryLockError::WouldBlock) => {
                let holder = std::fs::read_to_string(&p).unwrap_or_default();
                let holder = holder.trim();
                return Err(bad_run(
                    dir,
                    format!(
                        "in use by another roundup process (pid {}); wait for it to end or stop it",
                        if holder.is_empty() { "unknown" } else { holder }
                    ),
                ));
            }
            Err(std::fs::TryLockError::Error(e)) => return Err(io(&p)(e)),
        }
        Ok(RunLock { _file: f, path: p })
    }

    /// Whether a process holds the lock of run directory `dir` now (a run being trained),
    /// without waiting and without creating the lock file.
    pub fn held(dir: &Path) -> bool {
        let Ok(f) = File::open(dir.join("lock")) else {
            return false;
        };
        matches!(f.try_lock_shared(), Err(std::fs::TryLockError::WouldBlock))
    }

    /// Writes this process's pid into the lock file (done once the run is sure to go on,
    /// so that a refused resume leaves the file as it was).
    pub fn claim(&mut self) -> Result<()> {
        use std::io::Seek;
        let p = &self.path;
        self._file.set_len(0).map_err(io(p))?;
        self._file.rewind().map_err(io(p))?;
        writeln!(self._file, "{}", std::process::id()).map_err(io(p))?;
        self._file.sync_all().map_err(io(p))
    }
}

fn sync_dir(dir: &Path) -> Result<()> {
    for entry in std::fs::read_dir(dir).map_err(io(dir))? {
        let p = entry.map_err(io(dir))?.path();
        File::open(&p).and_then(|f| f.sync_all()).map_err(io(&p))?;
    }
    File::open(dir).and_then(|f| f.sync_all()).map_err(io(dir))
}

/// An open run directory.
pub struct RunDir {
    path: PathBuf,
    _lock: RunLock,
    metrics: BufWriter<File>,
    eval: BufWriter<File>,
    events: EventWriter,
}

impl RunDir {
    /// Creates `out_root/<scenario>__<algo>__<seed>__<time>/` and writes the config and meta files.
    pub fn create(
        out_root: &Path,
        cfg: &TrainConfig,
        scenario: &ScenarioConfig,
        command_line: &str,
    ) -> Result<Self> {
        let time = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_secs())
            .unwrap_or(0);
        let mut path = out_root.join(format!(
            "{}__{}__{}__{}",
            scenario.id,
            cfg.algo.name(),
            cfg.seed,
            time
        ));
        let mut k = 1;
        while path.exists() {
            path = out_root.join(format!(
                "{}__{}__{}__{}-{k}",
                scenario.id,
                cfg.algo.name(),
                cfg.seed,
                time
            ));
            k += 1;
        }
        // The outermost directory this call creates: removed again if the run directory
        // cannot be completed (a full disk), so a failed start leaves nothing behind.
        let created = path
            .ancestors()
            .take_while(|a| !a.as_os_str().is_empty() && !a.exists())
            .last()
            .map(Path::to_path_buf);
        std::fs::create_dir_all(&path).map_err(io(&path))?;
        Self::fill_new(path, cfg, scenario, command_line, time).inspect_err(|_| {
            if let Some(top) = &created {
                let _ = std::fs::remove_dir_all(top);
            }
        })
    }

    /// The files of a new run directory `path` (see [`Self::create`]).
    fn fill_new(
        path: PathBuf,
        cfg: &TrainConfig,
        scenario: &ScenarioConfig,
        command_line: &str,
        time: u64,
    ) -> Result<Self> {
        let mut lock = RunLock::acquire(&path)?;
        write_atomic(
            &path.join("config.resolved.toml"),
            cfg.to_toml_string().as_bytes(),
        )?;
        write_atomic(
            &path.join("scenario.resolved.toml"),
            scenario.to_toml_string().as_bytes(),
        )?;
        let (rev, revision_of) = revision();
        let meta = serde_json::json!({
            "git_revision": rev,
            "revision_of": revision_of,
            "roundup_version": env!("CARGO_PKG_VERSION"),
            "burn_version": "0.22.1",
            "command_line": command_line,
            "started_unix": time,
            "algo": cfg.algo.name(),
            "scenario": scenario.id,
            "seed": cfg.seed,
        });
        write_atomic(
            &path.join("meta.json"),
            serde_json::to_string_pretty(&meta)
                .unwrap_or_default()
                .as_bytes(),
        )?;
        let open = |name: &str, header: Option<&str>| -> Result<BufWriter<File>> {
            let p = path.join(name);
            let f = OpenOptions::new()
                .create(true)
                .append(true)
                .open(&p)
                .map_err(io(&p))?;
            let mut w = BufWriter::new(f);
            if let Some(h) = header {
                writeln!(w, "{h}").map_err(io(&p))?;
            }
            Ok(w)
        };
        let metrics = open("metrics.csv", Some("env_step,episode,name,value"))?;
        let eval = open("eval.jsonl", None)?;
        let events = EventWriter::create(&path).map_err(io(&path))?;
        // The pid goes in once the directory is a complete run directory.
        lock.claim()?;
        Ok(Self {
            path,
            _lock: lock,
            metrics,
            eval,
            events,
        })
    }

    /// Checks that the logs are at least as long as a checkpoint recorded (a shorter one
    /// means the run directory is inconsistent: it is refused, never padded).
    pub fn check_logs(path: &Path, lengths: &LogLengths) -> Result<()> {
        for (name, want) in [
            ("metrics.csv", lengths.metrics),
            ("eval.jsonl", lengths.eval),
            (lengths.events_file.as_str(), lengths.events),
        ] {
            let p = path.join(name);
            let have = std::fs::metadata(&p)
                .map_err(|e| bad_run(path, format!("{name}: {e}")))?
                .len();
            if have < want {
                return Err(bad_run(
                    path,
                    format!(
                        "{name} is {have} bytes, {} fewer than the checkpoint recorded ({want}): the logs were cut or replaced, so the run cannot be continued consistently",
                        want - have
                    ),
                ));
            }
        }
        for (name, want, crc) in [
            ("metrics.csv", lengths.metrics, lengths.metrics_crc32c),
            ("eval.jsonl", lengths.eval, lengths.eval_crc32c),
        ] {
            let Some(crc) = crc else { continue };
            let p = path.join(name);
            let got = prefix_crc(&p, want)?;
            if got != crc {
                return Err(bad_run(
                    path,
                    format!(
                        "{name} was changed before the checkpoint's end: its first {want} bytes have CRC-32C {got:08x}, the checkpoint recorded {crc:08x}; the run cannot be continued consistently"
                    ),
                ));
            }
        }
        Ok(())
    }

    /// Reopens an existing run directory to continue it, cutting its logs back to `lengths`
    /// (checked first with [`Self::check_logs`]); `lock` is the directory's lock, taken by
    /// the caller before it read anything.
    pub fn reopen(path: &Path, lengths: &LogLengths, mut lock: RunLock) -> Result<Self> {
        Self::check_logs(path, lengths)?;
        // Every log opened for writing before anything changes: a log that cannot be
        // written refuses the resume with the directory as it was.
        let open = |name: &str| -> Result<File> {
            let p = path.join(name);
            OpenOptions::new().write(true).open(&p).map_err(io(&p))
        };
        let (metrics_file, eval_file) = (open("metrics.csv")?, open("eval.jsonl")?);
        drop(open(&lengths.events_file)?);
        lock.claim()?;
        let cut = |name: &str, f: File, len: u64| -> Result<BufWriter<File>> {
            let p = path.join(name);
            f.set_len(len).map_err(io(&p))?;
            drop(f);
            let f = OpenOptions::new().append(true).open(&p).map_err(io(&p))?;
            Ok(BufWriter::new(f))
        };
        let metrics = cut("metrics.csv", metrics_file, lengths.metrics)?;
        let eval = cut("eval.jsonl", eval_file, lengths.eval)?;
        let ev_path = path.join(&lengths.events_file);
        let events = EventWriter::reopen(&ev_path, lengths.events).map_err(io(&ev_path))?;
        // A finished run that is extended is no longer finished.
        let summary = path.join("summary.json");
        if summary.exists() {
            std::fs::remove_file(&summary).map_err(io(&summary))?;
        }
        Ok(Self {
            path: path.to_path_buf(),
            _lock: lock,
            metrics,
            eval,
            events,
        })
    }

    /// Flushes the logs and returns their lengths (for a checkpoint).
    pub fn lengths(&mut self) -> Result<LogLengths> {
        self.metrics.flush().map_err(io(&self.path))?;
        self.eval.flush().map_err(io(&self.path))?;
        self.events.flush().map_err(io(&self.path))?;
        let len = |p: &Path| -> Result<u64> { Ok(std::fs::metadata(p).map_err(io(p))?.len()) };
        let (metrics_path, eval_path) =
            (self.path.join("metrics.csv"), self.path.join("eval.jsonl"));
        let (metrics, eval) = (len(&metrics_path)?, len(&eval_path)?);
        Ok(LogLengths {
            metrics,
            eval,
            metrics_crc32c: Some(prefix_crc(&metrics_path, metrics)?),
            eval_crc32c: Some(prefix_crc(&eval_path, eval)?),
            events_file: self
                .events
                .path()
                .file_name()
                .map(|f| f.to_string_lossy().into_owned())
                .unwrap_or_default(),
            events: len(self.events.path())?,
        })
    }

    /// Writes a checkpoint so that a kill at any moment leaves a complete one: `fill` writes
    /// into a fresh `checkpoint.partial/` (its last file must be [`CHECKPOINT_COMPLETE`]),
    /// everything is fsynced, then `checkpoint/` is swapped for it by renames.
    pub fn write_checkpoint(&self, fill: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
        let partial = self.path.join("checkpoint.partial");
        let current = self.path.join("checkpoint");
        let old = self.path.join("checkpoint.old");
        if partial.exists() {
            std::fs::remove_dir_all(&partial).map_err(io(&partial))?;
        }
        std::fs::create_dir_all(&partial).map_err(io(&partial))?;
        fill(&partial)?;
        if !partial.join(CHECKPOINT_COMPLETE).exists() {
            return Err(LearnError::BadRun {
                path: partial.display().to_string(),
                detail: format!("checkpoint written without {CHECKPOINT_COMPLETE}"),
            });
        }
        // The manifest: every file of the checkpoint, as it will be named after the swap,
        // and the run's configs and model files.
        let mut manifest = Manifest::default();
        let mut stack = vec![partial.clone()];
        while let Some(d) = stack.pop() {
            for entry in std::fs::read_dir(&d).map_err(io(&d))? {
                let p = entry.map_err(io(&d))?.path();
                if p.is_dir() {
                    stack.push(p);
                } else if p.file_name().is_some_and(|f| f != MANIFEST) {
                    let rel = p.strip_prefix(&partial).unwrap_or(&p);
                    let rel = Path::new("checkpoint").join(rel);
                    manifest
                        .files
                        .insert(rel.to_string_lossy().replace('\\', "/"), file_sum(&p)?);
                }
            }
        }
        for name in RUN_FILES {
            let p = self.path.join(name);
            if p.exists() {
                manifest.files.insert(name.to_string(), file_sum(&p)?);
            }
        }
        write_atomic(
            &partial.join(MANIFEST),
            serde_json::to_string_pretty(&manifest)
                .unwrap_or_default()
                .as_bytes(),
        )?;
        sync_dir(&partial)?;
        if old.exists() {
            std::fs::remove_dir_all(&old).map_err(io(&old))?;
        }
        if current.exists() {
            std::fs::rename(&current, &old).map_err(io(&current))?;
        }
        std::fs::rename(&partial, &current).map_err(io(&partial))?;
        // The model's own checksums, at the top: evaluation verifies the model also where
        // the checkpoint was deleted (a finished run kept only for its model).
        let model_sums = Manifest {
            files: manifest
                .files
                .into_iter()
                .filter(|(rel, _)| !rel.starts_with("checkpoint/"))
                .collect(),
        };
        write_atomic(
            &self.path.join(MODEL_MANIFEST),
            serde_json::to_string_pretty(&model_sums)
                .unwrap_or_default()
                .as_bytes(),
        )?;
        File::open(&self.path)
            .and_then(|f| f.sync_all())
            .map_err(io(&self.path))?;
        if old.exists() {
            std::fs::remove_dir_all(&old).map_err(io(&old))?;
        }
        Ok(())
    }

    /// The directory.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Appends one row per metric to `metrics.csv`.
    pub fn log(&mut self, env_step: u64, episode: usize, m: &Metrics) -> Result<()> {
        let p = self.path.join("metrics.csv");
        for (name, value) in &m.0 {
            writeln!(self.metrics, "{env_step},{episode},{name},{value}").map_err(io(&p))?;
            self.events
                .scalar(name, env_step as i64, *value as f32)
                .map_err(io(&self.path))?;
        }
        self.events.flush().map_err(io(&self.path))?;
        self.metrics.flush().map_err(io(&p))
    }

    /// Appends an evaluation to `eval.jsonl` (and its figures to `metrics.csv` as `eval/*`).
    ///
    /// The final evaluation (`final_eval`) is logged apart from the periodic ones: its
    /// eval.jsonl line carries `"final": true` and its metrics are named `final_eval/…`, so
    /// when the last episode is also a periodic evaluation's, no (episode, name) is logged
    /// twice.
    pub fn log_eval(
        &mut self,
        env_step: u64,
        episode: usize,
        ev: &EvalResult,
        final_eval: bool,
    ) -> Result<()> {
        let p = self.path.join("eval.jsonl");
        let mut line = serde_json::json!({"env_step": env_step, "episode": episode, "episodes": ev.episodes,
            "success_rate": ev.success_rate, "mean_steps": ev.mean_steps, "mean_return": ev.mean_return});
        if final_eval {
            line["final"] = serde_json::Value::Bool(true);
        }
        writeln!(self.eval, "{line}").map_err(io(&p))?;
        self.eval.flush().map_err(io(&p))?;
        let [success, steps, ret, captured] = if final_eval {
            FINAL_EVAL_METRICS
        } else {
            EVAL_METRICS
        };
        let mut m = Metrics::default();
        m.set(success, ev.success_rate);
        if let Some(s) = ev.mean_steps {
            m.set(steps, s);
        }
        m.set(ret, ev.mean_return);
        m.set(captured, ev.mean_captured);
        self.log(env_step, episode, &m)
    }

    /// Writes `summary.json`.
    pub fn finish(&mut self, s: &RunSummary) -> Result<()> {
        write_atomic(
            &self.path.join("summary.json"),
            serde_json::to_string_pretty(s)
                .unwrap_or_default()
                .as_bytes(),
        )
    }
}

/// Reads the configs of an existing run directory.
pub fn read_run(path: &Path) -> Result<(TrainConfig, ScenarioConfig)> {
    let read = |name: &str| {
        roundup_env::limits::read_text_bounded(
            &path.join(name),
            roundup_env::limits::MAX_CONFIG_BYTES,
        )
        .map_err(|e| LearnError::BadRun {
            path: path.display().to_string(),
            detail: format!("{name}: {e}"),
        })
    };
    let cfg = TrainConfig::from_toml_str(&read("config.resolved.toml")?)?;
    let scenario = ScenarioConfig::from_toml_str(&read("scenario.resolved.toml")?)?;
    Ok((cfg, scenario))
}

/// The commit the running binary was built from (the `roundup` binary sets it at start);
/// without it, meta.json names the commit of the directory the run started in.
static BUILD_REVISION: std::sync::OnceLock<String> = std::sync::OnceLock::new();

/// Names the commit the running binary was built from, for every run's `meta.json`
/// (`git_revision`, with `revision_of: "build"`). Empty: unknown. Set once; later calls
/// are ignored.
pub fn set_build_revision(rev: &str) {
    if !rev.is_empty() {
        let _ = BUILD_REVISION.set(rev.to_string());
    }
}

/// meta.json's `git_revision` and what it is the revision of.
fn revision() -> (Option<String>, &'static str) {
    match BUILD_REVISION.get() {
        Some(r) => (Some(r.clone()), "build"),
        None => (git_revision(), "working directory"),
    }
}

fn git_revision() -> Option<String> {
    let out = std::process::Command::new("git")
        .args(["rev-parse", "HEAD"])
        .output()
        .ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
}
