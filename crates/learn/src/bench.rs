//! Update-cost benchmarks: µs per gradient update of every algorithm at a scenario's sizes
//! (the default S2 ones unless `roundup bench update --scenario` names another), the MLP cases of `shared/bench/jax_update_anchor.py` (40→128→128→5 Adam step at
//! batch 256/32/1024, forward at batch 12) for a back-to-back comparison with JAX, and this
//! machine's matrix-multiply rate on the same backend.

use std::time::Instant;

use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use roundup_env::rng::NormalStream;

use crate::config::{Algo, TrainConfig};
use crate::nn::{tensor2, xavier_init, Mlp};
use crate::registry::build;
use crate::replay::Batch;

fn randn(noise: &mut NormalStream, len: usize) -> Vec<f32> {
    (0..len).map(|_| noise.sample() as f32).collect()
}

/// A pool of 16 random S2-sized batches (varied batches avoid denormal drift).
pub(crate) fn batches(size: usize, n: usize, od: usize, sd: usize) -> Vec<Batch> {
    let mut noise = NormalStream::new(ChaCha8Rng::seed_from_u64(7));
    (0..16)
        .map(|k| Batch {
            size,
            obs: randn(&mut noise, size * n * od),
            state: randn(&mut noise, size * sd),
            comm: (0..size * n * n)
                .map(|i| ((i + k) % 3 != 0 && i % (n + 1) != 0) as u8 as f32)
                .collect(),
            actions: (0..size * n).map(|i| ((i * 7 + k) % 5) as u8).collect(),
            rewards: randn(&mut noise, size * n),
            next_obs: randn(&mut noise, size * n * od),
            next_state: randn(&mut noise, size * sd),
            next_comm: (0..size * n * n)
                .map(|i| ((i + k) % 4 != 0 && i % (n + 1) != 0) as u8 as f32)
                .collect(),
            discount: (0..size)
                .map(|i| if i % 50 == 0 { 0.0 } else { 0.9 })
                .collect(),
        })
        .collect()
}

/// Median µs per update of `algo` at the default config on the sizes of `env`'s scenario
/// (`roundup bench update --scenario`; the S2 sizes by default).
pub fn update_us(algo: Algo, env: &roundup_env::RoundupEnv, iters: usize, device: &Device) -> f64 {
    let cfg = TrainConfig {
        algo,
        ..Default::default()
    };
    let mut l = build(&cfg, &env, device, ChaCha8Rng::seed_from_u64(0));
    let pool = batches(cfg.batch_size, env.n_uavs(), env.obs_dim(), env.state_dim());
    for b in pool.iter().take(5) {
        l.update(b);
    }
    median_us(iters, |i| {
        l.update(&pool[i % pool.len()]);
    })
}

/// Median µs of one joint act (all UAVs of one env, the rollout's call per step) of `algo` at
/// the default config on `env`'s scenario: `[stochastic (training), greedy (evaluation)]`,
/// over observations of a fixed-action episode.
pub fn act_us(
    algo: Algo,
    env: &roundup_env::RoundupEnv,
    iters: usize,
    device: &Device,
) -> [f64; 2] {
    let cfg = TrainConfig {
        algo,
        ..Default::default()
    };
    let mut env = env.clone();
    let l = build(&cfg, &env, device, ChaCha8Rng::seed_from_u64(0));
    let n = env.n_uavs();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut frames: Vec<(Vec<f32>, Vec<u8>)> = vec![];
    env.reset(3).expect("reset");
    let mut actions = vec![0u8; n];
    for t in 0..64 {
        frames.push((env.obs().to_vec(), env.comm().to_vec()));
        actions
            .iter_mut()
            .enumerate()
            .for_each(|(i, a)| *a = ((i * 3 + t) % 5) as u8);
        if env.step(&actions).expect("step").done() {
            env.reset(4 + t as u64).expect("reset");
        }
    }
    let mut time = |epsilon: f64| {
        for (o, c) in frames.iter().take(8) {
            l.act(o, c, epsilon, &mut rng, &mut actions);
        }
        median_us(iters, |i| {
            let (o, c) = &frames[i % frames.len()];
            l.act(o, c, epsilon, &mut rng, &mut actions);
        })
    };
    [time(0.1), time(0.0)]
}

