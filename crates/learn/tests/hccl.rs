//! HCCL's components: the per-agent Bi-LSTM equals burn's on the explicit pairs, masks and
//! shapes, decentralised execution, and the gradient routing of every loss (spec §4.4).

use burn::module::Module;
use burn::nn::BiLstmConfig;
use burn::optim::GradientsParams;
use burn::prelude::*;
use burn::tensor::TensorData;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use roundup_env::registry::roundup_scenario;
use roundup_env::rng::{stream, Stream};
use roundup_env::RoundupEnv;
use roundup_learn::hccl::{
    pair_bilstm, pair_bilstm_composed, pred_inputs, CommFlags, Hccl, HcclActor,
};
use roundup_learn::replay::{ReplayBuffer, TransitionRef};
use roundup_learn::{cpu_device, Algo, TrainConfig};

fn values(rng: &mut ChaCha8Rng, len: usize) -> Vec<f32> {
    (0..len)
        .map(|_| roundup_env::rng::normal(rng) as f32)
        .collect()
}

/// The explicit pair sequences `[h_i; c_ij h_j]`, j ≠ i, `[B·N, N−1, 2H]`: the input burn's
/// `BiLstm` gets in the reference computations.
fn explicit_pairs(hv: &[f32], links: &[f32], [b, n, h]: [usize; 3], d: &Device) -> Tensor<3> {
    let mut pairs = vec![];
    for bi in 0..b {
        for i in 0..n {
            for (s, j) in (0..n).filter(|&j| j != i).enumerate() {
                let c = links[(bi * n + i) * (n - 1) + s];
                pairs.extend_from_slice(&hv[(bi * n + i) * h..(bi * n + i + 1) * h]);
                pairs.extend(
                    hv[(bi * n + j) * h..(bi * n + j + 1) * h]
                        .iter()
                        .map(|x| x * c),
                );
            }
        }
    }
    Tensor::<3>::from_data(TensorData::new(pairs, [b * n, n - 1, 2 * h]), d)
}

#[test]
fn per_agent_projection_bilstm_equals_burns_bilstm_on_the_pairs() {
    let d = cpu_device();
    let (b, n, h, l) = (3, 5, 8, 6);
    let lstm = BiLstmConfig::new(2 * h, l, true).init(&d);
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let hv = values(&mut rng, b * n * h);
    let links: Vec<f32> = (0..b * n * (n - 1))
        .map(|k| (k % 3 != 0) as u8 as f32)
        .collect();
    let explicit = explicit_pairs(&hv, &links, [b, n, h], &d);
    let (want, _) = lstm.forward(explicit, None);
    let got = pair_bilstm(
        &lstm,
        Tensor::<3>::from_data(TensorData::new(hv, [b, n, h]), &d),
        Tensor::<3>::from_data(TensorData::new(links, [b, n, n - 1]), &d),
    );
    assert_eq!(got.dims(), [b * n, n - 1, 2 * l]);
    let (g, w): (Vec<f32>, Vec<f32>) = (
        roundup_learn::nn::to_vec(got),
        roundup_learn::nn::to_vec(want),
    );
    let max = g
        .iter()
        .zip(&w)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    assert!(max < 1e-5, "max |Δ| = {max}");
}

