//! Update-cost benchmarks: µs per gradient update of every algorithm at the default S2
//! sizes, the MLP cases of `shared/bench/jax_update_anchor.py` (40→128→128→5 Adam step at
//! batch 256/32/1024, forward at batch 12) for a back-to-back comparison with JAX, and this
//! machine's matrix-multiply rate on the same backend.

use std::time::Instant;

use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use roundup_env::rng::NormalStream;

use crate::config::{Algo, TrainConfig};
use crate::learner::build;
use crate::nn::{tensor2, xavier_init, Mlp};
use crate::replay::Batch;

fn randn(noise: &mut NormalStream, len: usize) -> Vec<f32> {
    (0..len).map(|_| noise.sample() as f32).collect()
}

/// A pool of 16 random S2-sized batches (varied batches avoid denormal drift).
fn batches(size: usize, n: usize, od: usize, sd: usize) -> Vec<Batch> {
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
            terminal: (0..size).map(|i| (i % 50 == 0) as u8 as f32).collect(),
        })
        .collect()
}

/// Median µs per update of `algo` at the default config on the `s2-simple-v0` sizes.
pub fn update_us(algo: Algo, iters: usize, device: &Device) -> f64 {
    let cfg = TrainConfig {
        algo,
        ..Default::default()
    };
    let scenario = roundup_env::registry::roundup_scenario("s2-simple-v0").expect("registered");
    let env = roundup_env::RoundupEnv::new(scenario).expect("valid");
    let mut l = build(&cfg, &env, device, ChaCha8Rng::seed_from_u64(0));
    let pool = batches(cfg.batch_size, env.n_uavs(), env.obs_dim(), env.state_dim());
    for b in pool.iter().take(5) {
        l.update(b);
    }
    median_us(iters, |i| {
        l.update(&pool[i % pool.len()]);
    })
}

fn median_us(iters: usize, mut f: impl FnMut(usize)) -> f64 {
    let mut t: Vec<f64> = (0..iters)
        .map(|i| {
            let t0 = Instant::now();
            f(i);
            t0.elapsed().as_secs_f64() * 1e6
        })
        .collect();
    t.sort_by(|a, b| a.total_cmp(b));
    t[t.len() / 2]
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