/// The median of `v` (the upper one of an even count).
pub fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

/// The median µs of `iters` timed calls `f(i)`, `i` the call's index.
pub fn median_us(iters: usize, mut f: impl FnMut(usize)) -> f64 {
    median(
        (0..iters)
            .map(|i| {
                let t0 = Instant::now();
                f(i);
                t0.elapsed().as_secs_f64() * 1e6
            })
            .collect(),
    )
}

/// Median µs of one MLP 40→128→128→5 MSE + Adam step at `batch` (JAX anchor cases a/b/c).
pub fn mlp_step_us(batch: usize, iters: usize, device: &Device) -> f64 {
    let mut model = xavier_init(
        Mlp::new(&[40, 128, 128, 5], device),
        ChaCha8Rng::seed_from_u64(1),
    );
    let mut optim = AdamConfig::new().init();
    let mut noise = NormalStream::new(ChaCha8Rng::seed_from_u64(2));
    let xs: Vec<Tensor<2>> = (0..64)
        .map(|_| tensor2(&randn(&mut noise, batch * 40), batch, 40, device))
        .collect();
    let ys: Vec<Tensor<2>> = (0..64)
        .map(|_| tensor2(&randn(&mut noise, batch * 5), batch, 5, device))
        .collect();
    let mut step = |i: usize| {
        let loss = (model.forward(xs[i % 64].clone()) - ys[i % 64].clone())
            .powf_scalar(2.0)
            .mean();
        let g = GradientsParams::from_grads(loss.backward(), &model);
        model = optim.step(1e-3, model.clone(), g);
    };
    for i in 0..20 {
        step(i);
    }
    median_us(iters, step)
}

/// Median µs of one forward pass of the same MLP at batch 12 (JAX anchor case d).
pub fn mlp_forward_us(iters: usize, device: &Device) -> f64 {
    let model = xavier_init(
        Mlp::new(&[40, 128, 128, 5], device),
        ChaCha8Rng::seed_from_u64(1),
    )
    .valid();
    let mut noise = NormalStream::new(ChaCha8Rng::seed_from_u64(3));
    let xs: Vec<Tensor<2>> = (0..64)
        .map(|_| tensor2(&randn(&mut noise, 12 * 40), 12, 40, &Device::flex()))
        .collect();
    let _ = device;
    median_us(iters, |i| {
        let _ = model.forward(xs[i % 64].clone()).into_data();
    })
}

/// GFLOP/s of a 256×256 by 256×256 f32 matmul on the plain (non-autodiff) backend.
pub fn matmul_gflops(iters: usize) -> f64 {
    let d = Device::flex();
    let mut noise = NormalStream::new(ChaCha8Rng::seed_from_u64(4));
    let a = tensor2(&randn(&mut noise, 256 * 256), 256, 256, &d);
    let b = tensor2(&randn(&mut noise, 256 * 256), 256, 256, &d);
    let us = median_us(iters, |_| {
        let _ = a.clone().matmul(b.clone()).into_data();
    });
    2.0 * 256f64.powi(3) / (us * 1e-6) / 1e9
}

/// FLOPs of one training step of the 40→128→128→5 MLP at `batch` (forward + backward ≈ 3×).
pub fn mlp_step_flops(batch: usize) -> f64 {
    3.0 * 2.0 * batch as f64 * (40.0 * 128.0 + 128.0 * 128.0 + 128.0 * 5.0)
}

