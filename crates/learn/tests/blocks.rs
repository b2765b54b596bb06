//! Building blocks and learner invariants.

use burn::prelude::*;
use burn::tensor::TensorData;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use roundup_learn::nn::{
    flat_params, gaussian_kl, gumbel_softmax_st, soft_update, tanh_via_sigmoid, tensor2, to_vec,
    xavier_init, Mlp,
};
use roundup_learn::q_learning::{QLearner, QMixer};
use roundup_learn::replay::Batch;
use roundup_learn::{Algo, TrainConfig};

fn device() -> Device {
    Device::flex().autodiff()
}

#[test]
fn soft_update_moves_parameters_by_exactly_tau() {
    let d = device();
    let a = xavier_init(Mlp::new(&[3, 4, 2], &d), ChaCha8Rng::seed_from_u64(1));
    let b = xavier_init(Mlp::new(&[3, 4, 2], &d), ChaCha8Rng::seed_from_u64(2));
    let before: Vec<Vec<f32>> = flat_params(&a).into_iter().map(to_vec).collect();
    let online: Vec<Vec<f32>> = flat_params(&b).into_iter().map(to_vec).collect();
    let moved = soft_update(a, &b, 0.25);
    let after: Vec<Vec<f32>> = flat_params(&moved).into_iter().map(to_vec).collect();
    for ((x0, x1), y) in before.iter().zip(&after).zip(&online) {
        for ((p0, p1), q) in x0.iter().zip(x1).zip(y) {
            assert!((p1 - (0.75 * p0 + 0.25 * q)).abs() < 1e-6);
        }
    }
}

/// The one-pass polyak update computes what burn's tensor ops `t·(1 − τ) + s·τ` computed
/// before it, bit for bit, and leaves the target untracked on its own device.
#[test]
fn soft_update_equals_the_tensor_op_formula_bit_for_bit() {
    let d = device();
    let a = xavier_init(Mlp::new(&[7, 33, 5], &d), ChaCha8Rng::seed_from_u64(3));
    let b = xavier_init(Mlp::new(&[7, 33, 5], &d), ChaCha8Rng::seed_from_u64(4));
    for tau in [0.01, 0.25, 1.0] {
        let expected: Vec<Vec<u32>> = flat_params(&a)
            .into_iter()
            .zip(flat_params(&b))
            .map(|(t, s)| {
                to_vec(t.mul_scalar(1.0 - tau).add(s.mul_scalar(tau)))
                    .into_iter()
                    .map(f32::to_bits)
                    .collect()
            })
            .collect();
        let moved = soft_update(a.clone(), &b, tau);
        let got: Vec<Vec<u32>> = flat_params(&moved)
            .into_iter()
            .map(|t| {
                assert!(!t.is_require_grad() && t.is_autodiff());
                to_vec(t).into_iter().map(f32::to_bits).collect()
            })
            .collect();
        assert_eq!(got, expected, "tau {tau}");
    }
    // A target kept on the inner device stays there.
    let inner = soft_update(a.clone().valid(), &b, 0.5);
    assert!(flat_params(&inner).iter().all(|t| !t.is_autodiff()));
}

#[test]
fn tanh_via_sigmoid_matches_burns_tanh_in_value_and_gradient() {
    let d = device();
    let xs: Vec<f32> = (-400..=400).map(|i| i as f32 * 0.05).collect();
    let n = xs.len();
    let x = || Tensor::<1>::from_data(TensorData::new(xs.clone(), [n]), &d).require_grad();
    let (a, b) = (x(), x());
    let ya = burn::tensor::activation::tanh(a.clone());
    let yb = tanh_via_sigmoid(b.clone());
    for (u, v) in to_vec(ya.clone()).iter().zip(to_vec(yb.clone())) {
        assert!((u - v).abs() < 1e-6, "tanh {u} against {v}");
    }
    // Weighted sums, so that each element's gradient is checked, not only their total.
    let w = Tensor::<1>::from_data(
        TensorData::new(xs.iter().map(|v| v.cos()).collect::<Vec<f32>>(), [n]),
        &d,
    );
    let ga = (ya * w.clone()).sum().backward();
    let gb = (yb * w).sum().backward();
    let (ga, gb) = (to_vec(a.grad(&ga).unwrap()), to_vec(b.grad(&gb).unwrap()));
    for (u, v) in ga.iter().zip(gb) {
        assert!((u - v).abs() < 1e-5, "gradient {u} against {v}");
    }
}

#[test]
fn gumbel_st_forward_is_one_hot_and_gradient_is_nonzero() {
    let d = device();
    let logits = tensor2(&[0.1, 2.0, -1.0, 0.5, 0.4, 0.3], 2, 3, &d).require_grad();
    let noise = tensor2(&[0.0; 6], 2, 3, &d);
    let y = gumbel_softmax_st(logits.clone(), noise, 1.0);
    let v = to_vec(y.clone());
    assert_eq!(v, vec![0.0, 1.0, 0.0, 1.0, 0.0, 0.0]);
    let w = tensor2(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0], 2, 3, &d);
    let grads = (y * w).sum().backward();
    let g = to_vec(logits.grad(&grads).unwrap());
    assert!(
        g.iter().any(|x| x.abs() > 1e-6),
        "straight-through gradient must flow: {g:?}"
    );
}

