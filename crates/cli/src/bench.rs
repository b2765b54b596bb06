//! `roundup bench`.

use anyhow::Result;
use clap::Subcommand;

/// Benchmarks.
#[derive(Subcommand, Debug)]
pub enum BenchCommand {}

/// Runs a benchmark.
pub fn run(cmd: &BenchCommand) -> Result<()> {
    match *cmd {}
}