/// The fused kernel (flex) and the composition of burn ops give the same outputs and the same
/// gradients for the input and every LSTM weight; the weight gradients also match burn's own
/// `BiLstm` on the explicit pairs.
#[test]
fn fused_bilstm_gradients_equal_burns_bilstm_and_the_composed_ops() {
    use burn::module::Module;
    use burn::optim::GradientsParams;
    let d = cpu_device();
    assert!(
        roundup_learn::fused::supported(&d),
        "the default device runs the kernel"
    );
    let (b, n, h, l) = (2, 4, 5, 3);
    let lstm = BiLstmConfig::new(2 * h, l, true).init(&d);
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let hv = values(&mut rng, b * n * h);
    let links: Vec<f32> = (0..b * n * (n - 1))
        .map(|k| (k % 4 != 1) as u8 as f32)
        .collect();
    let probe = values(&mut rng, b * n * (n - 1) * 2 * l);
    let probe_t =
        || Tensor::<3>::from_data(TensorData::new(probe.clone(), [b * n, n - 1, 2 * l]), &d);
    let input =
        || Tensor::<3>::from_data(TensorData::new(hv.clone(), [b, n, h]), &d).require_grad();
    let link_t = || Tensor::<3>::from_data(TensorData::new(links.clone(), [b, n, n - 1]), &d);
    // Gradients of Σ probe·out for the three implementations.
    let run = |fused: bool| {
        let x = input();
        let out = if fused {
            pair_bilstm(&lstm, x.clone(), link_t())
        } else {
            pair_bilstm_composed(&lstm, x.clone(), link_t())
        };
        let grads = (out.clone() * probe_t()).sum().backward();
        let dx = roundup_learn::nn::to_vec(x.grad(&grads).expect("input grad"));
        let gp = GradientsParams::from_grads(grads, &lstm);
        (roundup_learn::nn::to_vec(out), dx, gp)
    };
    let (out_f, dx_f, gp_f) = run(true);
    let (out_c, dx_c, gp_c) = run(false);
    let explicit = explicit_pairs(&hv, &links, [b, n, h], &d);
    let (want, _) = lstm.forward(explicit, None);
    let gp_burn = GradientsParams::from_grads((want * probe_t()).sum().backward(), &lstm);
    let close = |a: &[f32], b: &[f32], what: &str| {
        assert_eq!(a.len(), b.len(), "{what}");
        let max = a
            .iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0f32, f32::max);
        assert!(max < 1e-5, "{what}: max |Δ| = {max}");
    };
    close(&out_f, &out_c, "outputs");
    close(&dx_f, &dx_c, "input gradient");
    // Every weight's gradient from the three, compared per parameter.
    struct Compare<'a> {
        grads: [&'a GradientsParams; 3],
        seen: usize,
    }
    impl burn::module::ModuleVisitor for Compare<'_> {
        fn visit_float<const D: usize>(&mut self, p: &burn::module::Param<Tensor<D>>) {
            let [f, c, w] = self.grads.map(|g| {
                roundup_learn::nn::to_vec(
                    g.get::<D>(p.id)
                        .expect("every LSTM weight gets a gradient")
                        .reshape([-1]),
                )
            });
            let max = |a: &[f32], b: &[f32]| {
                a.iter()
                    .zip(b)
                    .map(|(x, y)| (x - y).abs())
                    .fold(0.0f32, f32::max)
            };
            assert!(max(&f, &c) < 1e-5, "weight gradient vs composed");
            assert!(max(&f, &w) < 1e-5, "weight gradient vs burn's BiLstm");
            assert!(f.iter().any(|v| v.abs() > 1e-6), "gradient not all zero");
            self.seen += 1;
        }
    }
    let mut cmp = Compare {
        grads: [&gp_f, &gp_c, &gp_burn],
        seen: 0,
    };
    lstm.visit(&mut cmp);
    assert!(cmp.seen >= 16, "{} parameters", cmp.seen);
}

fn env_and_learner(cfg: &TrainConfig) -> (RoundupEnv, Hccl) {
    let mut scenario = roundup_scenario("s2-simple-v0").unwrap();
    scenario.max_steps = 40;
    let mut env = RoundupEnv::new(scenario).unwrap();
    env.reset(3).unwrap();
    let learner = Hccl::new(cfg, &env, &cpu_device(), stream(5, Stream::Policy));
    (env, learner)
}

fn hccl_cfg() -> TrainConfig {
    TrainConfig {
        algo: Algo::Hccl,
        ..Default::default()
    }
}

