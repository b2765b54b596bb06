//! What one burn-flex op costs at the sizes of an HCCL update (issue 36): the fixed cost of a
//! tiny op with and without autodiff, an element-wise op on a layer's activations, and what
//! a bias and a ReLU add to a layer's GEMM. Medians over many repetitions on one thread:
//!
//! ```sh
//! cargo run --release -p roundup-learn --example op_cost
//! ```
//!
//! docs/hccl.md ("Performance") reads the figures: they decide which fusions can pay.

use burn::module::Module;
use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::relu;
use roundup_learn::bench::{median, median_us};
use std::time::Instant;

fn main() {
    let d = roundup_learn::cpu_device();
    println!("| tensor | op forward, autodiff | its backward | op forward, no autodiff |");
    println!("|---|---|---|---|");
    // A chain of 100 × (scale, add): 200 ops, each recorded by autodiff.
    for (r, c) in [(1usize, 1usize), (384, 5), (384, 64)] {
        let x = Tensor::<2>::random([r, c], burn::tensor::Distribution::Default, &d).require_grad();
        let chain = |x: Tensor<2>| {
            let mut y = x.clone();
            for _ in 0..100 {
                y = y.mul_scalar(1.0001) + x.clone();
            }
            y
        };
        let (mut fwd, mut bwd) = (vec![], vec![]);
        for _ in 0..300 {
            let t = Instant::now();
            let y = chain(x.clone());
            fwd.push(t.elapsed().as_secs_f64() * 1e6 / 200.0);
            let t = Instant::now();
            std::hint::black_box(y.sum().backward());
            bwd.push(t.elapsed().as_secs_f64() * 1e6 / 200.0);
        }
        let xi = x.clone().inner();
        let plain = median_us(300, |_| {
            std::hint::black_box(chain(xi.clone()));
        }) / 200.0;
        println!(
            "| [{r}, {c}] | {:.2} µs | {:.2} µs | {plain:.2} µs |",
            median(fwd),
            median(bwd)
        );
    }
    // One hidden layer of the agent networks: [B·N = 384, 64] · [64, 64].
    let lin: Linear = LinearConfig::new(64, 64).init(&d);
    let x = Tensor::<2>::random([384, 64], burn::tensor::Distribution::Default, &d).require_grad();
    let w = lin.weight.val();
    let layer = median_us(2000, |_| {
        std::hint::black_box(relu(lin.forward(x.clone())).sum().backward());
    });
    let gemm = median_us(2000, |_| {
        std::hint::black_box(x.clone().matmul(w.clone()).sum().backward());
    });
    let (li, xi) = (lin.valid(), x.clone().inner());
    let wi = li.weight.val();
    let layer_fwd = median_us(2000, |_| {
        std::hint::black_box(relu(li.forward(xi.clone())));
    });
    let gemm_fwd = median_us(2000, |_| {
        std::hint::black_box(xi.clone().matmul(wi.clone()));
    });
    println!();
    println!("| [384, 64] · [64, 64] | relu(x·W + b) | x·W alone |");
    println!("|---|---|---|");
    println!("| forward + backward (autodiff) | {layer:.1} µs | {gemm:.1} µs |");
    println!("| forward, no autodiff | {layer_fwd:.1} µs | {gemm_fwd:.1} µs |");
}