#[test]
fn gaussian_kl_of_identical_distributions_is_zero_and_positive_otherwise() {
    let d = Device::flex();
    let mu = tensor2(&[0.3, -1.0, 2.0], 1, 3, &d);
    let ls = tensor2(&[0.1, -0.5, 0.0], 1, 3, &d);
    let same: f32 = gaussian_kl(mu.clone(), ls.clone(), mu.clone(), ls.clone())
        .sum()
        .into_scalar();
    assert!(same.abs() < 1e-6);
    let other: f32 = gaussian_kl(mu.clone(), ls.clone(), mu.add_scalar(0.5), ls)
        .sum()
        .into_scalar();
    assert!(other > 0.0);
}

#[test]
fn qmix_is_monotonic_in_every_agent_value() {
    let d = device();
    let mixer = xavier_init(QMixer::new(4, 7, 8, 16, &d), ChaCha8Rng::seed_from_u64(3));
    let q = Tensor::<2>::from_data(
        TensorData::new(vec![0.5f32, -1.0, 2.0, 0.1, 1.0, 0.0, -0.3, 0.7], [2, 4]),
        &d,
    )
    .require_grad();
    let s = Tensor::<2>::from_data(
        TensorData::new(
            (0..14).map(|i| (i as f32 * 0.37).sin()).collect::<Vec<_>>(),
            [2, 7],
        ),
        &d,
    );
    let grads = mixer.forward(q.clone(), s).sum().backward();
    let g = to_vec(q.grad(&grads).unwrap());
    assert!(
        g.iter().all(|&x| x >= 0.0),
        "∂Q_tot/∂Q_i must be ≥ 0: {g:?}"
    );
}

fn toy_batch(b: usize, n: usize, od: usize, sd: usize) -> Batch {
    let f = |len: usize, k: f32| {
        (0..len)
            .map(|i| ((i as f32 + k) * 0.13).sin())
            .collect::<Vec<f32>>()
    };
    Batch {
        size: b,
        obs: f(b * n * od, 0.0),
        state: f(b * sd, 1.0),
        comm: vec![1.0; b * n * n],
        actions: (0..b * n).map(|i| (i % 5) as u8).collect(),
        rewards: f(b * n, 2.0),
        next_obs: f(b * n * od, 3.0),
        next_state: f(b * sd, 4.0),
        next_comm: vec![1.0; b * n * n],
        discount: (0..b).map(|i| if i % 7 == 0 { 0.0 } else { 0.9 }).collect(),
    }
}

#[test]
fn every_value_learner_takes_finite_steps_that_lower_the_loss() {
    use roundup_learn::q_learning::Mixer;
    for (algo, mixer) in [
        (Algo::Idqn, Mixer::None),
        (Algo::Vdn, Mixer::Sum),
        (Algo::Qmix, Mixer::Qmix),
        (Algo::CommNet, Mixer::None),
        (Algo::NccVdn, Mixer::Sum),
    ] {
        let cfg = TrainConfig {
            algo,
            ..Default::default()
        };
        let mut l = QLearner::new(
            &cfg,
            mixer,
            6,
            47,
            41,
            &device(),
            ChaCha8Rng::seed_from_u64(0),
        );
        let batch = toy_batch(32, 6, 47, 41);
        let first = l.update(&batch).get("losses/td").unwrap();
        let mut last = first;
        for _ in 0..30 {
            last = l.update(&batch).get("losses/td").unwrap();
            assert!(last.is_finite(), "{algo:?}");
        }
        assert!(
            last < first,
            "{algo:?}: loss {first} -> {last} on a fixed batch"
        );
        let mut acts = [0u8; 6];
        l.act(
            &batch.obs[..6 * 47],
            &[1; 36],
            0.0,
            &mut ChaCha8Rng::seed_from_u64(1),
            &mut acts,
        );
        assert!(acts.iter().all(|&a| a < 5));
    }
}

#[test]
fn bad_training_configs_name_the_field() {
    let e = TrainConfig::from_toml_str("gamma = 1.5")
        .unwrap_err()
        .to_string();
    assert!(e.contains("`gamma`") && e.contains("[0, 1)"), "{e}");
    let e = TrainConfig::from_toml_str("lr_actor = 0.1")
        .unwrap_err()
        .to_string();
    assert!(e.contains("unknown field"), "{e}");
    let e = TrainConfig::default()
        .with_overrides(&["batch_size=0".into()])
        .unwrap_err()
        .to_string();
    assert!(e.contains("`batch_size`"), "{e}");
    let e = TrainConfig::default()
        .with_overrides(&["nope=1".into()])
        .unwrap_err()
        .to_string();
    assert!(e.contains("`nope`"), "{e}");
}