/// A state where some UAV has a comm neighbour and some UAV out of its range.
fn find_mixed_state(env: &mut RoundupEnv) -> (usize, usize, usize) {
    let n = env.n_uavs();
    let mut rng = stream(11, Stream::Policy);
    let mut actions = vec![0u8; n];
    for seed in 0..50 {
        env.reset(seed).unwrap();
        for _ in 0..30 {
            let c = env.comm();
            for i in 0..n {
                let near = (0..n).find(|&j| j != i && c[i * n + j] == 1);
                let far = (0..n).find(|&j| j != i && c[i * n + j] == 0);
                if let (Some(nb), Some(f)) = (near, far) {
                    return (i, nb, f);
                }
            }
            env.random_actions(&mut rng, &mut actions);
            env.step(&actions).unwrap();
        }
    }
    panic!("no state with both a neighbour and a non-neighbour");
}

#[test]
fn a_uavs_action_depends_only_on_itself_and_its_comm_neighbours() {
    let (mut env, learner) = env_and_learner(&hccl_cfg());
    let (i, neighbour, far) = find_mixed_state(&mut env);
    let (n, od) = (env.n_uavs(), env.obs_dim());
    let obs = env.obs().to_vec();
    let comm = env.comm().to_vec();
    let row = |l: &[f32]| l[i * 5..(i + 1) * 5].to_vec();
    let base_det = row(&learner.policy_logits(&obs, &comm, None));
    let base_sto =
        row(&learner.policy_logits(&obs, &comm, Some(&mut ChaCha8Rng::seed_from_u64(7))));
    // Scramble the observation of a UAV out of i's range: i's logits do not move.
    let mut scrambled = obs.clone();
    for (x, v) in scrambled[far * od..(far + 1) * od]
        .iter_mut()
        .zip(values(&mut ChaCha8Rng::seed_from_u64(9), od))
    {
        *x = v;
    }
    assert_eq!(
        row(&learner.policy_logits(&scrambled, &comm, None)),
        base_det
    );
    assert_eq!(
        row(&learner.policy_logits(&scrambled, &comm, Some(&mut ChaCha8Rng::seed_from_u64(7)))),
        base_sto,
        "the same noise, a far UAV scrambled"
    );
    // Scrambling a neighbour does move them (so the check above can fail).
    let mut near = obs.clone();
    for x in &mut near[neighbour * od..(neighbour + 1) * od] {
        *x += 0.5;
    }
    assert_ne!(row(&learner.policy_logits(&near, &comm, None)), base_det);
    assert_eq!(obs.len(), n * od);
}

#[test]
fn links_and_soft_weights_respect_the_comm_mask() {
    let d = cpu_device();
    let cfg = hccl_cfg();
    let (n, od, k, b) = (6, 47, 2, 4);
    let actor = HcclActor::new(&cfg, n, od, k, roundup_env::N_ACTIONS, &d);
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let x = Tensor::<2>::from_data(
        TensorData::new(values(&mut rng, b * n * (od + n)), [b * n, od + n]),
        &d,
    );
    let mut comm = vec![0f32; b * n * n];
    for bi in 0..b {
        for i in 0..n {
            for j in 0..n {
                if i != j && (i + j + bi) % 3 == 0 {
                    comm[(bi * n + i) * n + j] = 1.0;
                }
            }
        }
    }
    let comm_t = Tensor::<3>::from_data(TensorData::new(comm.clone(), [b, n, n]), &d);
    let preds = Tensor::<2>::zeros([b * n, 5 * k], &d);
    for (hard, soft, renormalise) in [
        (true, true, false),
        (false, true, false),
        (true, false, false),
        (true, true, true),
    ] {
        let flags = CommFlags {
            hard,
            soft,
            renormalise,
        };
        let out = actor.forward(x.clone(), comm_t.clone(), preds.clone(), None, flags);
        assert_eq!(out.logits.dims(), [b * n, 5]);
        assert_eq!(out.mu.dims(), [b * n, cfg.hccl.cognition_dim]);
        assert_eq!(actor.reconstruct(out.cog.clone()).dims(), [b * n, od]);
        let links = roundup_learn::nn::to_vec(out.links);
        let soft = roundup_learn::nn::to_vec(out.soft);
        for bi in 0..b {
            for i in 0..n {
                let mut total = 0.0;
                let mut any = false;
                for (s, j) in (0..n).filter(|&j| j != i).enumerate() {
                    let r = (bi * n + i) * (n - 1) + s;
                    let c = comm[(bi * n + i) * n + j];
                    assert!(links[r] == 0.0 || links[r] == 1.0, "hard links are 0/1");
                    if c == 0.0 {
                        assert_eq!(links[r], 0.0, "no link without comm");
                        assert_eq!(soft[r], 0.0, "no weight without comm");
                    }
                    any |= c == 1.0;
                    total += soft[r];
                }
                if any && flags.soft {
                    assert!((total - 1.0).abs() < 1e-5, "soft weights sum to 1: {total}");
                }
                if !flags.hard {
                    for (s, j) in (0..n).filter(|&j| j != i).enumerate() {
                        assert_eq!(
                            links[(bi * n + i) * (n - 1) + s],
                            comm[(bi * n + i) * n + j]
                        );
                    }
                }
            }
        }
    }
}

