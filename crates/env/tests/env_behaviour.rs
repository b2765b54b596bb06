//! Behaviour of the roundup environment: layout, rewards, roundup, errors, determinism.

use roundup_env::record::{hash_env_outputs, Fnv};
use roundup_env::registry::roundup_scenario;
use roundup_env::scripted::{run_episode, HeuristicTeam, RandomTeam, Team};
use roundup_env::{BatchEnv, EnvError, RoundupEnv, ScenarioConfig};

fn s2() -> ScenarioConfig {
    roundup_scenario("s2-simple-v0").unwrap()
}

/// A calm scene: no noise, targets driven from outside (held still with no-op actions).
fn still_env() -> RoundupEnv {
    let mut c = s2();
    c.uav.noise_std = 0.0;
    c.target.strategy = roundup_env::TargetStrategy::External;
    let mut env = RoundupEnv::new(c).unwrap();
    env.reset(1).unwrap();
    env
}

#[test]
fn documented_sizes_for_s2_and_s3() {
    let env = RoundupEnv::new(s2()).unwrap();
    assert_eq!(env.obs_dim(), 47);
    assert_eq!(env.state_dim(), 41);
    let s3 = RoundupEnv::new(roundup_scenario("s3-simple-v0").unwrap()).unwrap();
    assert_eq!(s3.obs_dim(), 4 + 40 + 15 + 12);
    assert_eq!(s3.state_dim(), 61);
}

#[test]
fn observation_slots_follow_the_layout() {
    let mut env = still_env();
    let uavs = [
        [0.0, 0.0],
        [0.3, 0.6],
        [1.9, 1.9],
        [-1.9, 1.9],
        [1.9, -1.9],
        [-1.9, -1.9],
    ];
    let zero = [[0.0, 0.0]; 6];
    env.set_kinematics(
        &uavs,
        &zero,
        &[[0.6, 0.0], [-1.9, 0.0]],
        &[[0.65, 0.0], [0.0, 0.0]],
        &[[0.0, -1.0], [1.2, 1.2]],
    )
    .unwrap();
    let o = env.obs_of(0);
    assert_eq!(o.len(), 47);
    // self
    assert_eq!(&o[0..4], &[0.0, 0.0, 0.0, 0.0]);
    // UAV 1 in slot 0: flag, Δp/R_comm
    assert_eq!(o[4], 1.0);
    assert!((o[5] - 0.2).abs() < 1e-6 && (o[6] - 0.4).abs() < 1e-6);
    // UAV 2 (far) in slot 1: all zero
    assert_eq!(&o[9..14], &[0.0; 5]);
    // target 0 visible: flag, Δp/R_det, v/vmax_t
    let t0 = 4 + 25;
    assert_eq!(o[t0], 1.0);
    assert!((o[t0 + 1] - 0.4).abs() < 1e-6);
    assert!((o[t0 + 3] - 0.5).abs() < 1e-6);
    // target 1 at distance 1.9 > R_det: hidden
    assert_eq!(&o[t0 + 5..t0 + 10], &[0.0; 5]);
    // obstacle 0 visible with r_o/R_det, obstacle 1 (distance 1.70) hidden
    let ob = t0 + 10;
    assert_eq!(o[ob], 1.0);
    assert!((o[ob + 2] + 1.0 / 1.5).abs() < 1e-6);
    assert!((o[ob + 3] - 0.2).abs() < 1e-6);
    assert_eq!(&o[ob + 4..ob + 8], &[0.0; 4]);
    // comm adjacency and visibility masks agree with the flags
    assert_eq!(env.comm()[1], 1);
    assert_eq!(env.comm()[2], 0);
    assert_eq!(env.visible()[0], 1);
    assert_eq!(env.visible()[1], 0);
}