/// Median µs of one Bi-LSTM training step of JAX anchor case e1 (T = 5, input 128, hidden 32
/// per direction, B = 384 sequences, a 2-output head, MSE, Adam). `per_agent` runs HCCL's
/// form of the same computation: 64 × 6 agents whose 5-pair sequences `[h_i; h_j]` are
/// projected once per agent ([`crate::hccl::pair_bilstm`]) instead of once per pair.
pub fn bilstm_step_us(per_agent: bool, iters: usize, device: &Device) -> f64 {
    use burn::nn::{BiLstmConfig, LinearConfig};
    #[derive(burn::module::Module, Debug)]
    struct Net {
        lstm: burn::nn::BiLstm,
        head: burn::nn::Linear,
    }
    let (b, n, h, l) = (64usize, 6usize, 64usize, 32usize);
    let mut net = xavier_init(
        Net {
            lstm: BiLstmConfig::new(2 * h, l, true).init(device),
            head: LinearConfig::new(2 * l, 2).init(device),
        },
        ChaCha8Rng::seed_from_u64(5),
    );
    let mut optim = AdamConfig::new().init();
    let mut noise = NormalStream::new(ChaCha8Rng::seed_from_u64(6));
    let links = Tensor::<3>::ones([b, n, n - 1], device);
    let pool: Vec<(Tensor<3>, Tensor<3>)> = (0..16)
        .map(|_| {
            let x = if per_agent {
                Tensor::<3>::from_data(
                    burn::tensor::TensorData::new(randn(&mut noise, b * n * h), [b, n, h]),
                    device,
                )
            } else {
                Tensor::<3>::from_data(
                    burn::tensor::TensorData::new(
                        randn(&mut noise, b * n * (n - 1) * 2 * h),
                        [b * n, n - 1, 2 * h],
                    ),
                    device,
                )
            };
            let y = Tensor::<3>::from_data(
                burn::tensor::TensorData::new(
                    randn(&mut noise, b * n * (n - 1) * 2),
                    [b * n, n - 1, 2],
                ),
                device,
            );
            (x, y)
        })
        .collect();
    let mut step = |i: usize| {
        let (x, y) = pool[i % pool.len()].clone();
        let seq = if per_agent {
            crate::hccl::pair_bilstm(&net.lstm, x, links.clone())
        } else {
            net.lstm.forward(x, None).0
        };
        let out = net
            .head
            .forward(seq.reshape([b * n * (n - 1), 2 * l]))
            .reshape([b * n, n - 1, 2]);
        let loss = (out - y).powf_scalar(2.0).mean();
        let g = GradientsParams::from_grads(loss.backward(), &net);
        net = optim.step(1e-3, net.clone(), g);
    };
    for i in 0..5 {
        step(i);
    }
    median_us(iters, step)
}

/// HCCL's default configuration and the built-in default scenario: the sizes the cost
/// examples (`examples/actor_cost.rs`, `examples/critic_cost.rs`) time the pieces at.
pub fn hccl_default_sizes() -> (TrainConfig, roundup_env::RoundupEnv) {
    let cfg = TrainConfig {
        algo: Algo::Hccl,
        ..Default::default()
    };
    let scenario = roundup_env::registry::roundup_scenario(roundup_env::registry::DEFAULT_SCENARIO)
        .expect("the default scenario is registered");
    let env = roundup_env::RoundupEnv::new(scenario).expect("the default scenario is valid");
    (cfg, env)
}

/// HCCL's update at the sizes of `env`'s scenario: median µs per update and the mean µs of
/// each phase ([`crate::hccl::PHASES`]).
pub fn hccl_breakdown(
    env: &roundup_env::RoundupEnv,
    iters: usize,
    device: &Device,
) -> (f64, [f64; 5]) {
    let cfg = TrainConfig {
        algo: Algo::Hccl,
        ..Default::default()
    };
    let mut l = crate::hccl::Hccl::new(&cfg, env, device, ChaCha8Rng::seed_from_u64(0));
    // Random batches (as for the other algorithms); visibility flags are then random too.
    let pool = batches(cfg.batch_size, env.n_uavs(), env.obs_dim(), env.state_dim());
    for b in pool.iter().take(3) {
        l.update(b);
    }
    let before = l.phase_seconds();
    let us = median_us(iters, |i| {
        l.update(&pool[i % pool.len()]);
    });
    let after = l.phase_seconds();
    let mut phases = [0.0; 5];
    for (p, (a, b)) in phases.iter_mut().zip(after.iter().zip(before)) {
        *p = (a - b) / iters as f64 * 1e6;
    }
    (us, phases)
}
