//! What the optimiser's share of an HCCL update costs (issue 36): the actor's gradient
//! clipping (`nn::clip_grad_norm`, one sum and read-back per parameter tensor) and burn's Adam
//! step, beside the actor pass whose gradients they take. Medians of 100 updates after 20, on
//! one thread, S2 sizes, batch 64:
//!
//! ```sh
//! cargo run --release -p roundup-learn --example adam_cost
//! ```
use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use roundup_learn::hccl::{ActorNoise, CommFlags, HcclActor};
use roundup_learn::{Algo, TrainConfig};
use std::time::Instant;
fn main() {
    let d = roundup_learn::cpu_device();
    let cfg = TrainConfig {
        algo: Algo::Hccl,
        ..Default::default()
    };
    let scenario = roundup_env::registry::roundup_scenario(roundup_env::registry::DEFAULT_SCENARIO)
        .expect("registered");
    let env = roundup_env::RoundupEnv::new(scenario).expect("valid");
    let (b, n, od, k) = (64, env.n_uavs(), env.obs_dim(), env.n_targets());
    let mut actor = HcclActor::new(&cfg, n, od, k, 5, &d);
    let mut optim: burn::optim::ModuleOptimizer = AdamConfig::new().init();
    let flags = CommFlags {
        hard: true,
        soft: true,
        renormalise: cfg.hccl.renormalise_messages,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let x = Tensor::<2>::random([b * n, od + n], burn::tensor::Distribution::Default, &d);
    let comm = Tensor::<3>::ones([b, n, n], &d);
    let preds = Tensor::<2>::zeros([b * n, 5 * k], &d);
    let (mut tg, mut ts, mut tc) = (vec![], vec![], vec![]);
    for i in 0..120 {
        let noise = ActorNoise::draw(&mut rng, b, n, cfg.hccl.cognition_dim, &d);
        let t = Instant::now();
        let out = actor.forward(x.clone(), comm.clone(), preds.clone(), Some(&noise), flags);
        let g = (out.logits.sum() + out.mu.sum() + out.logstd.sum()).backward();
        let mut grads = GradientsParams::from_grads(g, &actor);
        let t1 = Instant::now();
        let _ = roundup_learn::nn::clip_grad_norm(&actor, &mut grads, 10.0);
        let t2 = Instant::now();
        actor = optim.step(1e-4, actor.clone(), grads);
        let t3 = Instant::now();
        if i >= 20 {
            tg.push((t1 - t).as_secs_f64() * 1e6);
            tc.push((t2 - t1).as_secs_f64() * 1e6);
            ts.push((t3 - t2).as_secs_f64() * 1e6);
        }
    }
    for v in [&mut tg, &mut tc, &mut ts] {
        v.sort_by(|a, b| a.total_cmp(b));
    }
    println!(
        "actor ({} parameters): pass forward + backward {:.0} µs, gradient clipping {:.0} µs, Adam step {:.0} µs",
        burn::module::Module::num_params(&actor),
        tg[50], tc[50], ts[50]
    );
}