#[test]
fn reward_components_of_a_hand_built_scene() {
    let mut env = still_env();
    // UAV 0 and 1 overlap deeply (0.06 < 0.3: contacts cannot separate them in one step),
    // UAV 2 overlaps obstacle 0, UAV 3 is beyond the boundary onset, UAV 4 is near target 0.
    let uavs = [
        [-1.0, 1.0],
        [-0.94, 1.0],
        [0.0, -0.7],
        [1.9, 0.0],
        [0.8, 0.2],
        [-1.5, -1.5],
    ];
    let zero = [[0.0, 0.0]; 6];
    env.set_kinematics(
        &uavs,
        &zero,
        &[[0.8, 0.6], [-1.6, -0.2]],
        &[[0.0; 2]; 2],
        &[[0.0, -1.0], [1.5, -1.5]],
    )
    .unwrap();
    env.step_with_targets(&[0; 6], &[0; 2]).unwrap();
    let c = env.components();
    assert_eq!(c[0].coll, -2.0);
    assert_eq!(c[1].coll, -2.0);
    assert_eq!(c[2].coll, -2.0, "UAV–obstacle overlap: 0.3 < 0.15 + 0.3");
    assert_eq!(c[5].coll, 0.0);
    assert!(
        (c[3].cross + 1.0).abs() < 1e-9,
        "eq. 38 at |x| = 1.9 is 1.0: {}",
        c[3].cross
    );
    assert_eq!(c[0].cross, 0.0);
    assert!((c[4].dist + 0.4).abs() < 1e-9);
    assert_eq!(c[4].round, 10.0);
    assert_eq!(c[0].round, 0.0);
    assert_eq!(c[0].succ, 0.0);
    let r = env.rewards();
    assert!((r[4] as f64 - (-0.4 + 0.2 * 10.0)).abs() < 1e-5);
}

#[test]
fn a_surrounded_target_is_rounded_up_frozen_and_hidden() {
    let mut env = still_env();
    let q = [0.5, 0.5];
    let ring: Vec<[f64; 2]> = (0..3)
        .map(|m| {
            let a = std::f64::consts::TAU * m as f64 / 3.0;
            [q[0] + 0.3 * a.cos(), q[1] + 0.3 * a.sin()]
        })
        .collect();
    let uavs = [
        ring[0],
        ring[1],
        ring[2],
        [-1.5, -1.5],
        [-1.0, -1.5],
        [-1.5, -1.0],
    ];
    env.set_kinematics(
        &uavs,
        &[[0.0; 2]; 6],
        &[q, [-1.5, 1.5]],
        &[[0.0; 2]; 2],
        &[[1.5, -0.5], [-0.3, -0.2]],
    )
    .unwrap();
    let out = env.step_with_targets(&[0; 6], &[0; 2]).unwrap();
    assert_eq!(out.captured_now, 1);
    assert!(!out.terminal && !out.truncated);
    assert_eq!(env.active(), &[false, true]);
    assert_eq!(env.captured_at()[0], Some(1));
    // The rounded-up target no longer appears in any observation.
    for i in 0..6 {
        let t0 = 4 + 25;
        assert_eq!(&env.obs_of(i)[t0..t0 + 5], &[0.0; 5]);
    }
    // It is frozen: pushing it changes nothing.
    let before = env.target_pos()[0];
    env.step_with_targets(&[0; 6], &[2, 0]).unwrap();
    assert_eq!(env.target_pos()[0], before);
}

#[test]
fn capturing_every_target_is_terminal_and_pays_success() {
    let mut c = s2();
    c.targets = 1;
    c.uav.noise_std = 0.0;
    c.target.strategy = roundup_env::TargetStrategy::External;
    let mut env = RoundupEnv::new(c).unwrap();
    env.reset(3).unwrap();
    let q = [0.0, 0.0];
    let uavs = [
        [0.3, 0.0],
        [-0.15, 0.26],
        [-0.15, -0.26],
        [1.5, 1.5],
        [1.5, -1.5],
        [-1.5, 1.5],
    ];
    env.set_kinematics(
        &uavs,
        &[[0.0; 2]; 6],
        &[q],
        &[[0.0; 2]],
        &[[1.0, 0.0], [-1.0, -1.2]],
    )
    .unwrap();
    let out = env.step_with_targets(&[0; 6], &[0]).unwrap();
    assert!(out.terminal && out.done());
    assert!(env.components().iter().all(|c| c.succ == 20.0));
    assert_eq!(
        env.step_with_targets(&[0; 6], &[0]),
        Err(EnvError::EpisodeOver)
    );
}

