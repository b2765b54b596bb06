//! `roundup train`: a run from the algorithm's config, resumable; `roundup pack`: a run
//! packed to carry it to another machine.

use anyhow::{Context, Result};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use roundup_env::registry;
use roundup_learn::run::read_run;
use roundup_learn::trainer::{resume, train, Progress, RunSummary};
use roundup_learn::{Algo, TrainConfig};
use std::ops::ControlFlow;
use std::path::PathBuf;

/// Arguments of `roundup train`.
#[derive(Args, Debug)]
pub struct TrainArgs {
    /// Algorithm: idqn, vdn, qmix, commnet, ncc_vdn, maddpg or hccl (overrides the config's
    /// `algo`; default: the `--config` file's `algo`, else vdn).
    #[arg(long,
          value_parser = clap::builder::PossibleValuesParser::new(Algo::ALL.map(|a| a.name())))]
    pub algo: Option<String>,
    /// Scenario id or `.toml` path (overrides the config's `scenario`; default: the
    /// `--config` file's `scenario`, else s2-simple-v4, the registry's default; a CLI test
    /// checks the two agree).
    #[arg(long)]
    pub scenario: Option<String>,
    /// Training episodes (overrides the config).
    #[arg(long)]
    pub episodes: Option<usize>,
    /// Master seed (overrides the config).
    #[arg(long, value_parser = crate::cmdline::parse_seed)]
    pub seed: Option<u64>,
    /// Targets: `scripted` (the scenario's escape strategy) or `learned` (co-trained MADDPG
    /// target actors, spec 4.1.4; overrides the config's `targets`).
    #[arg(long, value_parser = ["scripted", "learned"])]
    pub targets: Option<String>,
    /// Training config file (default: configs/algo/<algo>.toml of the working directory when
    /// present, else the copy of that file built into the binary).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Parent directory of the run directory.
    #[arg(long, default_value = "runs")]
    pub out: PathBuf,
    /// Override a training-config key, e.g. `--set train_every=4` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub overrides: Vec<String>,
    /// Override a scenario key, e.g. `--scenario-set reward.w_round=0.8` for Table 4's reward
    /// weights (repeatable; also set `id=...` so the variant's runs are named apart).
    #[arg(long = "scenario-set", value_name = "KEY=VALUE")]
    pub scenario_overrides: Vec<String>,
    /// Finish with one JSON line (the run summary).
    #[arg(long)]
    pub json: bool,
    /// Continue the interrupted (or, with a larger --episodes, finished) run in this directory
    /// from its last checkpoint; its own config is used, so only --episodes may be given.
    #[arg(long, value_name = "RUN_DIR", conflicts_with_all = ["algo", "scenario", "seed", "config", "overrides", "targets", "scenario_overrides"])]
    pub resume: Option<PathBuf>,
}

/// `configs/algo/<algo>.toml` as built into the binary.
fn builtin_algo_config(algo: Algo) -> &'static str {
    match algo {
        Algo::Idqn => include_str!("../../../configs/algo/idqn.toml"),
        Algo::Vdn => include_str!("../../../configs/algo/vdn.toml"),
        Algo::Qmix => include_str!("../../../configs/algo/qmix.toml"),
        Algo::CommNet => include_str!("../../../configs/algo/commnet.toml"),
        Algo::NccVdn => include_str!("../../../configs/algo/ncc_vdn.toml"),
        Algo::Maddpg => include_str!("../../../configs/algo/maddpg.toml"),
        Algo::Hccl => include_str!("../../../configs/algo/hccl.toml"),
    }
}

fn algo_of(name: &str) -> Result<Algo> {
    Algo::from_name(name).with_context(|| {
        let all: Vec<&str> = Algo::ALL.iter().map(|a| a.name()).collect();
        format!("unknown algorithm `{name}` (allowed: {})", all.join(", "))
    })
}

pub(crate) fn device() -> roundup_learn::Device {
    roundup_learn::cpu_device()
}

fn progress_bar(episodes: usize) -> ProgressBar {
    let bar = ProgressBar::new(episodes as u64);
    bar.set_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} episodes  {msg}  [{elapsed} < {eta}]")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar
}

fn on_progress(bar: &ProgressBar) -> impl FnMut(Progress) -> ControlFlow<()> + '_ {
    move |p| {
        bar.set_position(p.episode as u64);
        bar.set_message(format!(
            "success {:.2}  {:.0} steps/s",
            p.success_rate, p.sps
        ));
        ControlFlow::Continue(())
    }
}

