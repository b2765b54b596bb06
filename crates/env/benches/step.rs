//! Criterion benchmarks of the simulator's hot paths: one `RoundupEnv::step`, one batched
//! step (serial and rayon), and one `MpeTag` step. Actions come from a pre-drawn pool.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use rand::RngExt;
use roundup_env::mpe_tag::{MpeTag, MpeTagConfig};
use roundup_env::registry::roundup_scenario;
use roundup_env::rng::{stream, Stream};
use roundup_env::{BatchEnv, RoundupEnv};
use std::hint::black_box;

fn pool(len: usize) -> Vec<Vec<u8>> {
    let mut rng = stream(0, Stream::Policy);
    (0..64)
        .map(|_| (0..len).map(|_| rng.random_range(0..5u8)).collect())
        .collect()
}

fn single_step(c: &mut Criterion) {
    let mut g = c.benchmark_group("env_step");
    for id in ["s2-simple-v0", "s3-simple-v0"] {
        let cfg = roundup_scenario(id).unwrap();
        let mut env = RoundupEnv::new(cfg).unwrap();
        let actions = pool(env.n_uavs());
        let mut i = 0usize;
        let mut episode = 0u64;
        env.reset(0).unwrap();
        g.throughput(Throughput::Elements(1));
        g.bench_function(id, |b| {
            b.iter(|| {
                i += 1;
                let out = env.step(black_box(&actions[i % 64])).unwrap();
                if out.done() {
                    episode += 1;
                    env.reset(episode).unwrap();
                }
            })
        });
    }
    g.finish();
}

fn batched_step(c: &mut Criterion) {
    let mut g = c.benchmark_group("batch_step");
    let cfg = roundup_scenario("s2-simple-v0").unwrap();
    for (envs, parallel) in [(256usize, false), (256, true), (1024, false), (1024, true)] {
        let mut batch = BatchEnv::new(&cfg, envs, 0, parallel).unwrap();
        let actions = pool(envs * cfg.uavs);
        let mut i = 0usize;
        g.throughput(Throughput::Elements(envs as u64));
        let label = if parallel { "rayon" } else { "serial" };
        g.bench_with_input(BenchmarkId::new(label, envs), &envs, |b, _| {
            b.iter(|| {
                i += 1;
                batch.step(black_box(&actions[i % 64])).unwrap();
            })
        });
    }
    g.finish();
}

fn mpe_step(c: &mut Criterion) {
    let mut g = c.benchmark_group("mpe_tag_step");
    for (a, gd, o) in [(3usize, 1usize, 2usize), (6, 2, 2), (24, 8, 2)] {
        let mut env = MpeTag::new(MpeTagConfig {
            adversaries: a,
            good: gd,
            obstacles: o,
            max_cycles: 25,
        })
        .unwrap();
        env.reset(0);
        let actions = pool(env.n_agents());
        let mut i = 0usize;
        g.throughput(Throughput::Elements(1));
        g.bench_function(format!("{a}/{gd}/{o}"), |b| {
            b.iter(|| {
                i += 1;
                if env.step_discrete(black_box(&actions[i % 64])).unwrap() {
                    env.reset(i as u64);
                }
            })
        });
    }
    g.finish();
}

criterion_group!(benches, single_step, batched_step, mpe_step);
criterion_main!(benches);