#[test]
fn predictor_inputs_follow_the_observation_layout() {
    let (mut env, _) = env_and_learner(&hccl_cfg());
    let (i, _, _) = find_mixed_state(&mut env);
    let (n, k, od) = (env.n_uavs(), env.n_targets(), env.obs_dim());
    let p = pred_inputs(env.obs(), od, n, k);
    let cfg = env.config().clone();
    let vis = env.visible();
    for j in 0..k {
        assert_eq!(p.target_mask[i * k + j], vis[i * k + j] as f32);
        if vis[i * k + j] == 1 {
            let rel = (env.target_pos()[j][0] - env.uav_pos()[i][0]) / cfg.uav.detection_range;
            assert!((p.target_nodes[(i * k + j) * 4] as f64 - rel).abs() < 1e-5);
        }
    }
    // Other UAVs' nodes carry their absolute velocity / vmax.
    let c = env.comm();
    for (s, j) in (0..n).filter(|&j| j != i).enumerate() {
        let node = &p.uav_nodes[(i * n + s + 1) * 4..(i * n + s + 2) * 4];
        if c[i * n + j] == 1 {
            let v = env.uav_vel()[j][0] / cfg.uav.max_speed;
            assert!((node[2] as f64 - v).abs() < 1e-5, "{} vs {v}", node[2]);
        } else {
            assert_eq!(node, &[0.0; 4]);
        }
    }
}

fn small_batch(env: &mut RoundupEnv, size: usize) -> roundup_learn::replay::Batch {
    let (n, od, sd) = (env.n_uavs(), env.obs_dim(), env.state_dim());
    let mut rb = ReplayBuffer::new(200, n, od, sd);
    let mut rng = stream(4, Stream::Policy);
    let mut actions = vec![0u8; n];
    env.reset(1).unwrap();
    for _ in 0..40 {
        let (o, s, c) = (
            env.obs().to_vec(),
            env.state().to_vec(),
            env.comm().to_vec(),
        );
        env.random_actions(&mut rng, &mut actions);
        let out = env.step(&actions).unwrap();
        rb.push(&TransitionRef {
            obs: &o,
            state: &s,
            comm: &c,
            actions: &actions,
            rewards: env.rewards(),
            next_obs: env.obs(),
            next_state: env.state(),
            next_comm: env.comm(),
            discount: if out.terminal { 0.0 } else { 0.9 },
        });
        if out.done() {
            env.reset(2).unwrap();
        }
    }
    let mut batch = roundup_learn::replay::Batch::default();
    rb.sample_into(&mut rng, size, &mut batch);
    batch
}

