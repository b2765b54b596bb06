//! `roundup bench`: throughput of the simulators, one thread and all threads.
//!
//! Actions come from a pre-drawn pool (64 random joint actions per environment slot,
//! cycled), so the figure measures the simulator, not the random-number generator.

use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use rand::RngExt;
use rayon::prelude::*;
use roundup_env::mpe_tag::{MpeTag, MpeTagConfig};
use roundup_env::registry;
use roundup_env::rng::{mix_seed, stream, Stream};
use roundup_env::BatchEnv;
use std::time::Instant;

/// Benchmarks.
#[derive(Subcommand, Debug)]
pub enum BenchCommand {
    /// Env-steps per second of a roundup scenario (batched, auto-reset, random actions).
    Env(EnvBench),
    /// Env-steps per second of `mpe-tag-v0` (for the side-by-side with mpe2 and JaxMARL).
    MpeTag(MpeBench),
    /// µs per gradient update of each algorithm, the JAX anchor MLP cases, and the matmul rate.
    Update(UpdateBench),
}

/// Arguments of `roundup bench update`.
#[derive(Args, Debug)]
pub struct UpdateBench {
    /// Algorithm to time (`all` for every one).
    #[arg(long, default_value = "all")]
    pub algo: String,
    /// Timed iterations per case (the median is reported).
    #[arg(long, default_value_t = 200)]
    pub iters: usize,
    /// Which part to run: `all`, `mlp` (the JAX anchor MLP cases and the matmul rate),
    /// `bilstm` (cases e1 and e1'), `algos` (the per-algorithm updates) or `act` (the
    /// per-algorithm joint act of one rollout step); for profiling one part.
    #[arg(long, default_value = "all", value_parser = ["all", "mlp", "bilstm", "algos", "act"])]
    pub only: String,
    /// Scenario (registered id or TOML path) whose sizes (UAVs, targets, obstacles) the
    /// per-algorithm updates and acts are timed at; the MLP and Bi-LSTM cases keep theirs.
    #[arg(long, default_value = roundup_env::registry::DEFAULT_SCENARIO)]
    pub scenario: String,
    /// Finish with one JSON line.
    #[arg(long)]
    pub json: bool,
}

/// Arguments of `roundup bench env`.
#[derive(Args, Debug)]
pub struct EnvBench {
    /// Scenario id or `.toml` path.
    #[arg(long, default_value = roundup_env::registry::DEFAULT_SCENARIO)]
    pub scenario: String,
    /// Number of environments in the batch.
    #[arg(long, default_value_t = 1024)]
    pub envs: usize,
    /// Seconds to measure for each of the two thread settings.
    #[arg(long, default_value_t = 3.0)]
    pub seconds: f64,
    /// Scenario overrides, as in `simulate` (`--set` is kept as an alias).
    #[arg(long = "scenario-set", visible_alias = "set", value_name = "KEY=VALUE")]
    pub overrides: Vec<String>,
    /// Finish with one JSON line.
    #[arg(long)]
    pub json: bool,
}

/// Arguments of `roundup bench mpe-tag`.
#[derive(Args, Debug)]
pub struct MpeBench {
    /// Adversaries.
    #[arg(long, default_value_t = 6)]
    pub adversaries: usize,
    /// Good agents.
    #[arg(long, default_value_t = 2)]
    pub good: usize,
    /// Obstacles.
    #[arg(long, default_value_t = 2)]
    pub obstacles: usize,
    /// Number of environments.
    #[arg(long, default_value_t = 1024)]
    pub envs: usize,
    /// Seconds to measure for each of the two thread settings.
    #[arg(long, default_value_t = 3.0)]
    pub seconds: f64,
    /// Finish with one JSON line.
    #[arg(long)]
    pub json: bool,
}

/// Runs a benchmark.
pub fn run(cmd: &BenchCommand) -> Result<()> {
    match cmd {
        BenchCommand::Env(a) => bench_env(a),
        BenchCommand::MpeTag(a) => bench_mpe(a),
        BenchCommand::Update(a) => bench_update(a),
    }
}

fn check(envs: usize, seconds: f64) -> Result<()> {
    if envs == 0 {
        bail!("--envs must be >= 1");
    }
    if !(seconds > 0.0 && seconds <= 3600.0) {
        bail!("--seconds must be in (0, 3600], got {seconds}");
    }
    Ok(())
}

/// 64 pre-drawn joint actions of `len` discrete actions each, cycled by the benchmarks.
fn action_pool(len: usize) -> Vec<Vec<u8>> {
    let mut rng = stream(0, Stream::Policy);
    (0..64)
        .map(|_| (0..len).map(|_| rng.random_range(0..5u8)).collect())
        .collect()
}

