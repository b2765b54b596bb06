//! What HCCL's critic and opponent predictor cost at the sizes of one update (issue 36): the
//! critic's TD pass (forward with noise, backward into the weights and the joint action), its
//! PG pass (a frozen copy, forward and backward into the joint action only) and its target pass
//! (no autodiff); the predictor's training pass (forward, backward) and its pass without
//! autodiff (the inputs of the target actor). Medians of 300 calls on one thread, S2 sizes,
//! batch 64, observations drawn uniformly (so about half the visibility flags are on). Each
//! critic pass is followed by its products alone: the same matrix products (shapes read off
//! `HcclCritic::forward` and its backward) as back-to-back `gemm` calls on buffers allocated
//! once, i.e. the floor a fused critic kernel could reach:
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
        let mut products = Products::of(pass, b, n, od, sd, &cfg);
        let us = median_us(300, |_| products.run());
        let mflop = products.flops() / 1e6;
        println!("| … its products alone ({mflop:.1} MFLOP, `gemm` on fixed buffers) | {us:.0} |");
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

/// The matrix products of one critic pass: `(batch, m, k, n, a transposed, b transposed)`
/// each, `C[m×n] = A·B` (`A` `[m×k]`, or `[k×m]` read transposed; likewise `B`).
struct Products {
    shapes: Vec<(usize, usize, usize, usize, bool, bool)>,
    a: Vec<f32>,
    b: Vec<f32>,
    c: Vec<f32>,
}

impl Products {
    fn of(
        pass: Pass,
        b: usize,
        n: usize,
        od: usize,
        sd: usize,
        cfg: &roundup_learn::config::TrainConfig,
    ) -> Self {
        let (r, a, hc, h, c) = (
            b * n,
            5,
            cfg.maddpg.critic_hidden,
            cfg.hidden,
            cfg.hccl.cognition_dim,
        );
        let an = a * n;
        // y = x·W for each layer, as (batch, rows, in, out).
        let mut layers = vec![
            (1, b, sd, hc),    // s·W_s, once per sample
            (1, r, an, hc),    // A_i·W_A
            (1, r, hc, hc),    // l2
            (n, b, od, h),     // o_j·W_o[j]
            (b, n, n, h),      // groups · projections
            (1, r, an + n, h), // [g a, g] · W
            (1, r, h, c),      // μ
            (1, r, h, c),      // log σ
            (1, r, hc + c, h), // Q head, layer 1
            (1, r, h, 1),      // Q head, layer 2
        ];
        if pass == Pass::Td {
            layers.extend([(1, r, c, h), (1, r, h, od + a)]); // the decoder
        }
        let mut shapes: Vec<_> = layers
            .iter()
            .map(|&(bt, m, k, o)| (bt, m, k, o, false, false))
            .collect();
        match pass {
            Pass::Target => {}
            Pass::Td => {
                for (i, &(bt, m, k, o)) in layers.iter().enumerate() {
                    // dW = xᵀ·dy (for the groups' product: the projections' gradient Gᵀ·dy),
                    // and dx = dy·Wᵀ where a gradient flows on (not into s, o or G).
                    shapes.push((bt, k, m, o, true, false));
                    if !matches!(i, 0 | 3 | 4) {
                        shapes.push((bt, m, o, k, false, true));
                    }
                }
            }
            Pass::Pg => {
                // Into the joint action only: the chains Q → e → A_i and Q → z^G → [g a].
                for i in [1, 2, 5, 6, 7, 8, 9] {
                    let (bt, m, k, o) = layers[i];
                    shapes.push((bt, m, o, k, false, true));
                }
            }
        }
        let big = shapes
            .iter()
            .map(|s| s.0 * s.1.max(s.2).max(s.3) * s.1.max(s.2).max(s.3))
            .max()
            .unwrap_or(0);
        let fill = |len: usize| {
            (0..len)
                .map(|i| ((i * 7919) % 1000) as f32 / 1000.0 - 0.5)
                .collect()
        };
        Self {
            shapes,
            a: fill(big),
            b: fill(big),
            c: vec![0.0; big],
        }
    }

    fn flops(&self) -> f64 {
        self.shapes
            .iter()
            .map(|&(bt, m, k, n, _, _)| 2.0 * (bt * m * k * n) as f64)
            .sum()
    }

    fn run(&mut self) {
        for &(bt, m, k, n, ta, tb) in &self.shapes {
            for i in 0..bt {
                let (ao, bo, co) = (i * m * k, i * k * n, i * m * n);
                // Row-major operands; a transposed one is read through swapped strides.
                let (a_rs, a_cs) = if ta { (1, m) } else { (k, 1) };
                let (b_rs, b_cs) = if tb { (1, k) } else { (n, 1) };
                roundup_learn::fused::matmul(
                    &mut self.c[co..],
                    n,
                    false,
                    &self.a[ao..],
                    (a_rs, a_cs),
                    &self.b[bo..],
                    (b_rs, b_cs),
                    (m, k, n),
                );
            }
        }
        std::hint::black_box(&self.c);
    }
}
