//! `roundup`: the command line of the roundup project (a thin layer over the libraries).
#![warn(missing_docs)]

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

fn main() {
    let cli = Cli::parse();
    let result: Result<()> = match cli.command {
        Command::Scenarios { show } => simulate::scenarios(show.as_deref()),
        Command::Simulate(args) => simulate::run(&args),
        Command::Calibrate(args) => calibrate::run(&args),
        Command::Train(args) => train::run_train(&args),
        Command::Plot(args) => report::run_plot(&args),
        Command::Report(args) => report::run_report(&args),
        Command::Eval(args) => eval::run_eval(&args),
        Command::Imitate(args) => imitate::run(&args),
        Command::Render(args) => render_run::run(&args),
        Command::Bench(cmd) => bench::run(&cmd),
    };
    if let Err(e) = result {
        let message = error_message(&e);
        eprintln!("error: {message}");
        if std::env::args().any(|a| a == "--json") {
            println!("{}", serde_json::json!({ "error": message }));
        }
        std::process::exit(2);
    }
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