#[test]
fn time_limit_is_a_truncation() {
    let mut c = s2();
    c.max_steps = 5;
    let mut env = RoundupEnv::new(c).unwrap();
    env.reset(0).unwrap();
    for t in 0..5 {
        let out = env.step(&[0; 6]).unwrap();
        assert_eq!(out.truncated, t == 4);
        assert!(!out.terminal);
    }
}

#[test]
fn bad_actions_are_rejected_with_a_message() {
    let mut env = RoundupEnv::new(s2()).unwrap();
    env.reset(0).unwrap();
    let e = env.step(&[0; 5]).unwrap_err();
    assert!(e.to_string().contains("expected 6 actions"), "{e}");
    let e = env.step(&[0, 0, 7, 0, 0, 0]).unwrap_err();
    assert!(e.to_string().contains("action[2] = 7"), "{e}");
}

fn episode_hash(seed: u64) -> u64 {
    let mut env = RoundupEnv::new(s2()).unwrap();
    let mut team = RandomTeam::new(seed);
    env.reset(seed).unwrap();
    team.reset(&env);
    let mut h = Fnv::default();
    hash_env_outputs(&mut h, &env);
    let mut a = [0u8; 6];
    loop {
        team.act(&env, &mut a);
        let out = env.step(&a).unwrap();
        hash_env_outputs(&mut h, &env);
        if out.done() {
            return h.finish();
        }
    }
}

#[test]
fn same_seed_same_episode_different_seeds_differ() {
    assert_eq!(episode_hash(7), episode_hash(7));
    assert_ne!(episode_hash(7), episode_hash(8));
}

#[test]
fn batch_is_identical_serial_and_parallel() {
    let run = |parallel: bool| {
        let mut b = BatchEnv::new(&s2(), 8, 42, parallel).unwrap();
        let mut h = Fnv::default();
        let mut rng = roundup_env::rng::stream(5, roundup_env::rng::Stream::Policy);
        let mut acts = vec![0u8; 8 * 6];
        let mut ended = 0;
        for _ in 0..450 {
            for a in acts.iter_mut() {
                *a = rand::RngExt::random_range(&mut rng, 0..5u8);
            }
            b.step(&acts).unwrap();
            h.f32s(b.obs());
            h.f32s(b.rewards());
            ended += b.ended().iter().flatten().count();
        }
        assert!(ended >= 16, "auto-reset must have happened: {ended}");
        h.finish()
    };
    assert_eq!(run(false), run(true));
}

#[test]
fn heuristic_meets_the_calibration_bar_and_random_does_not() {
    // Issue bar: on s2-simple-v0 over 200 episodes, heuristic ≥ 50 %, random ≤ 2 %.
    let mut env = RoundupEnv::new(s2()).unwrap();
    let count = |team: &mut dyn Team, env: &mut RoundupEnv| {
        (0..200u64)
            .filter(|&e| {
                run_episode(env, team, roundup_env::rng::mix_seed(0, e), None)
                    .unwrap()
                    .success
            })
            .count()
    };
    let h = count(&mut HeuristicTeam::new(), &mut env);
    let r = count(&mut RandomTeam::new(0), &mut env);
    assert!(h >= 100, "heuristic succeeded in {h}/200");
    assert!(r <= 4, "random succeeded in {r}/200");
}

#[test]
fn learned_target_rewards_follow_the_spec_formula() {
    let mut env = still_env();
    let uavs = [
        [0.0, 0.0],
        [0.2, 0.0],
        [-1.0, -1.0],
        [-1.2, -1.0],
        [-1.0, -1.2],
        [-1.4, -1.4],
    ];
    let zero = [[0.0, 0.0]; 6];
    // Target 0 at (0.3, 0): UAVs 0 (d 0.3) and 1 (d 0.1) within r_round = 0.5.
    // Target 1 at (1.9, 0): no UAV near, bMPE(0.95) = 0.5 on x.
    env.set_kinematics(
        &uavs,
        &zero,
        &[[0.3, 0.0], [1.9, 0.0]],
        &[[0.0, 0.0], [0.0, 0.0]],
        &[[0.0, -1.5], [0.0, 1.5]],
    )
    .unwrap();
    let mut r = [0f32; 2];
    env.target_rewards(&mut r);
    assert!((r[0] - (-2.0 + 0.1 * 0.1)).abs() < 1e-5, "{}", r[0]);
    let closest = ((1.9f64 - 0.2).powi(2)).sqrt();
    assert!(
        (r[1] as f64 - (-0.5 + 0.1 * closest)).abs() < 1e-5,
        "{}",
        r[1]
    );
}

