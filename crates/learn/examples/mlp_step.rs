//! Runs JAX anchor case a (MLP 40→128→128→5 Adam step, batch 256) in a loop, for profiling
//! (`perf record target/release/examples/mlp_step`). Prints the median µs.
fn main() {
    let iters: usize = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(2000);
    let d = roundup_learn::cpu_device();
    let us = roundup_learn::bench::mlp_step_us(256, iters, &d);
    println!("mlp step batch 256: {us:.0} µs (median of {iters})");
}
