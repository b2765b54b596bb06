//! `roundup`: the command line of the roundup project (a thin layer over the libraries).
#![warn(missing_docs)]

#[macro_use]
mod output;

mod bench;
mod calibrate;
mod cmdline;
mod eval;
mod imitate;
mod render_run;
mod report;
mod simulate;
mod train;

use anyhow::Result;
use clap::{Parser, Subcommand};

/// Multi-UAV roundup: simulator, scripted teams, figures and benchmarks.
#[derive(Parser)]
#[command(name = "roundup", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// List the registered scenarios and their parameters.
    Scenarios {
        /// Print one scenario's full configuration as TOML instead.
        #[arg(long)]
        show: Option<String>,
    },
    /// Play episodes with a scripted team and report success rate, steps and return.
    Simulate(simulate::SimulateArgs),
    /// Train a learner (idqn, vdn, qmix, commnet, ncc_vdn, maddpg, hccl) and write a run directory.
    Train(train::TrainArgs),
    /// Copy a run with its checkpoint's replay packed (a few MB), to commit it and continue
    /// it with `train --resume` on another machine, bit for bit.
    Pack(train::PackArgs),
    /// Evaluation of a trained run on the fixed evaluation episodes (greedy unless `--epsilon`).
    Eval(eval::EvalArgs),
    /// Behaviour cloning / DAgger of the heuristic team from the UAVs' own observations.
    Imitate(imitate::ImitateArgs),
    /// One greedy episode of a trained run: trajectory PNG/SVG/GIF and cognition heat maps.
    Render(render_run::RenderArgs),
    /// Success-rate curves of runs (mean and 95% CI across seeds of one algorithm).
    Plot(report::PlotArgs),
    /// Tables (Markdown, JSON) and curves of finished runs.
    Report(report::ReportArgs),
    /// Print the calibration tables of docs/env.md (scripted teams, before/after calibration).
    Calibrate(calibrate::CalibrateArgs),
    /// Benchmarks with side-by-side figures.
    #[command(subcommand)]
    Bench(bench::BenchCommand),
}

/// mimalloc instead of glibc's allocator: an HCCL update allocates and frees thousands of
/// tensors of a few KB to a few MB, and glibc's trimming and `mmap` churn cost page faults and
/// zeroing on every one (docs/hccl.md, "Performance").
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() {
    roundup_learn::run::set_build_revision(env!("ROUNDUP_BUILD_REVISION"));
    if let Err(message) = check_process_inputs() {
        output::errln(&format!("error: {message}"));
        std::process::exit(2);
    }
    let cli = Cli::parse();
    let result: Result<()> = match cli.command {
        Command::Scenarios { show } => simulate::scenarios(show.as_deref()),
        Command::Simulate(args) => simulate::run(&args),
        Command::Calibrate(args) => calibrate::run(&args),
        Command::Train(args) => train::run_train(&args),
        Command::Pack(args) => train::run_pack(&args),
        Command::Plot(args) => report::run_plot(&args),
        Command::Report(args) => report::run_report(&args),
        Command::Eval(args) => eval::run_eval(&args),
        Command::Imitate(args) => imitate::run(&args),
        Command::Render(args) => render_run::run(&args),
        Command::Bench(cmd) => bench::run(&cmd),
    };
    if let Err(e) = result {
        let message = error_message(&e);
        output::errln(&format!("error: {message}"));
        if std::env::args_os().any(|a| a == "--json") {
            outln!("{}", serde_json::json!({ "error": message }));
        }
        std::process::exit(2);
    }
}

/// What must hold before the command line is parsed: every argument UTF-8 (clap and the
/// recorded command line read them as text) and a usable `RAYON_NUM_THREADS`.
fn check_process_inputs() -> std::result::Result<(), String> {
    for (i, arg) in std::env::args_os().enumerate().skip(1) {
        if arg.to_str().is_none() {
            return Err(format!(
                "argument {i} ({}) is not valid UTF-8: roundup takes its arguments and paths as UTF-8 text",
                arg.to_string_lossy()
            ));
        }
    }
    roundup_env::limits::check_thread_env().map_err(|e| e.to_string())
}

/// The error and its causes joined by ": ", leaving out a cause whose text the message
/// already contains (library errors often print their source themselves).
fn error_message(e: &anyhow::Error) -> String {
    let mut message = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if !message.contains(&text) {
            if !message.is_empty() {
                message.push_str(": ");
            }
            message.push_str(&text);
        }
    }
    message
}
