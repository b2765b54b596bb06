//! What HCCL's critic and opponent predictor cost at the sizes of one update (issue 36): the
//! critic's TD pass (forward with noise, backward into the weights and the joint action), its
//! PG pass (a frozen copy, forward and backward into the joint action only) and its target pass
//! (no autodiff); the predictor's training pass (forward, backward) and its pass without
//! autodiff (the inputs of the target actor). Medians of 300 calls on one thread, S2 sizes,
//! batch 64, observations drawn uniformly (so about half the visibility flags are on):
//!
//! ```sh
//! cargo run --release -p roundup-learn --example critic_cost
//! ```
//!
//! docs/hccl.md ("Performance") reads the figures against the update's critic phases.

use burn::prelude::*;
use roundup_learn::bench::median_us;
use roundup_learn::hccl::{pred_inputs, HcclCritic, Predictor};

/// The three critic passes of an update.
#[derive(Clone, Copy, PartialEq)]
enum Pass {
    /// Forward with noise, backward into the weights and the joint action.
    Td,
    /// A frozen copy, forward, backward into the joint action only.
    Pg,
    /// Forward without autodiff (the bootstrap side).
    Target,
}

fn main() {
    let d = roundup_learn::cpu_device();
    let di = d.clone().inner();
    let (cfg, env) = roundup_learn::bench::hccl_default_sizes();
    let (b, n, od, sd) = (cfg.batch_size, env.n_uavs(), env.obs_dim(), env.state_dim());
    println!("| critic pass (S2, batch {b}, {n} UAVs) | µs |\n|---|---|");
    for (name, pass) in [
        (
            "TD pass: forward with noise, backward into weights and joint action",
            Pass::Td,
        ),
        (
            "PG pass: frozen copy, forward, backward into the joint action",
            Pass::Pg,
        ),
        ("target pass: forward without autodiff", Pass::Target),
    ] {
        let dev = if pass == Pass::Target { &di } else { &d };
        let r2 =
            |dims: [usize; 2]| Tensor::<2>::random(dims, burn::tensor::Distribution::Default, dev);
        let state = r2([b, sd]);
        let joint = r2([b * n, 5 * n]);
        let joint = if pass == Pass::Target {
            joint
        } else {
            joint.require_grad()
        };
        let obs = Tensor::<3>::random([b, n, od], burn::tensor::Distribution::Default, dev);
        let groups = Tensor::<3>::ones([b, n, n], dev);
        let critic = HcclCritic::new(&cfg, n, od, sd, 5, dev);
        let critic = if pass == Pass::Pg {
            critic.no_grad()
        } else {
            critic
        };
        let eps = r2([b * n, cfg.hccl.cognition_dim]);
        let us = median_us(300, |_| {
            let noise = (pass == Pass::Td).then(|| eps.clone());
            let out = critic.forward(
                state.clone(),
                joint.clone(),
                obs.clone(),
                groups.clone(),
                noise,
            );
            match pass {
                Pass::Td => {
                    let rec = critic.reconstruct(out.cog).sum();
                    std::hint::black_box(
                        (out.q.sum() + out.mu.sum() + out.logstd.sum() + rec).backward(),
                    );
                }
                Pass::Pg => {
                    std::hint::black_box(out.q.sum().backward());
                }
                Pass::Target => {
                    std::hint::black_box(out.q.into_data());
                }
            }
        });
        println!("| {name} | {us:.0} |");
    }
    let k = env.n_targets();
    let obs: Vec<f32> = (0..b * n * od)
        .map(|i| ((i * 7919) % 1000) as f32 / 1000.0)
        .collect();
    let p = pred_inputs(&obs, od, n, k);
    for (name, dev, grad) in [
        ("predictor: forward + backward (autodiff)", &d, true),
        ("predictor: forward without autodiff", &di, false),
    ] {
        let predictor = Predictor::new(cfg.hccl.gat_dim, dev);
        let us = median_us(300, |_| {
            let pred = predictor.forward(&p, n, k, dev);
            if grad {
                std::hint::black_box(pred.sum().backward());
            } else {
                std::hint::black_box(pred.into_data());
            }
        });
        println!("| {name} | {us:.0} |");
    }
}