#[test]
fn each_loss_moves_only_the_parameters_the_spec_names() {
    let (mut env, mut learner) = env_and_learner(&hccl_cfg());
    let batch = small_batch(&mut env, 16);
    // burn frees the graph on backward, so each term gets a fresh forward pass.
    let mut grads_of = |pick: fn(roundup_learn::hccl::LossTerms) -> Tensor<1>| {
        let mut g = pick(learner.loss_terms(&batch)).backward();
        let nets = learner.nets();
        (
            GradientsParams::from_module(&mut g, &nets.actor).len(),
            GradientsParams::from_module(&mut g, &nets.critic).len(),
            GradientsParams::from_module(&mut g, &nets.predictor).len(),
        )
    };
    let (a, c, p) = grads_of(|t| t.scd);
    assert!(
        a > 0 && c == 0 && p == 0,
        "SCD moves the actor only: {a} {c} {p}"
    );
    let (a, c, p) = grads_of(|t| t.tcd);
    assert!(
        a > 0 && c == 0 && p == 0,
        "TCD moves the actor only: {a} {c} {p}"
    );
    let (a, c, p) = grads_of(|t| t.recon_local);
    assert!(
        a > 0 && c == 0 && p == 0,
        "local reconstruction: {a} {c} {p}"
    );
    let (a, c, p) = grads_of(|t| t.prior_local);
    assert!(a > 0 && c == 0 && p == 0, "local prior: {a} {c} {p}");
    let (a, c, p) = grads_of(|t| t.prior_global);
    assert!(a == 0 && c > 0 && p == 0, "global prior: {a} {c} {p}");
    let (a, c, p) = grads_of(|t| t.gcd);
    assert!(
        a == 0 && c > 0 && p == 0,
        "GCD moves the critic only: {a} {c} {p}"
    );
    let (a, c, p) = grads_of(|t| t.td);
    assert!(
        a == 0 && c > 0 && p == 0,
        "TD moves the critic only: {a} {c} {p}"
    );
    let (a, c, p) = grads_of(|t| t.recon_global);
    assert!(
        a == 0 && c > 0 && p == 0,
        "global reconstruction: {a} {c} {p}"
    );
    let (a, _, p) = grads_of(|t| t.pg);
    assert!(
        a > 0 && p == 0,
        "the policy gradient reaches the actor, not φ: {a} {p}"
    );
    let (a, c, p) = grads_of(|t| t.pred.expect("opponent reasoning is on"));
    assert!(
        a == 0 && c == 0 && p > 0,
        "the predictor's loss moves φ only: {a} {c} {p}"
    );
}

#[test]
fn without_opponent_reasoning_there_is_no_predictor_loss() {
    let mut cfg = hccl_cfg();
    cfg.hccl.opponent_reasoning = false;
    let (mut env, mut learner) = env_and_learner(&cfg);
    let batch = small_batch(&mut env, 8);
    assert!(learner.loss_terms(&batch).pred.is_none());
    let m = learner.update(&batch);
    assert!(m.get("losses/pred").is_none());
    for name in [
        "losses/td",
        "losses/actor",
        "losses/scd",
        "losses/tcd",
        "losses/gcd",
    ] {
        let v = m.get(name).unwrap_or_else(|| panic!("{name} missing"));
        assert!(v.is_finite(), "{name} = {v}");
    }
}

#[test]
fn an_update_logs_every_diagnostic_and_stays_finite() {
    for assignment in [
        roundup_learn::Assignment::Cognition,
        roundup_learn::Assignment::Nearest,
    ] {
        let mut cfg = hccl_cfg();
        cfg.hccl.assignment = assignment;
        let (mut env, mut learner) = env_and_learner(&cfg);
        let batch = small_batch(&mut env, 16);
        let m = learner.update(&batch);
        for name in [
            "losses/td",
            "losses/actor",
            "losses/scd",
            "losses/tcd",
            "losses/gcd",
            "losses/recon_local",
            "losses/recon_global",
            "losses/pred",
            "losses/prior_local",
            "losses/prior_global",
            "diag/intrinsic",
            "diag/cognition_spread",
            "diag/sigma_local",
            "diag/sigma_global",
            "diag/group_size_min",
            "diag/group_size_max",
        ] {
            let v = m.get(name).unwrap_or_else(|| panic!("{name} missing"));
            assert!(v.is_finite(), "{name} = {v}");
        }
        if assignment == roundup_learn::Assignment::Cognition {
            // Two active targets, six UAVs: balanced groups of three.
            assert_eq!(m.get("diag/group_size_min"), Some(3.0));
            assert_eq!(m.get("diag/group_size_max"), Some(3.0));
        }
        let _ = learner.nets().actor.clone().num_params();
    }
}