/// Three UAVs in a tight ring around target 0 (at `q`), the other three far away.
fn ring_scene(c: ScenarioConfig) -> RoundupEnv {
    let mut env = RoundupEnv::new(c).unwrap();
    env.reset(1).unwrap();
    let q = [0.5, 0.5];
    let mut uavs: Vec<[f64; 2]> = (0..3)
        .map(|m| {
            let a = std::f64::consts::TAU * m as f64 / 3.0;
            [q[0] + 0.3 * a.cos(), q[1] + 0.3 * a.sin()]
        })
        .collect();
    uavs.extend([[-1.5, -1.5], [-1.0, -1.5], [-1.5, -1.0]]);
    env.set_kinematics(
        &uavs,
        &[[0.0; 2]; 6],
        &[q, [-1.5, 1.5]],
        &[[0.0; 2]; 2],
        &[[1.5, -0.5], [-0.3, -0.2]],
    )
    .unwrap();
    env
}

#[test]
fn v1_pays_the_success_bonus_at_the_first_capture_and_v0_does_not() {
    for (id, succ) in [("s2-simple-v0", 0.0), ("s2-simple-v1", 20.0)] {
        let mut c = roundup_scenario(id).unwrap();
        c.uav.noise_std = 0.0;
        c.target.strategy = roundup_env::TargetStrategy::External;
        let mut env = ring_scene(c);
        let out = env.step_with_targets(&[0; 6], &[0; 2]).unwrap();
        assert_eq!(out.captured_now, 1, "{id}");
        assert!(!out.terminal, "{id}: one target is left");
        assert!(
            env.components().iter().all(|c| c.succ == succ),
            "{id}: succ {:?}",
            env.components()[0]
        );
    }
}

#[test]
fn v1_keeps_the_v0_task_and_changes_only_when_success_is_paid() {
    for base in ["s2-simple", "s2-complex", "s3-simple"] {
        let v0 = roundup_scenario(&format!("{base}-v0")).unwrap();
        let mut v1 = roundup_scenario(&format!("{base}-v1")).unwrap();
        assert_eq!(v1.reward.success_on, roundup_env::SuccessOn::Each);
        v1.reward.success_on = v0.reward.success_on;
        v1.id = v0.id.clone();
        assert_eq!(v0, v1, "{base}: only success_on differs");
    }
}

#[test]
fn v2_keeps_the_v1_task_and_drops_only_the_boundary_penalty() {
    for base in ["s2-simple", "s2-complex", "s3-simple"] {
        let v1 = roundup_scenario(&format!("{base}-v1")).unwrap();
        let mut v2 = roundup_scenario(&format!("{base}-v2")).unwrap();
        assert_eq!(v2.reward.boundary_scale, 0.0);
        assert_eq!(v1.reward.boundary_scale, 1.0, "v0/v1 keep eq. 38");
        v2.reward.boundary_scale = v1.reward.boundary_scale;
        v2.id = v1.id.clone();
        assert_eq!(v1, v2, "{base}: only the boundary penalty differs");
    }
}

#[test]
fn v3_keeps_the_v2_task_and_adds_only_the_wall_margin() {
    for base in ["s2-simple", "s2-complex", "s3-simple"] {
        let v2 = roundup_scenario(&format!("{base}-v2")).unwrap();
        let mut v3 = roundup_scenario(&format!("{base}-v3")).unwrap();
        assert_eq!(v3.reward.round_wall_margin, 0.05);
        assert_eq!(
            v2.reward.round_wall_margin, 0.0,
            "v0-v2 pay R_round at the wall"
        );
        assert_eq!(v3.reward.boundary_scale, 0.0, "v3 builds on v2");
        v3.reward.round_wall_margin = v2.reward.round_wall_margin;
        v3.id = v2.id.clone();
        assert_eq!(v2, v3, "{base}: only the wall margin differs");
    }
}

