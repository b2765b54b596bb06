//! Property tests: whatever the seed and actions, the world stays physical and the
//! observations finite and of the documented size.

use proptest::prelude::*;
use roundup_env::registry::roundup_scenario;
use roundup_env::RoundupEnv;

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

    #[test]
    fn world_stays_physical(seed in any::<u64>(), scenario in 0usize..3, actions in proptest::collection::vec(0u8..5, 60 * 9)) {
        let id = ["s2-simple-v0", "s2-complex-v0", "s3-simple-v0"][scenario];
        let cfg = roundup_scenario(id).unwrap();
        let (l, vu, vt) = (cfg.world.half_width, cfg.uav.max_speed, cfg.target.max_speed);
        let mut env = RoundupEnv::new(cfg).unwrap();
        env.reset(seed).unwrap();
        let n = env.n_uavs();
        for t in 0..60 {
            let out = env.step(&actions[t * n..(t + 1) * n]).unwrap();
            for p in env.uav_pos().iter().chain(env.target_pos()) {
                prop_assert!(p[0].abs() <= l && p[1].abs() <= l, "position {:?} outside the arena", p);
            }
            for v in env.uav_vel() {
                prop_assert!((v[0] * v[0] + v[1] * v[1]).sqrt() <= vu + 1e-9);
            }
            for v in env.target_vel() {
                prop_assert!((v[0] * v[0] + v[1] * v[1]).sqrt() <= vt + 1e-9);
            }
            prop_assert_eq!(env.obs().len(), n * env.obs_dim());
            prop_assert!(env.obs().iter().all(|x| x.is_finite()));
            prop_assert!(env.state().iter().all(|x| x.is_finite()));
            prop_assert!(env.rewards().iter().all(|x| x.is_finite()));
            if out.done() { break; }
        }
    }

    #[test]
    fn coincident_bodies_never_produce_nan(x in -1.5f64..1.5, y in -1.5f64..1.5) {
        let mut cfg = roundup_scenario("s2-simple-v0").unwrap();
        cfg.target.strategy = roundup_env::TargetStrategy::External;
        let mut env = RoundupEnv::new(cfg).unwrap();
        env.reset(0).unwrap();
        // Every UAV and target on one point.
        let p = [[x, y]; 6];
        let obstacles = env.obstacle_pos().to_vec();
        env.set_kinematics(&p, &[[0.0; 2]; 6], &[[x, y]; 2], &[[0.0; 2]; 2], &obstacles).unwrap();
        for _ in 0..3 {
            if env.step_with_targets(&[0; 6], &[0; 2]).unwrap().done() { break; }
            prop_assert!(env.uav_pos().iter().all(|p| p[0].is_finite() && p[1].is_finite()));
            prop_assert!(env.obs().iter().all(|v| v.is_finite()));
        }
    }
}