/// Regression: with an attention switched off, its parameters were left trainable; the
/// optimiser re-created them as autodiff leaves on every update that no backward consumed,
/// and burn's graph cleaner made each update slower (8× after ~75 episodes with the hard
/// attention off). They are frozen now, also after a checkpoint is reloaded.
#[test]
fn switched_off_attention_is_frozen_so_the_autodiff_graph_does_not_grow() {
    struct Trainable(usize, usize);
    impl burn::module::ModuleVisitor for Trainable {
        fn visit_float<const D: usize>(&mut self, p: &burn::module::Param<Tensor<D>>) {
            self.0 += 1;
            self.1 += p.val().is_require_grad() as usize;
        }
    }
    let count = |l: &Hccl| {
        let mut t = Trainable(0, 0);
        burn::module::Module::visit(&l.nets().actor, &mut t);
        (t.0, t.1)
    };
    let (_, full) = env_and_learner(&hccl_cfg());
    let (all, trainable_full) = count(&full);
    assert_eq!(
        all, trainable_full,
        "everything trains with both attentions on"
    );
    for (hard, soft) in [(false, true), (true, false), (false, false)] {
        let mut cfg = hccl_cfg();
        cfg.hccl.hard_attention = hard;
        cfg.hccl.soft_attention = soft;
        let (mut env, mut l) = env_and_learner(&cfg);
        let (_, before) = count(&l);
        assert!(
            before < all,
            "hard {hard} soft {soft}: switched-off parts frozen"
        );
        let batch = small_batch(&mut env, 8);
        l.update(&batch);
        assert_eq!(count(&l).1, before, "an update keeps them frozen");
        let dir = std::env::temp_dir().join(format!("roundup_frozen_{hard}_{soft}"));
        std::fs::create_dir_all(&dir).unwrap();
        roundup_learn::learner::Learner::save_checkpoint(&l, &dir).unwrap();
        let (_, mut reloaded) = env_and_learner(&cfg);
        roundup_learn::learner::Learner::load_checkpoint(&mut reloaded, &dir).unwrap();
        assert_eq!(count(&reloaded).1, before, "and so does a reload");
        let _ = std::fs::remove_dir_all(&dir);
    }
}

/// Regression (issue 9, part 5): a target rounded up at this step stops dead, so the
/// predictor's error on it, and the R_in penalty of the UAVs that captured it, came from the
/// capture itself. Labels count only for targets still active in the next state.
#[test]
fn predictor_labels_skip_a_target_rounded_up_at_this_step() {
    let (n, k) = (3, 2);
    let sd = 4 * n + 5 * k + 1;
    let mut next = vec![0.5f32; 2 * sd];
    // Sample 0: both targets active; sample 1: target 1 rounded up (active flag 0).
    for b in 0..2 {
        next[b * sd + 4 * n] = 1.0;
        next[b * sd + 4 * n + 5] = if b == 0 { 1.0 } else { 0.0 };
    }
    let alive = roundup_learn::hccl::labels_alive(&next, sd, n, k);
    assert_eq!(alive.len(), 2 * n * k);
    assert!(alive[..n * k].iter().all(|&a| a == 1.0));
    for i in 0..n {
        assert_eq!(
            &alive[(n + i) * k..(n + i + 1) * k],
            &[1.0, 0.0],
            "UAV row {i}"
        );
    }
}