#[test]
fn v4_keeps_the_v3_task_and_adds_only_the_pin_charge() {
    for base in ["s2-simple", "s2-complex", "s3-simple"] {
        let v3 = roundup_scenario(&format!("{base}-v3")).unwrap();
        let mut v4 = roundup_scenario(&format!("{base}-v4")).unwrap();
        assert_eq!((v4.reward.pin_penalty, v4.reward.pin_reach), (1.0, 0.75));
        assert_eq!((v3.reward.pin_penalty, v3.reward.pin_reach), (0.0, 0.0));
        assert_eq!(v4.reward.round_wall_margin, 0.05, "v4 builds on v3");
        (v4.reward.pin_penalty, v4.reward.pin_reach) = (0.0, 0.0);
        v4.id = v3.id.clone();
        assert_eq!(v3, v4, "{base}: only the pin charge differs");
    }
}

#[test]
fn v5_keeps_the_v4_task_and_only_grades_the_pin_charge() {
    for base in ["s2-simple", "s2-complex", "s3-simple"] {
        let v4 = roundup_scenario(&format!("{base}-v4")).unwrap();
        let mut v5 = roundup_scenario(&format!("{base}-v5")).unwrap();
        assert_eq!(v5.reward.pin_profile, roundup_env::PinProfile::Linear);
        assert_eq!((v5.reward.pin_penalty, v5.reward.pin_reach), (2.0, 0.75));
        assert_eq!(v4.reward.pin_profile, roundup_env::PinProfile::Flat);
        v5.reward.pin_profile = roundup_env::PinProfile::Flat;
        v5.reward.pin_penalty = v4.reward.pin_penalty;
        v5.id = v4.id.clone();
        assert_eq!(v4, v5, "{base}: only the charge's profile and size differ");
    }
}

#[test]
fn enclosure_shaping_rewards_a_capture_and_is_zero_when_off() {
    let mut c = s2();
    c.uav.noise_std = 0.0;
    c.target.strategy = roundup_env::TargetStrategy::External;
    let mut off = ring_scene(c.clone());
    off.step_with_targets(&[0; 6], &[0; 2]).unwrap();
    assert!(off.components().iter().all(|c| c.shape == 0.0));
    c.reward.enclose_weight = 10.0;
    let mut on = ring_scene(c);
    on.step_with_targets(&[0; 6], &[0; 2]).unwrap();
    // Target 0 (quality ~1) is rounded up, so its term of Φ goes from ~0 to 0; target 1
    // (three UAVs far away) keeps its term: the shaping is γΦ' − Φ = (γ − 1)·Φ_1 > 0.
    let shape = on.components()[0].shape;
    assert!(shape > 0.0, "{shape}");
    assert!(
        on.components().iter().all(|c| c.shape == shape),
        "the same for every UAV"
    );
    // Everything else is unchanged.
    for (a, b) in off.components().iter().zip(on.components()) {
        assert_eq!(
            (a.dist, a.coll, a.round, a.succ),
            (b.dist, b.coll, b.round, b.succ)
        );
    }
}

#[test]
fn physical_values_beyond_their_bounds_are_rejected_by_name() {
    for (field, set) in [
        (
            "uav.accel",
            (|c: &mut ScenarioConfig| c.uav.accel = 1e308) as fn(&mut ScenarioConfig),
        ),
        ("world.dt", |c| c.world.dt = 1e308),
        ("world.contact_force", |c| c.world.contact_force = 1e308),
        ("world.half_width", |c| c.world.half_width = 1e308),
        ("reward.success_bonus", |c| c.reward.success_bonus = 1e308),
    ] {
        let mut c = s2();
        set(&mut c);
        let msg = c.validate().unwrap_err().to_string();
        assert!(msg.contains(field) && msg.contains("<="), "{field}: {msg}");
    }
}

