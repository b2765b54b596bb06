//! `roundup render --run DIR --seed S --out DIR`: one greedy episode of a trained run, drawn
//! as the trajectory (PNG, SVG, GIF) and, for learners with a local cognition (HCCL), the
//! cognition heat maps of the paper's Figs. 8, 11 and 14: the cosine similarity
//! `S_ij = cos(μ^L_i, μ^L_j)` of the UAVs' local cognition means at chosen steps (spec A41).

use anyhow::{bail, Context, Result};
use clap::Args;
use plotters::prelude::*;
use roundup_env::record::EpisodeRecord;
use roundup_env::rng::{stream, Stream};
use roundup_env::RoundupEnv;
use roundup_learn::trainer::load_trained;
use std::path::PathBuf;

use roundup_render::{ensure_font, render_episode};

/// Arguments of `roundup render`.
#[derive(Args, Debug)]
pub struct RenderArgs {
    /// A run directory written by `roundup train`.
    #[arg(long)]
    pub run: PathBuf,
    /// Reset seed of the episode.
    #[arg(long, value_parser = crate::cmdline::parse_seed, default_value_t = 0)]
    pub seed: u64,
    /// Output directory.
    #[arg(long)]
    pub out: PathBuf,
    /// Steps of the cognition heat maps (1-based; steps past the episode's end are skipped).
    #[arg(long, value_delimiter = ',', default_value = "1,50,100,200")]
    pub steps: Vec<usize>,
}

/// Cosine similarity matrix `[N, N]` of the rows of `mu` `[N, d]`.
pub fn cosine_matrix(mu: &[f32], n: usize) -> Vec<f64> {
    let d = mu.len() / n.max(1);
    let row = |i: usize| &mu[i * d..(i + 1) * d];
    let norm = |v: &[f32]| v.iter().map(|&x| (x as f64).powi(2)).sum::<f64>().sqrt();
    let mut s = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..n {
            let dot: f64 = row(i)
                .iter()
                .zip(row(j))
                .map(|(&a, &b)| a as f64 * b as f64)
                .sum();
            s[i * n + j] = dot / (norm(row(i)) * norm(row(j))).max(1e-12);
        }
    }
    s
}

/// Blue (−1) – white (0) – red (+1).
fn diverging(v: f64) -> RGBColor {
    let v = v.clamp(-1.0, 1.0);
    let mix = |a: u8, b: u8, t: f64| (a as f64 + (b as f64 - a as f64) * t).round() as u8;
    if v >= 0.0 {
        RGBColor(255, mix(255, 40, v), mix(255, 40, v))
    } else {
        RGBColor(mix(255, 40, -v), mix(255, 90, -v), 255)
    }
}