#[test]
fn commnet_hears_only_uavs_in_comm_range() {
    use roundup_learn::q_learning::CommNet;
    let d = Device::flex();
    let net = xavier_init(CommNet::new(4, 8, 2, &d), ChaCha8Rng::seed_from_u64(5));
    // 3 agents: 0–1 linked, 2 isolated.
    let comm = Tensor::<3>::from_data(
        TensorData::new(vec![0f32, 1., 0., 1., 0., 0., 0., 0., 0.], [1, 3, 3]),
        &d,
    );
    let base: Vec<f32> = (0..12).map(|i| (i as f32 * 0.3).cos()).collect();
    let q = |x: &[f32]| to_vec(net.forward(tensor2(x, 3, 4, &d), comm.clone()));
    let q0 = q(&base);
    let mut far = base.clone();
    far[8] += 1.0; // agent 2's input
    let q_far = q(&far);
    assert_eq!(&q0[..5], &q_far[..5], "agent 0 must not hear agent 2");
    let mut near = base.clone();
    near[4] += 1.0; // agent 1's input
    let q_near = q(&near);
    assert_ne!(&q0[..5], &q_near[..5], "agent 0 hears agent 1");
}

#[test]
fn ncc_neighbour_kl_is_zero_for_identical_cognitions_and_ignores_non_neighbours() {
    use roundup_learn::q_learning::neighbour_kl;
    let d = Device::flex();
    let same = tensor2(&[0.2, -0.1, 0.7, 0.2, -0.1, 0.7, 0.2, -0.1, 0.7], 3, 3, &d);
    let all = Tensor::<3>::from_data(
        TensorData::new(vec![0f32, 1., 1., 1., 0., 1., 1., 1., 0.], [1, 3, 3]),
        &d,
    );
    let z: f32 = neighbour_kl(same, all.clone()).into_scalar();
    assert!(z.abs() < 1e-6);
    let differ = tensor2(&[0.2, -0.1, 0.7, 0.2, -0.1, 0.7, 3.0, 0.0, -2.0], 3, 3, &d);
    let linked: f32 = neighbour_kl(differ.clone(), all).into_scalar();
    assert!(linked > 0.0);
    // Agent 2 linked to nobody: its difference does not count.
    let pair = Tensor::<3>::from_data(
        TensorData::new(vec![0f32, 1., 0., 1., 0., 0., 0., 0., 0.], [1, 3, 3]),
        &d,
    );
    let isolated: f32 = neighbour_kl(differ, pair).into_scalar();
    assert!(isolated.abs() < 1e-6);
}

#[test]
fn maddpg_updates_are_finite_and_fit_the_critic() {
    use roundup_learn::learner::Learner;
    use roundup_learn::maddpg::Maddpg;
    let cfg = TrainConfig {
        algo: Algo::Maddpg,
        ..Default::default()
    };
    let mut l = Maddpg::new(
        &cfg,
        6,
        roundup_env::N_ACTIONS,
        47,
        41,
        &device(),
        ChaCha8Rng::seed_from_u64(0),
    );
    let batch = toy_batch(32, 6, 47, 41);
    let first = l.update(&batch);
    let mut last = first.clone();
    for _ in 0..30 {
        last = l.update(&batch);
        for k in ["losses/td", "losses/actor"] {
            assert!(last.get(k).unwrap().is_finite(), "{k}");
        }
    }
    assert!(last.get("losses/td").unwrap() < first.get("losses/td").unwrap());
    let mut acts = [0u8; 6];
    l.act(
        &batch.obs[..6 * 47],
        &[1; 36],
        1.0,
        &mut ChaCha8Rng::seed_from_u64(2),
        &mut acts,
    );
    assert!(acts.iter().all(|&a| a < 5));
}

/// Regression: a config edit once left `ncc_vdn` building a plain MLP agent, so it trained
/// as VDN. Each learner must report the losses of its own architecture.
#[test]
fn ncc_vdn_really_uses_the_ncc_agent() {
    let batch = toy_batch(16, 6, 47, 41);
    let run = |algo| {
        let cfg = TrainConfig {
            algo,
            ..Default::default()
        };
        QLearner::new(
            &cfg,
            roundup_learn::q_learning::Mixer::Sum,
            6,
            47,
            41,
            &device(),
            ChaCha8Rng::seed_from_u64(0),
        )
        .update(&batch)
    };
    let ncc = run(Algo::NccVdn);
    assert!(ncc.get("losses/ncc_kl").is_some() && ncc.get("losses/recon").is_some());
    let vdn = run(Algo::Vdn);
    assert!(vdn.get("losses/ncc_kl").is_none());
    assert_ne!(
        ncc.get("losses/td"),
        vdn.get("losses/td"),
        "different networks, different losses"
    );
}