/// R_round of every UAV after one step with these 6 UAV and 2 target positions (all at rest,
/// obstacles out of the way, no one acting).
fn round_after_one_still_step(
    env: &mut RoundupEnv,
    uavs: &[[f64; 2]],
    targets: [[f64; 2]; 2],
) -> Vec<f64> {
    env.set_kinematics(
        uavs,
        &[[0.0; 2]; 6],
        &targets,
        &[[0.0; 2]; 2],
        &[[1.5, -0.5], [-0.3, -0.2]],
    )
    .unwrap();
    env.step_with_targets(&[0; 6], &[0; 2]).unwrap();
    env.components().iter().map(|c| c.round).collect()
}

#[test]
fn round_min_uavs_pays_the_proximity_bonus_only_in_company() {
    let mut c = s2();
    c.uav.noise_std = 0.0;
    c.target.strategy = roundup_env::TargetStrategy::External;
    c.roundup.min_uavs = 4; // keep target 0 active: three UAVs are near it, four would capture
    let mut env = RoundupEnv::new(c.clone()).unwrap();
    env.reset(1).unwrap();
    let q0 = [0.5, 0.5];
    let q1 = [-1.2, 1.2];
    let mut uavs: Vec<[f64; 2]> = (0..3)
        .map(|m| {
            let a = std::f64::consts::TAU * m as f64 / 3.0;
            [q0[0] + 0.3 * a.cos(), q0[1] + 0.3 * a.sin()]
        })
        .collect();
    uavs.extend([[q1[0] + 0.3, q1[1]], [-1.5, -1.5], [-1.0, -1.5]]);
    let plain = round_after_one_still_step(&mut env, &uavs, [q0, q1]);
    assert_eq!(
        plain,
        [10.0, 10.0, 10.0, 10.0, 0.0, 0.0],
        "eq. 41: any UAV near a target"
    );
    c.reward.round_min_uavs = 3;
    let mut env = RoundupEnv::new(c).unwrap();
    env.reset(1).unwrap();
    let company = round_after_one_still_step(&mut env, &uavs, [q0, q1]);
    assert_eq!(
        company,
        [10.0, 10.0, 10.0, 0.0, 0.0, 0.0],
        "the lone UAV near target 1 gets nothing"
    );
}

#[test]
fn round_ring_pays_the_proximity_bonus_to_a_pincer_not_to_a_trailer() {
    let mut c = s2();
    c.uav.noise_std = 0.0;
    c.target.strategy = roundup_env::TargetStrategy::External;
    c.reward.round_ring_radius = 1.0;
    c.reward.round_ring_gap_deg = 240.0;
    let mut env = RoundupEnv::new(c).unwrap();
    env.reset(1).unwrap();
    // Target 0: a pincer (UAVs 0 and 1 on opposite sides, within r_round). Target 1: UAV 2
    // trails it within r_round and UAV 3 stands on the same side 0.8 away (inside the ring
    // radius): their largest bearing gap is far above 240°. UAVs 4 and 5 are far off.
    let (q0, q1) = ([0.5, 0.5], [-1.2, 1.2]);
    let uavs = [
        [q0[0] + 0.35, q0[1]],
        [q0[0] - 0.35, q0[1]],
        [q1[0] + 0.3, q1[1]],
        [q1[0] + 0.8, q1[1] + 0.1],
        [-1.5, -1.5],
        [-1.0, -1.5],
    ];
    let round = round_after_one_still_step(&mut env, &uavs, [q0, q1]);
    assert_eq!(round, [10.0, 10.0, 0.0, 0.0, 0.0, 0.0]);
}

#[test]
fn boundary_scale_scales_eq38_and_zero_removes_it() {
    for (scale, want) in [(1.0, -1.0), (0.0, 0.0), (2.5, -2.5)] {
        let mut c = s2();
        c.uav.noise_std = 0.0;
        c.target.strategy = roundup_env::TargetStrategy::External;
        c.reward.boundary_scale = scale;
        let mut env = RoundupEnv::new(c).unwrap();
        env.reset(1).unwrap();
        let uavs = [
            [-1.0, 1.0],
            [-0.5, 1.0],
            [0.0, 1.0],
            [1.9, 0.0],
            [0.5, 1.0],
            [-1.5, -1.5],
        ];
        env.set_kinematics(
            &uavs,
            &[[0.0, 0.0]; 6],
            &[[0.8, 0.6], [-1.6, -0.2]],
            &[[0.0; 2]; 2],
            &[[0.0, -1.0], [1.5, -1.5]],
        )
        .unwrap();
        env.step_with_targets(&[0; 6], &[0; 2]).unwrap();
        let c3 = env.components()[3].cross;
        assert!(
            (c3 - want).abs() < 1e-9,
            "scale {scale}: R_cross at |x| = 1.9 is {c3}"
        );
    }
}

