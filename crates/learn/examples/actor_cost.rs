//! What the pieces of HCCL's actor cost at the sizes of one update (issue 36): the pair
//! Bi-LSTM of the hard attention (traced forward and its backward; the untraced forward of
//! the target pass), the whole actor pass, with and without autodiff, and the optimiser's
//! share of an actor step (the gradient clipping and burn's Adam). Medians on one thread, S2
//! sizes, batch 64:
//!
//! ```sh
//! cargo run --release -p roundup-learn --example actor_cost
//! ```
//!
//! docs/hccl.md ("Performance") reads the figures against the update's ~22 ms.

use burn::nn::BiLstmConfig;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use roundup_learn::bench::{median, median_us};
use roundup_learn::hccl::{pair_bilstm, ActorNoise, CommFlags, HcclActor, HcclCritic};
use roundup_learn::TrainConfig;
use std::time::Instant;

/// µs of `f` per call, the median of `reps` timed calls after 5 untimed ones.
fn time(reps: usize, mut f: impl FnMut()) -> f64 {
    for _ in 0..5 {
        f();
    }
    median_us(reps, |_| f())
}

fn main() {
    let d = roundup_learn::cpu_device();
    let di = d.clone().inner();
    let (cfg, env) = roundup_learn::bench::hccl_default_sizes();
    let (b, n, od, k) = (cfg.batch_size, env.n_uavs(), env.obs_dim(), env.n_targets());
    let (h, l) = (cfg.hidden, cfg.hccl.lstm_hidden);
    let reps = 200;
    let rand3 = |dims: [usize; 3], dev: &Device| {
        Tensor::<3>::random(dims, burn::tensor::Distribution::Default, dev)
    };
    println!("| piece (S2, batch {b}, {n} UAVs) | µs |\n|---|---|");
    // The pair Bi-LSTM alone (burn's BiLstm weights, laid out for the fused kernel per call,
    // as the update's passes do).
    let lstm = BiLstmConfig::new(2 * h, l, true).init(&d);
    let hx = rand3([b, n, h], &d).require_grad();
    let links = Tensor::<3>::ones([b, n, n - 1], &d);
    let us = time(reps, || {
        let seq = pair_bilstm(&lstm, hx.clone(), links.clone());
        std::hint::black_box(seq.sum().backward());
    });
    println!("| pair Bi-LSTM, traced forward + backward (autodiff) | {us:.0} |");
    let lstm_i = BiLstmConfig::new(2 * h, l, true).init(&di);
    let (hxi, links_i) = (rand3([b, n, h], &di), Tensor::<3>::ones([b, n, n - 1], &di));
    let us = time(reps, || {
        std::hint::black_box(pair_bilstm(&lstm_i, hxi.clone(), links_i.clone()));
    });
    println!("| pair Bi-LSTM, forward without autodiff (the target pass) | {us:.0} |");
    // The whole actor pass.
    let flags = CommFlags {
        hard: cfg.hccl.hard_attention,
        soft: cfg.hccl.soft_attention,
        renormalise: cfg.hccl.renormalise_messages,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for (name, dev, grad) in [
        (
            "actor pass, stochastic, forward + backward (autodiff)",
            &d,
            true,
        ),
        (
            "actor pass, deterministic, no autodiff (the target pass)",
            &di,
            false,
        ),
    ] {
        let actor = HcclActor::new(&cfg, n, od, k, 5, dev);
        let x = Tensor::<2>::random([b * n, od + n], burn::tensor::Distribution::Default, dev);
        let comm = Tensor::<3>::ones([b, n, n], dev);
        let preds = Tensor::<2>::zeros([b * n, 5 * k], dev);
        let noise = ActorNoise::draw(&mut rng, b, n, cfg.hccl.cognition_dim, dev);
        let us = time(reps, || {
            let out = actor.forward(
                x.clone(),
                comm.clone(),
                preds.clone(),
                grad.then_some(&noise),
                flags,
            );
            if grad {
                std::hint::black_box(
                    (out.logits.sum() + out.mu.sum() + out.logstd.sum()).backward(),
                );
            } else {
                std::hint::black_box(out.logits);
            }
        });
        println!("| {name} | {us:.0} |");
    }
    // The optimiser's share of a step, for the actor and the critic (the gradients of a pass
    // like the update's): the clipping (`nn::clip_grad_norm`, one sum and read-back per
    // parameter tensor) and burn's Adam step.
    let (x, comm, preds) = (
        Tensor::<2>::random([b * n, od + n], burn::tensor::Distribution::Default, &d),
        Tensor::<3>::ones([b, n, n], &d),
        Tensor::<2>::zeros([b * n, 5 * k], &d),
    );
    let dc = cfg.hccl.cognition_dim;
    let actor = HcclActor::new(&cfg, n, od, k, 5, &d);
    optimiser_rows("actor", actor, &cfg, |m| {
        let noise = ActorNoise::draw(&mut rng, b, n, dc, &d);
        let out = m.forward(x.clone(), comm.clone(), preds.clone(), Some(&noise), flags);
        (out.logits.sum() + out.mu.sum() + out.logstd.sum()).backward()
    });
    let sd = env.state_dim();
    let rand2 =
        |dims: [usize; 2]| Tensor::<2>::random(dims, burn::tensor::Distribution::Default, &d);
    let (state, joint) = (rand2([b, sd]), rand2([b * n, 5 * n]));
    let (obs, groups) = (rand3([b, n, od], &d), Tensor::<3>::ones([b, n, n], &d));
    let critic = HcclCritic::new(&cfg, n, od, sd, 5, &d);
    optimiser_rows("critic", critic, &cfg, |m| {
        let out = m.forward(
            state.clone(),
            joint.clone(),
            obs.clone(),
            groups.clone(),
            None,
        );
        (out.q.sum() + out.mu.sum() + out.logstd.sum()).backward()
    });
}

/// Prints the medians over 100 steps (after 20) of the gradient clipping and of burn's Adam
/// step of `module`, whose gradients `backward` makes from the module as it is, and of
/// roundup's one-pass clip + Adam (`optim::Adam`, the same step bit for bit).
fn optimiser_rows<M: burn::module::Module>(
    name: &str,
    module: M,
    cfg: &TrainConfig,
    mut backward: impl FnMut(&M) -> burn::tensor::Gradients,
) {
    let params = module.num_params();
    let mut optim: ModuleOptimizer = AdamConfig::new().init();
    let (mut clip, mut step) = (vec![], vec![]);
    let mut burns = module.clone();
    for i in 0..120 {
        let mut grads = GradientsParams::from_grads(backward(&burns), &burns);
        let t = Instant::now();
        roundup_learn::nn::clip_grad_norm(&burns, &mut grads, cfg.grad_clip);
        let t1 = Instant::now();
        burns = optim.step(cfg.lr, burns.clone(), grads);
        if i >= 20 {
            clip.push((t1 - t).as_secs_f64() * 1e6);
            step.push(t1.elapsed().as_secs_f64() * 1e6);
        }
    }
    let mut flat = roundup_learn::optim::Adam::new();
    let mut ours = module;
    let mut both = vec![];
    for i in 0..120 {
        let grads = GradientsParams::from_grads(backward(&ours), &ours);
        let t = Instant::now();
        ours = flat.step(cfg.lr, ours.clone(), grads, cfg.grad_clip).0;
        if i >= 20 {
            both.push(t.elapsed().as_secs_f64() * 1e6);
        }
    }
    println!(
        "| {name} step ({params} parameters): gradient clipping | {:.0} |",
        median(clip)
    );
    println!("| {name} step: burn's Adam | {:.0} |", median(step));
    println!(
        "| {name} step: roundup's clip + Adam in one pass (`optim::Adam`) | {:.0} |",
        median(both)
    );
}
