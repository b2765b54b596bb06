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
//!
//! Small files are written atomically (temporary file, fsync, rename).

use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use roundup_env::ScenarioConfig;

use crate::config::TrainConfig;
use crate::error::{LearnError, Result};
use crate::metrics::Metrics;
use crate::tensorboard::EventWriter;
use crate::trainer::{EvalResult, RunSummary};

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> LearnError + '_ {
    move |source| LearnError::Io {
        path: path.display().to_string(),
        source,
    }
}

/// Writes `bytes` to `path` atomically: a sibling temporary file, fsync, then rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = path.with_extension(format!("tmp{}", std::process::id()));
    {
        let mut f = File::create(&tmp).map_err(io(&tmp))?;
        f.write_all(bytes).map_err(io(&tmp))?;
        f.sync_all().map_err(io(&tmp))?;
    }
    std::fs::rename(&tmp, path).map_err(io(path))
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
        std::fs::create_dir_all(&path).map_err(io(&path))?;
        write_atomic(
            &path.join("config.resolved.toml"),
            cfg.to_toml_string().as_bytes(),
        )?;
        write_atomic(
            &path.join("scenario.resolved.toml"),
            scenario.to_toml_string().as_bytes(),
        )?;
        let meta = serde_json::json!({
            "git_revision": git_revision(),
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
        Ok(Self {
            path,
            metrics,
            eval,
            events,
        })
    }

    /// Reopens an existing run directory to continue it, cutting its logs back to `lengths`.
    pub fn reopen(path: &Path, lengths: &LogLengths) -> Result<Self> {
        let cut = |name: &str, len: u64| -> Result<BufWriter<File>> {
            let p = path.join(name);
            let f = OpenOptions::new().write(true).open(&p).map_err(io(&p))?;
            f.set_len(len).map_err(io(&p))?;
            drop(f);
            let f = OpenOptions::new().append(true).open(&p).map_err(io(&p))?;
            Ok(BufWriter::new(f))
        };
        let metrics = cut("metrics.csv", lengths.metrics)?;
        let eval = cut("eval.jsonl", lengths.eval)?;
        let ev_path = path.join(&lengths.events_file);
        let events = EventWriter::reopen(&ev_path, lengths.events).map_err(io(&ev_path))?;
        // A finished run that is extended is no longer finished.
        let summary = path.join("summary.json");
        if summary.exists() {
            std::fs::remove_file(&summary).map_err(io(&summary))?;
        }
        Ok(Self {
            path: path.to_path_buf(),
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
        Ok(LogLengths {
            metrics: len(&self.path.join("metrics.csv"))?,
            eval: len(&self.path.join("eval.jsonl"))?,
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
        sync_dir(&partial)?;
        if old.exists() {
            std::fs::remove_dir_all(&old).map_err(io(&old))?;
        }
        if current.exists() {
            std::fs::rename(&current, &old).map_err(io(&current))?;
        }
        std::fs::rename(&partial, &current).map_err(io(&partial))?;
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
    pub fn log_eval(&mut self, env_step: u64, episode: usize, ev: &EvalResult) -> Result<()> {
        let p = self.path.join("eval.jsonl");
        let line = serde_json::json!({"env_step": env_step, "episode": episode, "episodes": ev.episodes,
            "success_rate": ev.success_rate, "mean_steps": ev.mean_steps, "mean_return": ev.mean_return});
        writeln!(self.eval, "{line}").map_err(io(&p))?;
        self.eval.flush().map_err(io(&p))?;
        let mut m = Metrics::default();
        m.set("eval/success_rate", ev.success_rate);
        if let Some(s) = ev.mean_steps {
            m.set("eval/mean_steps", s);
        }
        m.set("eval/mean_return", ev.mean_return);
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
        std::fs::read_to_string(path.join(name)).map_err(|e| LearnError::BadRun {
            path: path.display().to_string(),
            detail: format!("{name}: {e}"),
        })
    };
    let cfg = TrainConfig::from_toml_str(&read("config.resolved.toml")?)?;
    let scenario = ScenarioConfig::from_toml_str(&read("scenario.resolved.toml")?)?;
    Ok((cfg, scenario))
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