/// One calm step (no noise, targets held still) of a scene with target 0 against the top
/// wall at (−1, 2), target 1 free at (0.8, 0), and the UAVs at `uavs`.
fn step_with_a_target_at_the_top_wall(c: ScenarioConfig, uavs: &[[f64; 2]; 6]) -> RoundupEnv {
    let mut c = c;
    c.uav.noise_std = 0.0;
    c.target.strategy = roundup_env::TargetStrategy::External;
    let mut env = RoundupEnv::new(c).unwrap();
    env.reset(1).unwrap();
    env.set_kinematics(
        uavs,
        &[[0.0, 0.0]; 6],
        &[[-1.0, 2.0], [0.8, 0.0]],
        &[[0.0; 2]; 2],
        &[[0.0, -1.0], [1.5, -1.5]],
    )
    .unwrap();
    env.step_with_targets(&[0; 6], &[0; 2]).unwrap();
    env
}

#[test]
fn round_wall_margin_pays_no_proximity_bonus_near_a_target_pressed_against_a_wall() {
    for (margin, want) in [(0.0, 10.0), (0.05, 0.0)] {
        let mut c = s2();
        c.reward.round_wall_margin = margin;
        // UAV 0 just below the pinned target; UAV 1 near the free one.
        let uavs = [
            [-1.0, 1.7],
            [0.8, -0.3],
            [0.0, -1.5],
            [1.0, 1.0],
            [-1.5, 0.0],
            [1.5, -1.5],
        ];
        let env = step_with_a_target_at_the_top_wall(c, &uavs);
        let c = env.components();
        assert_eq!(
            c[0].round, want,
            "margin {margin}: the UAV below the pinned target"
        );
        assert_eq!(
            c[1].round, 10.0,
            "margin {margin}: the UAV near the free target"
        );
    }
}

/// Each UAV's pin charge of the last step.
fn pin_charges(env: &RoundupEnv) -> Vec<f64> {
    env.components().iter().map(|c| c.pin).collect()
}

#[test]
fn pin_penalty_charges_only_the_uavs_a_pinned_target_flees() {
    let mut c = s2();
    c.reward.round_wall_margin = 0.05;
    c.reward.pin_penalty = 1.5;
    // UAVs 0 (0.3 away) and 3 (0.45 away) near the pinned target; UAV 1 near the free
    // one; the others far from both.
    let uavs = [
        [-1.0, 1.7],
        [0.8, -0.3],
        [0.0, -1.5],
        [-0.6, 1.8],
        [-1.5, 0.0],
        [1.5, -1.5],
    ];
    let env = step_with_a_target_at_the_top_wall(c.clone(), &uavs);
    assert_eq!(pin_charges(&env), [-1.5, 0.0, 0.0, -1.5, 0.0, 0.0]);
    // It enters the reward as it is, unweighted.
    let total = env.components()[0].total(c.reward.w_round, c.reward.w_succ);
    assert_eq!(env.rewards()[0], total as f32);
    // Without a margin nothing says which targets are pinned: a clear error, not a no-op.
    c.reward.round_wall_margin = 0.0;
    let err = RoundupEnv::new(c).unwrap_err().to_string();
    assert!(err.contains("reward.pin_penalty"), "{err}");
}

/// UAV 0 0.3 from the target pinned at (−1, 2) by `step_with_a_target_at_the_top_wall`,
/// UAV 4 0.7 from it (outside its perception range), the others beyond 0.75.
const UAVS_NEAR_AND_AT_THE_EDGE: [[f64; 2]; 6] = [
    [-1.0, 1.7],
    [0.8, -0.3],
    [0.0, -1.5],
    [1.0, 1.0],
    [-1.0, 1.3],
    [1.5, -1.5],
];