/// Steps `step()` repeatedly for about `seconds`; returns calls per second.
fn time_loop(seconds: f64, mut step: impl FnMut(usize) -> Result<()>) -> Result<f64> {
    // Warm up (allocation, caches, thread pool).
    for i in 0..3 {
        step(i)?;
    }
    let t0 = Instant::now();
    let mut calls = 0usize;
    while t0.elapsed().as_secs_f64() < seconds {
        step(calls)?;
        calls += 1;
    }
    Ok(calls as f64 / t0.elapsed().as_secs_f64())
}

fn bench_env(a: &EnvBench) -> Result<()> {
    check(a.envs, a.seconds)?;
    let cfg = registry::roundup_scenario(&a.scenario)?.with_overrides(&a.overrides)?;
    // The batch and the 64 pre-drawn joint actions, checked before either is allocated.
    let per_env = BatchEnv::bytes_per_env(&cfg) + 64 * cfg.uavs as u128;
    roundup_env::limits::check_fits("--envs", a.envs, a.envs as u128 * per_env)?;
    let pool = action_pool(a.envs * cfg.uavs);
    let mut rates = vec![];
    for parallel in [false, true] {
        let mut batch = BatchEnv::new(&cfg, a.envs, 0, parallel)?;
        let r = time_loop(a.seconds, |i| Ok(batch.step(&pool[i % pool.len()])?))?;
        rates.push(r * a.envs as f64);
    }
    let threads = rayon::current_num_threads();
    outln!(
        "scenario {} (N={}, K={}, M={}), {} envs",
        cfg.id,
        cfg.uavs,
        cfg.targets,
        cfg.obstacles,
        a.envs
    );
    outln!("1 thread     {:>12.0} env-steps/s", rates[0]);
    outln!("{threads} threads    {:>12.0} env-steps/s", rates[1]);
    if a.json {
        outln!(
            "{}",
            serde_json::json!({"bench": "env", "scenario": cfg.id, "uavs": cfg.uavs, "targets": cfg.targets, "obstacles": cfg.obstacles,
                "envs": a.envs, "steps_per_s_1_thread": rates[0], "steps_per_s_all": rates[1], "threads": threads})
        );
    }
    Ok(())
}

fn bench_mpe(a: &MpeBench) -> Result<()> {
    check(a.envs, a.seconds)?;
    let cfg = MpeTagConfig {
        adversaries: a.adversaries,
        good: a.good,
        obstacles: a.obstacles,
        max_cycles: 25,
    };
    let proto = MpeTag::new(cfg.clone())?;
    let n = proto.n_agents();
    // Each environment (its state, buffers and agents, generously) and its share of the 64
    // pre-drawn joint actions, checked before allocating.
    let per_env = std::mem::size_of::<MpeTag>() as u128 + 4096 + (512 + 64) * n as u128;
    roundup_env::limits::check_fits("--envs", a.envs, a.envs as u128 * per_env)?;
    let pool = action_pool(a.envs * n);
    let mut rates = vec![];
    for parallel in [false, true] {
        let mut envs: Vec<MpeTag> = (0..a.envs)
            .map(|e| {
                let mut m = proto.clone();
                m.reset(mix_seed(0, e as u64));
                m
            })
            .collect();
        let mut episodes = vec![0u64; a.envs];
        let mut step = |i: usize| -> Result<()> {
            let acts = &pool[i % pool.len()];
            let one = |(e, (env, ep)): (usize, (&mut MpeTag, &mut u64))| -> Result<()> {
                if env.step_discrete(&acts[e * n..(e + 1) * n])? {
                    *ep += 1;
                    env.reset(mix_seed(*ep, e as u64));
                }
                Ok(())
            };
            if parallel {
                envs.par_iter_mut()
                    .zip(episodes.par_iter_mut())
                    .enumerate()
                    .try_for_each(one)
            } else {
                envs.iter_mut()
                    .zip(episodes.iter_mut())
                    .enumerate()
                    .try_for_each(one)
            }
        };
        let r = time_loop(a.seconds, &mut step)?;
        rates.push(r * a.envs as f64);
    }
    let threads = rayon::current_num_threads();
    outln!(
        "mpe-tag-v0 ({} adversaries, {} good, {} obstacles), {} envs",
        a.adversaries,
        a.good,
        a.obstacles,
        a.envs
    );
    outln!("1 thread     {:>12.0} env-steps/s", rates[0]);
    outln!("{threads} threads    {:>12.0} env-steps/s", rates[1]);
    if a.json {
        outln!(
            "{}",
            serde_json::json!({"bench": "mpe-tag", "adversaries": a.adversaries, "good": a.good, "obstacles": a.obstacles,
                "envs": a.envs, "steps_per_s_1_thread": rates[0], "steps_per_s_all": rates[1], "threads": threads})
        );
    }
    Ok(())
}