/// The heat maps side by side, one per step, cells centred on integer UAV indices (1-based
/// ticks, UAV i's row from the top), each cell labelled with its value, and a colour bar of
/// the diverging scale from −1 to 1 at the right.
fn draw_heatmaps(path: &std::path::Path, maps: &[(usize, Vec<f64>)], n: usize) -> Result<()> {
    let fail = |e: &dyn std::fmt::Display| anyhow::anyhow!("drawing failed: {e}");
    ensure_font();
    let panel_w = 300u32;
    let bar_w = 100u32;
    let w = panel_w * maps.len().max(1) as u32 + bar_w;
    let root = BitMapBackend::new(path, (w, 340)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| fail(&e))?;
    let (maps_area, bar_area) = root.split_horizontally(w - bar_w);
    let panels = maps_area.split_evenly((1, maps.len().max(1)));
    let hi = n as f64 - 0.5;
    for (area, (step, s)) in panels.iter().zip(maps) {
        let mut chart = ChartBuilder::on(area)
            .caption(format!("step {step}"), ("sans-serif", 16))
            .margin(10)
            .x_label_area_size(34)
            .y_label_area_size(34)
            .build_cartesian_2d(-0.5..hi, -0.5..hi)
            .map_err(|e| fail(&e))?;
        // Ticks at the cell centres 0..n-1, labelled with 1-based UAV numbers; the y axis
        // counts from the top so that the matrix reads as printed.
        chart
            .configure_mesh()
            .disable_mesh()
            .x_labels(n)
            .y_labels(n)
            .x_label_formatter(&|x| format!("{}", x.round() as i64 + 1))
            .y_label_formatter(&|y| format!("{}", n as i64 - y.round() as i64))
            .x_desc("UAV j")
            .y_desc("UAV i")
            .label_style(("sans-serif", 11))
            .draw()
            .map_err(|e| fail(&e))?;
        chart
            .draw_series((0..n).flat_map(|i| {
                (0..n).map(move |j| {
                    let (x, y) = (j as f64, (n - 1 - i) as f64);
                    Rectangle::new(
                        [(x - 0.5, y - 0.5), (x + 0.5, y + 0.5)],
                        diverging(s[i * n + j]).filled(),
                    )
                })
            }))
            .map_err(|e| fail(&e))?;
        chart
            .draw_series((0..n).flat_map(|i| {
                (0..n).map(move |j| {
                    let (x, y) = (j as f64, (n - 1 - i) as f64);
                    Text::new(
                        format!("{:.2}", s[i * n + j]),
                        (x - 0.3, y + 0.15),
                        ("sans-serif", 10).into_font(),
                    )
                })
            }))
            .map_err(|e| fail(&e))?;
    }
    // The colour bar: cos similarity from -1 (bottom) to 1 (top).
    let mut bar = ChartBuilder::on(&bar_area)
        .caption("cos", ("sans-serif", 14))
        .margin_top(30)
        .margin_bottom(44)
        .margin_left(10)
        .margin_right(6)
        .right_y_label_area_size(40)
        .build_cartesian_2d(0.0..1.0, -1.0..1.0)
        .map_err(|e| fail(&e))?;
    bar.configure_mesh()
        .disable_mesh()
        .disable_x_axis()
        .y_labels(5)
        .y_label_formatter(&|v| format!("{v:.1}"))
        .label_style(("sans-serif", 11))
        .draw()
        .map_err(|e| fail(&e))?;
    let steps = 100;
    bar.draw_series((0..steps).map(|k| {
        let lo = -1.0 + 2.0 * k as f64 / steps as f64;
        let up = lo + 2.0 / steps as f64;
        Rectangle::new([(0.0, lo), (1.0, up)], diverging(0.5 * (lo + up)).filled())
    }))
    .map_err(|e| fail(&e))?;
    root.present().map_err(|e| fail(&e))?;
    Ok(())
}

/// `roundup render`.
pub fn run(a: &RenderArgs) -> Result<()> {
    if a.steps.contains(&0) {
        bail!("--steps are 1-based step numbers (got 0)");
    }
    let (cfg, scenario, learner, targets) = load_trained(&a.run, &roundup_learn::cpu_device())
        .with_context(|| format!("loading {}", a.run.display()))?;
    let mut env = RoundupEnv::new(scenario)?;
    env.reset(a.seed)?;
    let n = env.n_uavs();
    let mut rec = EpisodeRecord::start(&env);
    let mut rng = stream(a.seed, Stream::Policy);
    let mut actions = vec![0u8; n];
    let mut maps: Vec<(usize, Vec<f64>)> = vec![];
    loop {
        // Cognition at the observation the UAVs act on at step t (1-based).
        let step = env.t() + 1;
        if a.steps.contains(&step) {
            if let Some(mu) = learner.local_cognition(env.obs(), env.comm()) {
                maps.push((step, cosine_matrix(&mu, n)));
            }
        }
        if env.t() % cfg.action_repeat.max(1) == 0 {
            learner.act(env.obs(), env.comm(), 0.0, &mut rng, &mut actions);
        }
        let out = match &targets {
            Some(t) => {
                let no_comm = vec![0u8; env.n_targets() * env.n_targets()];
                let mut ta = vec![0u8; env.n_targets()];
                t.act(env.target_obs(), &no_comm, 0.0, &mut rng, &mut ta);
                env.step_with_targets(&actions, &ta)?
            }
            None => env.step(&actions)?,
        };
        rec.push(&env);
        if out.done() {
            break;
        }
    }
    let title = format!("{} · {} · seed {}", cfg.algo.name(), rec.scenario, a.seed);
    let mut written = render_episode(&rec, &a.out, &title)?;
    if !maps.is_empty() {
        let png = a.out.join("cognition.png");
        crate::output::write_figure(&png, |p| draw_heatmaps(p, &maps, n))?;
        let json = a.out.join("cognition.json");
        let v = serde_json::json!({
            "run": a.run, "seed": a.seed, "measure": "cosine similarity of local cognition means",
            "maps": maps.iter().map(|(s, m)| serde_json::json!({"step": s, "n": n, "similarity": m})).collect::<Vec<_>>(),
        });
        crate::output::write_file(&json, serde_json::to_string_pretty(&v)?)?;
        written.extend([png, json]);
    }
    outln!(
        "episode: {} steps, {}",
        rec.steps(),
        if rec.success { "success" } else { "no success" }
    );
    for p in written {
        outln!("wrote {}", p.display());
    }
    Ok(())
}