/// S2 with a charge of 1 at targets within 0.05 of a wall.
fn s2_with_a_pin_charge() -> ScenarioConfig {
    let mut c = s2();
    c.reward.round_wall_margin = 0.05;
    c.reward.pin_penalty = 1.0;
    c
}

#[test]
fn pin_reach_extends_the_charge_to_the_uavs_at_the_edge_of_the_perception_range() {
    let mut c = s2_with_a_pin_charge();
    let uavs = UAVS_NEAR_AND_AT_THE_EDGE;
    for (reach, want) in [
        (0.0, [-1.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
        (0.75, [-1.0, 0.0, 0.0, 0.0, -1.0, 0.0]),
    ] {
        c.reward.pin_reach = reach;
        let env = step_with_a_target_at_the_top_wall(c.clone(), &uavs);
        assert_eq!(pin_charges(&env), want, "pin_reach {reach}");
    }
    c.reward.pin_reach = -0.1;
    let err = RoundupEnv::new(c).unwrap_err().to_string();
    assert!(err.contains("reward.pin_reach"), "{err}");
}

#[test]
fn linear_pin_profile_charges_less_with_every_step_away_from_the_pinned_target() {
    let mut c = s2_with_a_pin_charge();
    c.reward.pin_reach = 0.75;
    let uavs = UAVS_NEAR_AND_AT_THE_EDGE;
    let flat = pin_charges(&step_with_a_target_at_the_top_wall(c.clone(), &uavs));
    assert_eq!(
        flat,
        [-1.0, 0.0, 0.0, 0.0, -1.0, 0.0],
        "the default profile is flat"
    );
    c.reward.pin_profile = roundup_env::PinProfile::Linear;
    let linear = pin_charges(&step_with_a_target_at_the_top_wall(c, &uavs));
    let want = [-(1.0 - 0.3 / 0.75), 0.0, 0.0, 0.0, -(1.0 - 0.7 / 0.75), 0.0];
    for (i, (got, want)) in linear.iter().zip(want).enumerate() {
        assert!((got - want).abs() < 1e-9, "UAV {i}: {got} against {want}");
    }
}

/// The UAVs' shaping after one step in which target 0, at (−1, 1.8) below the top wall,
/// is driven by `action` (0 still, 3 = −y away from the wall, 4 = +y into it).
fn wall_shaping_after(weight: f64, action: u8) -> Vec<f64> {
    let mut c = s2();
    c.uav.noise_std = 0.0;
    c.target.strategy = roundup_env::TargetStrategy::External;
    c.reward.wall_shaping_weight = weight;
    let mut env = RoundupEnv::new(c).unwrap();
    env.reset(1).unwrap();
    let uavs = [
        [1.0, 1.0],
        [1.2, 1.0],
        [1.4, 1.0],
        [1.0, -0.5],
        [1.2, -0.5],
        [1.4, -0.5],
    ];
    env.set_kinematics(
        &uavs,
        &[[0.0, 0.0]; 6],
        &[[-1.0, 1.8], [0.0, 0.0]],
        &[[0.0; 2]; 2],
        &[[0.0, -1.0], [1.5, -1.5]],
    )
    .unwrap();
    env.step_with_targets(&[0; 6], &[action, 0]).unwrap();
    env.components().iter().map(|c| c.shape).collect()
}

#[test]
fn wall_shaping_pays_for_a_target_leaving_the_wall_and_is_zero_when_off() {
    for action in [0, 3, 4] {
        assert!(wall_shaping_after(0.0, action).iter().all(|&s| s == 0.0));
    }
    let [still, away, into] = [0, 3, 4].map(|a| wall_shaping_after(2.0, a));
    for s in [&still, &away, &into] {
        assert!(
            s.iter().all(|&x| x == s[0]),
            "the same for every UAV: {s:?}"
        );
    }
    // γΦ' − Φ: a target held 0.5 past the onset pays (1 − γ)·0.5·w; moving it off the wall
    // pays more, pressing it on less.
    assert!((still[0] - 0.1 * 0.5 * 2.0).abs() < 0.02, "{still:?}");
    assert!(
        away[0] > still[0] && still[0] > into[0],
        "{away:?} {still:?} {into:?}"
    );
}