fn bench_update(a: &UpdateBench) -> Result<()> {
    use roundup_learn::bench::*;
    use roundup_learn::Algo;
    if a.iters == 0 {
        bail!("--iters must be >= 1");
    }
    let algos: Vec<Algo> = if a.algo == "all" {
        Algo::ALL.to_vec()
    } else {
        vec![Algo::from_name(&a.algo)
            .ok_or_else(|| anyhow::anyhow!("unknown algorithm `{}`", a.algo))?]
    };
    let d = roundup_learn::cpu_device();
    let scenario = registry::roundup_scenario(&a.scenario)
        .with_context(|| format!("--scenario {}", a.scenario))?;
    let env = roundup_env::RoundupEnv::new(scenario)
        .with_context(|| format!("--scenario {}", a.scenario))?;
    let sizes = format!(
        "{}: {} UAVs, {} targets, {} obstacles",
        a.scenario,
        env.n_uavs(),
        env.n_targets(),
        env.n_obstacles()
    );
    let part = |p: &str| a.only == "all" || a.only == p;
    let mut gflops = f64::NAN;
    let mut cases = serde_json::Map::new();
    if part("mlp") {
        gflops = matmul_gflops(a.iters.max(50));
        outln!("matmul 256x256x256 (burn flex, f32): {gflops:.1} GFLOP/s");
        outln!("\n| case | µs (median) | GFLOP/s | fraction of matmul rate |\n|---|---|---|---|");
        for (name, batch) in [
            ("a: mlp step, batch 256", 256usize),
            ("b: mlp step, batch 32", 32),
            ("c: mlp step, batch 1024", 1024),
        ] {
            let us = mlp_step_us(batch, a.iters, &d);
            let rate = mlp_step_flops(batch) / (us * 1e-6) / 1e9;
            outln!("| {name} | {us:.0} | {rate:.1} | {:.2} |", rate / gflops);
            cases.insert(name.into(), us.into());
        }
        let fwd = mlp_forward_us(a.iters, &d);
        outln!("| d: mlp forward, batch 12 | {fwd:.1} | – | – |");
        cases.insert("d: mlp forward, batch 12".into(), fwd.into());
    }
    for (name, per_agent) in [
        ("e1: bilstm step T=5 I=128 H=32 B=384 (burn BiLstm)", false),
        ("e1': the same, projection per agent (HCCL)", true),
    ] {
        if !part("bilstm") {
            break;
        }
        let us = bilstm_step_us(per_agent, a.iters.clamp(1, 200), &d);
        outln!("| {name} | {us:.0} | – | – |");
        cases.insert(name.into(), us.into());
    }
    if part("algos") {
        outln!("\n| algo | µs per update ({sizes}; batch 64) |\n|---|---|");
    }
    let mut algos_us = serde_json::Map::new();
    for algo in algos.iter().copied().filter(|_| part("algos")) {
        if algo == Algo::Hccl {
            let (us, phases) = hccl_breakdown(&env, a.iters.clamp(1, 100), &d);
            let parts: Vec<String> = roundup_learn::hccl::PHASES
                .iter()
                .zip(phases)
                .map(|(p, v)| format!("{p} {v:.0}"))
                .collect();
            outln!("| hccl | {us:.0} (mean per phase: {}) |", parts.join(", "));
            algos_us.insert("hccl".into(), us.into());
            let ph: serde_json::Map<String, serde_json::Value> = roundup_learn::hccl::PHASES
                .iter()
                .zip(phases)
                .map(|(p, v)| (p.to_string(), v.into()))
                .collect();
            algos_us.insert("hccl_phases".into(), ph.into());
            continue;
        }
        let us = update_us(algo, &env, a.iters, &d);
        outln!("| {} | {us:.0} |", algo.name());
        algos_us.insert(algo.name().into(), us.into());
    }
    let mut act = serde_json::Map::new();
    if part("act") {
        outln!("\n| algo | µs per joint act ({sizes}), training (stochastic) | greedy (evaluation) |\n|---|---|---|");
        for &algo in &algos {
            let [train, greedy] = act_us(algo, &env, a.iters, &d);
            outln!("| {} | {train:.0} | {greedy:.0} |", algo.name());
            act.insert(
                algo.name().into(),
                serde_json::json!({"train": train, "greedy": greedy}),
            );
        }
    }
    if a.json {
        outln!(
            "{}",
            serde_json::json!({"bench": "update", "scenario": a.scenario, "matmul_gflops": gflops, "cases_us": cases, "update_us": algos_us, "act_us": act})
        );
    }
    Ok(())
}