/// The per-term gradient norms (issue 9, part 5) are a diagnostic: a learner that logs them
/// updates exactly as one that does not.
#[test]
fn actor_term_gradient_norms_are_logged_without_changing_the_updates() {
    let mut with = hccl_cfg();
    with.hccl.grad_terms_every = 2;
    let (mut env, mut probed) = env_and_learner(&with);
    let (_, mut plain) = env_and_learner(&hccl_cfg());
    let batch = small_batch(&mut env, 16);
    for i in 0..3 {
        let (mp, m) = (probed.update(&batch), plain.update(&batch));
        for term in ["pg", "scd", "tcd", "rec", "prior"] {
            let name = format!("diag/grad_actor_{term}");
            let v = mp
                .get(&name)
                .unwrap_or_else(|| panic!("{name} missing at update {i}"));
            assert!(v.is_finite() && v >= 0.0, "{name} = {v}");
            assert!(m.get(&name).is_none(), "{name} logged while off");
        }
        assert!(mp.get("diag/grad_actor_pg").unwrap() > 0.0);
    }
    env.reset(7).unwrap();
    let (obs, comm) = (env.obs().to_vec(), env.comm().to_vec());
    let lp = probed.policy_logits(&obs, &comm, None);
    let l = plain.policy_logits(&obs, &comm, None);
    assert_eq!(lp, l, "the probed learner's weights moved differently");
}

/// Issue 36, item 4: the speed work must not change what HCCL learns. Eight updates from fixed
/// seeds (the learner of [`env_and_learner`], the batch of [`small_batch`]) give the losses and
/// gradient norms recorded in `tests/data/hccl_updates.json`, to a relative 1e-3: float
/// rounding passes (a kernel that sums in another order), a changed computation does not. The
/// file was recorded on 2026-12-24 by a build whose short training runs match those of the
/// builds since fbbf20d bit for bit (docs/hccl.md, "Performance"); the speed work before that
/// (the fused LSTM kernels) was checked against burn's ops to float tolerance, not recorded.
/// The fused predictor kernel passed it as recorded; it was recorded again for the change
/// that draws the cognition noise ε two samples per Box–Muller pair (other random draws,
/// so other updates; `hccl::normal_noise`).
/// `ROUNDUP_BLESS=1 cargo test --test hccl hccl_updates_give_the_recorded_losses` rewrites it,
/// for a change that is meant to change the updates.
#[test]
fn hccl_updates_give_the_recorded_losses() {
    const NAMES: [&str; 12] = [
        "losses/pred",
        "losses/td",
        "losses/gcd",
        "losses/recon_global",
        "losses/prior_global",
        "losses/actor",
        "losses/scd",
        "losses/tcd",
        "losses/recon_local",
        "losses/prior_local",
        "diag/grad_norm",
        "diag/actor_grad_norm",
    ];
    let path = format!(
        "{}/tests/data/hccl_updates.json",
        env!("CARGO_MANIFEST_DIR")
    );
    let (mut env, mut learner) = env_and_learner(&hccl_cfg());
    let batch = small_batch(&mut env, 16);
    let got: Vec<Vec<f64>> = (0..8)
        .map(|_| {
            let m = learner.update(&batch);
            NAMES
                .iter()
                .map(|n| m.get(n).unwrap_or_else(|| panic!("{n} missing")))
                .collect()
        })
        .collect();
    if std::env::var_os("ROUNDUP_BLESS").is_some() {
        let json = serde_json::json!({ "names": NAMES, "updates": got });
        std::fs::write(&path, serde_json::to_string_pretty(&json).unwrap() + "\n").unwrap();
        return;
    }
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    let want: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(
        want["names"],
        serde_json::json!(NAMES),
        "{path}: other metrics"
    );
    let want: Vec<Vec<f64>> = serde_json::from_value(want["updates"].clone()).unwrap();
    assert_eq!(want.len(), got.len(), "{path}: another number of updates");
    for (u, (w, g)) in want.iter().zip(&got).enumerate() {
        for ((name, &w), &g) in NAMES.iter().zip(w).zip(g) {
            assert!(
                (g - w).abs() <= 1e-3 * w.abs().max(g.abs()) + 1e-6,
                "update {u}, {name}: {g} against the recorded {w}"
            );
        }
    }
    // Not a constant: the updates move the networks, so the losses move too.
    assert!(got[0][1] != got[7][1] && got[0][5] != got[7][5]);
}