/// `roundup train`.
pub fn run_train(a: &TrainArgs) -> Result<()> {
    if let Some(dir) = &a.resume {
        // The bar's length only; `resume` itself checks the directory (lock first).
        let total = read_run(dir).map(|(c, _)| c.episodes).unwrap_or(0);
        let bar = progress_bar(a.episodes.unwrap_or(total));
        let summary = resume(dir, a.episodes, &device(), &mut on_progress(&bar))?;
        bar.finish_and_clear();
        return report(&summary, a.json);
    }
    crate::cmdline::refuse_flag_keys(&a.overrides)?;
    // A flag overrides the file; without either, VDN (the config's own default). The flags
    // used to carry their defaults, so `--config F` silently trained VDN on the default
    // scenario whatever F said (regression test `a_config_file_keeps_its_own_algo_and_scenario`).
    let flag_algo = a.algo.as_deref().map(algo_of).transpose()?;
    let algo = flag_algo.unwrap_or(Algo::Vdn);
    let default_file = PathBuf::from(format!("configs/algo/{}.toml", algo.name()));
    let mut cfg = match (&a.config, default_file.exists()) {
        (Some(p), _) => TrainConfig::from_toml_str(
            &roundup_env::limits::read_text_bounded(p, roundup_env::limits::MAX_CONFIG_BYTES)
                .with_context(|| format!("reading {}", p.display()))?,
        )?,
        (None, true) => TrainConfig::from_toml_str(
            &roundup_env::limits::read_text_bounded(
                &default_file,
                roundup_env::limits::MAX_CONFIG_BYTES,
            )
            .with_context(|| format!("reading {}", default_file.display()))?,
        )?,
        // Run outside the repository: the same file, as it was when the binary was built.
        (None, false) => TrainConfig::from_toml_str(builtin_algo_config(algo))?,
    };
    if let Some(algo) = flag_algo {
        cfg.algo = algo;
    }
    if let Some(s) = &a.scenario {
        cfg.scenario = s.clone();
    }
    if let Some(e) = a.episodes {
        cfg.episodes = e;
    }
    if let Some(s) = a.seed {
        cfg.seed = s;
    }
    if let Some(t) = &a.targets {
        cfg.targets = if t == "learned" {
            roundup_learn::TargetMode::Learned
        } else {
            roundup_learn::TargetMode::Scripted
        };
    }
    let cfg = cfg.with_overrides(&a.overrides)?;
    let scenario =
        registry::roundup_scenario(&cfg.scenario)?.with_overrides(&a.scenario_overrides)?;
    // The run directory and the tables name the scenario by its id.
    registry::check_registered_values(&scenario)?;
    let command_line = crate::cmdline::invocation();
    let bar = progress_bar(cfg.episodes);
    let summary = train(
        &cfg,
        &scenario,
        &a.out,
        &command_line,
        &device(),
        &mut on_progress(&bar),
    )?;
    bar.finish_and_clear();
    report(&summary, a.json)
}

fn report(summary: &RunSummary, json: bool) -> Result<()> {
    let ev = &summary.final_eval;
    outln!("run           {}", summary.run_dir.display());
    outln!("algo          {}", summary.algo);
    outln!("episodes      {}", summary.episodes);
    outln!(
        "final eval    success {:.3} over {} episodes, mean steps {}, mean return {:.2}",
        ev.success_rate,
        ev.episodes,
        ev.mean_steps
            .map(|s| format!("{s:.1}"))
            .unwrap_or("–".into()),
        ev.mean_return
    );
    outln!(
        "train success {:.3} (last 100 episodes)",
        summary.train_success_last100
    );
    outln!(
        "wall_s        {:.1}  ({} env steps, {} updates)",
        summary.wall_s,
        summary.env_steps,
        summary.updates
    );
    let t = &summary.time;
    let share = |s: f64| 100.0 * s / summary.wall_s.max(f64::MIN_POSITIVE);
    outln!(
        "time          update {:.1} %, act {:.1} %, env {:.1} %, eval {:.1} %, checkpoint {:.1} %",
        share(t.update_s),
        share(t.act_s),
        share(t.env_s),
        share(t.eval_s),
        share(t.checkpoint_s)
    );
    if json {
        outln!("{}", serde_json::to_string(&summary)?);
    }
    Ok(())
}

/// Arguments of `roundup pack`.
#[derive(Args, Debug)]
pub struct PackArgs {
    /// Run directory (of `roundup train`, finished or still training) whose last checkpoint
    /// is packed.
    pub run: PathBuf,
    /// Parent directory of the packed copy (`OUT/<run name>/`, replaced when it exists).
    #[arg(long)]
    pub out: PathBuf,
    /// Finish with one JSON line.
    #[arg(long)]
    pub json: bool,
}

/// `roundup pack`: the run with its checkpoint's replay packed (rebuilt from the episodes'
/// actions on resume), for committing a run that has to go on on another machine.
pub fn run_pack(a: &PackArgs) -> Result<()> {
    let p = roundup_learn::replay_pack::pack_run(&a.run, &a.out)
        .with_context(|| format!("packing {}", a.run.display()))?;
    let mib = |b: u64| b as f64 / (1024.0 * 1024.0);
    outln!(
        "packed {} at episode {}: replay {:.1} MiB -> {:.2} MiB, {:.2} MiB in all; continue it with `roundup train --resume {}`",
        p.dir.display(),
        p.episodes_done,
        mib(p.replay_bytes),
        mib(p.pack_bytes),
        mib(p.total_bytes),
        p.dir.display()
    );
    if a.json {
        outln!(
            "{}",
            serde_json::json!({"dir": p.dir, "episodes_done": p.episodes_done, "replay_bytes": p.replay_bytes,
                               "pack_bytes": p.pack_bytes, "total_bytes": p.total_bytes})
        );
    }
    Ok(())
}
