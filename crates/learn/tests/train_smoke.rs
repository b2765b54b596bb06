//! A tiny end-to-end training run of every value learner: the run directory has every file,
//! metrics use the stable names, and reloaded weights reproduce the final evaluation.

use std::path::Path;

use roundup_env::registry::roundup_scenario;
use roundup_env::ScenarioConfig;
use roundup_learn::registry::build;
use roundup_learn::run::read_run;
use roundup_learn::trainer::{evaluate, train, RunSummary};
use roundup_learn::{cpu_device, Algo, TrainConfig};

#[test]
fn tiny_runs_write_a_complete_run_directory_and_reload() {
    let root = std::env::temp_dir().join(format!("roundup-smoke-{}", std::process::id()));
    let mut scenario = roundup_scenario("s2-simple-v0").unwrap();
    scenario.max_steps = 30;
    for algo in Algo::ALL {
        let cfg = TrainConfig {
            algo,
            episodes: 4,
            warmup: 40,
            train_every: 1,
            batch_size: 16,
            buffer_size: 1000,
            eval_every: 2,
            eval_episodes: 2,
            final_eval_episodes: 3,
            checkpoint_every: 2,
            target_update_episodes: 2,
            ..Default::default()
        };
        let s = train_to_end(&cfg, &scenario, &root).unwrap();
        assert_eq!(
            s.env_steps,
            4 * 30,
            "{algo:?}: nothing is captured in 30 steps"
        );
        assert!(s.updates > 50, "{algo:?}: {} updates", s.updates);
        // Where the wall-clock went: every part of the loop ran, and the parts fit in it.
        let t = s.time;
        let parts = [t.act_s, t.env_s, t.update_s, t.eval_s, t.checkpoint_s];
        assert!(parts.iter().all(|&p| p > 0.0), "{algo:?}: {t:?}");
        assert!(
            parts.iter().sum::<f64>() <= s.wall_s,
            "{algo:?}: {t:?} of {}",
            s.wall_s
        );
        let written: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(s.run_dir.join("summary.json")).unwrap())
                .unwrap();
        let update_s = written["time"]["update_s"].as_f64().unwrap();
        assert!((update_s - t.update_s).abs() < 1e-6, "{algo:?}: {written}");
        for f in [
            "config.resolved.toml",
            "scenario.resolved.toml",
            "meta.json",
            "metrics.csv",
            "eval.jsonl",
            "model.safetensors",
            "summary.json",
        ] {
            assert!(s.run_dir.join(f).exists(), "{algo:?}: {f} missing");
        }
        let has_events = std::fs::read_dir(&s.run_dir).unwrap().any(|e| {
            e.unwrap()
                .file_name()
                .to_string_lossy()
                .starts_with("events.out.tfevents.")
        });
        assert!(has_events, "{algo:?}: TensorBoard event file missing");
        let csv = std::fs::read_to_string(s.run_dir.join("metrics.csv")).unwrap();
        assert!(csv.starts_with("env_step,episode,name,value"));
        for name in [
            "charts/success_rate",
            "charts/episode_return",
            "losses/td",
            "eval/success_rate",
            "rewards/dist",
        ] {
            assert!(csv.contains(name), "{algo:?}: metric {name} missing");
        }
        let evals = std::fs::read_to_string(s.run_dir.join("eval.jsonl")).unwrap();
        assert_eq!(
            evals.lines().count(),
            3,
            "two periodic evaluations and the final one"
        );
        // Regression (issue 38): the final evaluation at the last episode, also a periodic
        // one's, was logged under the periodic names: (episode, name) pairs twice.
        let last: serde_json::Value = serde_json::from_str(evals.lines().last().unwrap()).unwrap();
        assert_eq!(last["final"], true, "{algo:?}: {last}");
        assert!(csv.contains("final_eval/success_rate"), "{algo:?}");
        let mut pairs = std::collections::BTreeSet::new();
        for row in csv.lines().skip(1) {
            let f: Vec<&str> = row.split(',').collect();
            assert!(
                pairs.insert((f[1].to_string(), f[2].to_string())),
                "{algo:?}: {row} twice"
            );
        }
        // Reload the weights into a fresh learner: the final evaluation is reproduced exactly.
        let (cfg2, scen2) = read_run(&s.run_dir).unwrap();
        assert_eq!(cfg2, cfg);
        let probe = roundup_env::RoundupEnv::new(scen2.clone()).unwrap();
        let mut fresh = build(
            &cfg2,
            &probe,
            &cpu_device(),
            roundup_env::rng::stream(99, roundup_env::rng::Stream::Policy),
        );
        fresh.load(&s.run_dir.join("model.safetensors")).unwrap();
        let ev = evaluate(fresh.as_ref(), &scen2, 3).unwrap();
        assert_eq!(ev, s.final_eval, "{algo:?}");
    }
    let _ = std::fs::remove_dir_all(root);
}

#[test]
fn shipped_algo_configs_parse() {
    for a in Algo::ALL.map(|a| a.name()) {
        let p = format!("{}/../../configs/algo/{a}.toml", env!("CARGO_MANIFEST_DIR"));
        let c = TrainConfig::from_toml_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
        assert_eq!(c.algo.name(), a);
        assert_eq!(
            c,
            TrainConfig {
                algo: c.algo,
                ..Default::default()
            },
            "{a}.toml changes nothing but the algorithm today"
        );
    }
}

/// configs/defaults.toml is the reference of every key: it must name each key the config
/// has (sections included) and give exactly the built-in defaults.
#[test]
fn defaults_toml_lists_every_key_with_its_builtin_default() {
    let p = format!("{}/../../configs/defaults.toml", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(&p).unwrap();
    let parsed = TrainConfig::from_toml_str(&text).unwrap();
    assert_eq!(
        parsed,
        TrainConfig::default(),
        "defaults.toml differs from the built-in defaults"
    );
    fn keys(prefix: &str, t: &toml::Table, out: &mut Vec<String>) {
        for (k, v) in t {
            let key = format!("{prefix}{k}");
            match v {
                toml::Value::Table(sub) => keys(&format!("{key}."), sub, out),
                _ => out.push(key),
            }
        }
    }
    let (mut listed, mut all) = (vec![], vec![]);
    keys("", &text.parse::<toml::Table>().unwrap(), &mut listed);
    keys(
        "",
        &TrainConfig::default()
            .to_toml_string()
            .parse::<toml::Table>()
            .unwrap(),
        &mut all,
    );
    listed.sort();
    all.sort();
    assert_eq!(listed, all, "defaults.toml must list every key");
}

/// Configs written before the per-algorithm sections (flat `lambda_scd`, `critic_hidden`, …)
/// still load, into the sections, and a flat `--set` key still overrides.
#[test]
fn flat_keys_of_older_configs_move_into_their_sections() {
    let old = "algo = \"hccl\"\nlambda_scd = 0.0\ncritic_hidden = 64\nassignment = \"nearest\"\nqmix_embed = 8\n";
    let c = TrainConfig::from_toml_str(old).unwrap();
    assert_eq!(c.hccl.lambda_scd, 0.0);
    assert_eq!(c.maddpg.critic_hidden, 64);
    assert_eq!(c.hccl.assignment, roundup_learn::Assignment::Nearest);
    assert_eq!(c.qmix.embed, 8);
    let set = TrainConfig::default()
        .with_overrides(&["lambda_tcd=0.5".into(), "hccl.lambda_gcd=0.3".into()])
        .unwrap();
    assert_eq!((set.hccl.lambda_tcd, set.hccl.lambda_gcd), (0.5, 0.3));
    let err = TrainConfig::default()
        .with_overrides(&["hccl.lambda_scd=-1".into()])
        .unwrap_err()
        .to_string();
    assert!(err.contains("hccl.lambda_scd"), "{err}");
}

/// Trains `cfg` on `scenario` into `root` without interruption.
fn train_to_end(
    cfg: &TrainConfig,
    scenario: &ScenarioConfig,
    root: &Path,
) -> roundup_learn::Result<RunSummary> {
    train(cfg, scenario, root, "test", &cpu_device(), &mut |_| {
        std::ops::ControlFlow::Continue(())
    })
}

/// The value of metric `name` at every episode of a run, in order.
fn series(csv: &str, name: &str) -> Vec<f64> {
    csv.lines()
        .filter_map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (f.len() == 4 && f[2] == name).then(|| f[3].parse().unwrap())
        })
        .collect()
}

#[test]
fn curriculum_and_teacher_episodes_follow_their_schedules() {
    let root = std::env::temp_dir().join(format!("roundup-schedule-{}", std::process::id()));
    let mut scenario = roundup_scenario("s2-simple-v1").unwrap();
    scenario.max_steps = 20;
    let cfg = TrainConfig {
        algo: Algo::Vdn,
        episodes: 6,
        warmup: 40,
        train_every: 1,
        batch_size: 16,
        buffer_size: 1000,
        eval_every: 3,
        eval_episodes: 1,
        final_eval_episodes: 1,
        checkpoint_every: 3,
        curriculum_episodes: 4,
        curriculum_perception_start: 0.1,
        teacher_every: 2,
        teacher_until: 4,
        ..Default::default()
    };
    let s = train_to_end(&cfg, &scenario, &root).unwrap();
    let csv = std::fs::read_to_string(s.run_dir.join("metrics.csv")).unwrap();
    let perception = series(&csv, "charts/target_perception");
    let want = [0.1, 0.2, 0.3, 0.4, 0.5, 0.5];
    assert_eq!(perception.len(), 6);
    for (p, w) in perception.iter().zip(want) {
        assert!((p - w).abs() < 1e-12, "{perception:?}");
    }
    assert_eq!(
        series(&csv, "charts/teacher"),
        [1.0, 0.0, 1.0, 0.0, 0.0, 0.0],
        "episodes 0 and 2 are the teacher's, none from episode 4 on"
    );
    // The evaluation scenario is the full task: the run directory records perception 0.5.
    let scen = std::fs::read_to_string(s.run_dir.join("scenario.resolved.toml")).unwrap();
    assert!(scen.contains("perception_range = 0.5"), "{scen}");
    let _ = std::fs::remove_dir_all(root);
}

#[test]
fn guided_starts_shrink_to_nothing_and_stay_within_the_schedule() {
    let cfg = TrainConfig {
        guide_episodes: 10,
        guide_steps: 50,
        ..Default::default()
    };
    // The cap falls linearly from guide_steps to 0; the draw scales it.
    assert_eq!(cfg.guide_head_start(0, 0.999), 49);
    assert_eq!(cfg.guide_head_start(5, 0.999), 24);
    assert_eq!(cfg.guide_head_start(0, 0.0), 0);
    assert_eq!(
        cfg.guide_head_start(10, 0.999),
        0,
        "over after guide_episodes"
    );
    let off = TrainConfig::default();
    assert_eq!(off.guide_head_start(0, 0.999), 0, "off by default");
    assert!(TrainConfig {
        guide_episodes: 5,
        guide_steps: 0,
        ..Default::default()
    }
    .validate()
    .unwrap_err()
    .to_string()
    .contains("guide_steps"));

    // In a run, every episode's logged head start is within its episode's cap, and the first
    // episodes (a head start as long as the episode) are the heuristic's: they round up
    // the wandering targets of the curriculum's start, which an untrained VDN never does.
    let root = std::env::temp_dir().join(format!("roundup-guide-{}", std::process::id()));
    let scenario = roundup_scenario("s2-simple-v1").unwrap();
    let cfg = TrainConfig {
        algo: Algo::Vdn,
        episodes: 8,
        warmup: 40,
        train_every: 1,
        batch_size: 16,
        buffer_size: 5000,
        eval_every: 8,
        eval_episodes: 1,
        final_eval_episodes: 1,
        checkpoint_every: 0,
        guide_episodes: 8,
        guide_steps: 400,
        ..Default::default()
    };
    let s = train_to_end(&cfg, &scenario, &root).unwrap();
    let csv = std::fs::read_to_string(s.run_dir.join("metrics.csv")).unwrap();
    let guided = series(&csv, "charts/guide_steps");
    let steps = series(&csv, "charts/episode_steps");
    let success = series(&csv, "charts/success");
    assert_eq!(guided.len(), 8);
    for (e, (g, t)) in guided.iter().zip(&steps).enumerate() {
        let cap = 400.0 * (1.0 - e as f64 / 8.0);
        assert!(
            *g <= cap.min(*t),
            "episode {e}: head start {g}, cap {cap}, steps {t}"
        );
    }
    let whole = guided
        .iter()
        .zip(&steps)
        .zip(&success)
        .filter(|((g, t), _)| g == t);
    let (n_whole, n_won) = whole.fold((0, 0), |(n, w), (_, s)| (n + 1, w + (*s == 1.0) as usize));
    assert!(n_whole >= 1, "{guided:?} {steps:?}");
    assert!(
        n_won * 2 >= n_whole,
        "the heuristic's whole episodes: {n_won}/{n_whole} won"
    );
    let _ = std::fs::remove_dir_all(root);
}

#[test]
fn a_warm_start_from_a_cloned_policy_acts_as_the_clone_and_bad_files_name_the_field() {
    use roundup_learn::imitate::{imitate, ImitateConfig};
    let root = std::env::temp_dir().join(format!("roundup-warm-{}", std::process::id()));
    std::fs::create_dir_all(&root).unwrap();
    let mut scenario = roundup_scenario("s2-simple-v1").unwrap();
    scenario.max_steps = 40;
    let model = root.join("bc.safetensors");
    let icfg = ImitateConfig {
        dagger_iters: 0,
        episodes: 2,
        steps: 20,
        batch_size: 32,
        eval_episodes: 4,
        ..Default::default()
    };
    let reports = imitate(&icfg, &scenario, &cpu_device(), Some(&model), &mut |_| {}).unwrap();
    // No update happens (warm-up = capacity), so the final evaluation is the clone's own.
    let cfg = TrainConfig {
        algo: Algo::Vdn,
        episodes: 1,
        warmup: 1000,
        train_every: 1,
        buffer_size: 1000,
        final_eval_episodes: 4,
        curriculum_episodes: 0,
        init_weights: model.display().to_string(),
        ..Default::default()
    };
    let s = train_to_end(&cfg, &scenario, &root).unwrap();
    assert_eq!(s.final_eval.mean_return, reports[0].eval.mean_return);
    assert_eq!(s.final_eval.success_rate, reports[0].eval.success_rate);
    // A file of another learner's shape is refused, naming the key.
    let qmix = TrainConfig {
        algo: Algo::Qmix,
        ..cfg.clone()
    };
    let err = train_to_end(&qmix, &scenario, &root)
        .unwrap_err()
        .to_string();
    assert!(err.contains("init_weights"), "{err}");
    let _ = std::fs::remove_dir_all(root);
}

#[test]
fn team_reward_reaches_the_updates_of_an_individual_reward_learner() {
    let root = std::env::temp_dir().join(format!("roundup-team-reward-{}", std::process::id()));
    let mut scenario = roundup_scenario("s2-simple-v3").unwrap();
    scenario.max_steps = 20;
    let td = |team_reward: f64| {
        let cfg = TrainConfig {
            algo: Algo::Idqn,
            episodes: 4,
            warmup: 40,
            train_every: 1,
            batch_size: 16,
            buffer_size: 1000,
            eval_every: 4,
            eval_episodes: 1,
            final_eval_episodes: 1,
            team_reward,
            ..Default::default()
        };
        let s = train_to_end(&cfg, &scenario, &root).unwrap();
        let csv = std::fs::read_to_string(s.run_dir.join("metrics.csv")).unwrap();
        (
            series(&csv, "losses/td"),
            series(&csv, "charts/episode_return"),
        )
    };
    let (own_td, own_ret) = td(0.0);
    let (team_td, team_ret) = td(1.0);
    assert!(!own_td.is_empty());
    assert_ne!(own_td, team_td, "the team's mean is what the TD errors see");
    // The first two episodes (the warm-up) are played before any update: the same returns.
    assert_eq!(own_ret[..2], team_ret[..2]);
    let _ = std::fs::remove_dir_all(root);
}

#[test]
fn unpin_exploration_thins_out_and_is_validated() {
    let cfg = TrainConfig {
        unpin_episodes: 10,
        ..Default::default()
    };
    assert!(cfg.is_unpin_episode(0, 0.999));
    assert!(cfg.is_unpin_episode(5, 0.4));
    assert!(!cfg.is_unpin_episode(5, 0.6));
    assert!(!cfg.is_unpin_episode(10, 0.0), "over after unpin_episodes");
    assert!(
        !TrainConfig::default().is_unpin_episode(0, 0.0),
        "off by default"
    );
    for (field, bad) in [
        (
            "unpin_after",
            TrainConfig {
                unpin_after: 0,
                ..cfg.clone()
            },
        ),
        (
            "unpin_reach",
            TrainConfig {
                unpin_reach: f64::NAN,
                ..cfg.clone()
            },
        ),
    ] {
        let e = bad.validate().unwrap_err().to_string();
        assert!(e.contains(field), "{e}");
    }

    // In a run the back-off overrides actions: with a wall margin of 1.9 every target counts
    // as pinned, so it fires at every step from the first on.
    let root = std::env::temp_dir().join(format!("roundup-unpin-{}", std::process::id()));
    let scenario = roundup_scenario("s2-simple-v3")
        .unwrap()
        .with_overrides(&["reward.round_wall_margin=1.9".to_string()])
        .unwrap();
    let cfg = TrainConfig {
        algo: Algo::Vdn,
        episodes: 6,
        warmup: 40,
        train_every: 1,
        batch_size: 16,
        buffer_size: 5000,
        eval_every: 6,
        eval_episodes: 1,
        final_eval_episodes: 1,
        checkpoint_every: 0,
        curriculum_episodes: 0,
        unpin_episodes: 1000,
        unpin_after: 1,
        unpin_steps: 200,
        unpin_reach: 10.0,
        ..Default::default()
    };
    let s = train_to_end(&cfg, &scenario, &root).unwrap();
    let csv = std::fs::read_to_string(s.run_dir.join("metrics.csv")).unwrap();
    let overrides = series(&csv, "charts/unpin_overrides");
    assert_eq!(overrides.len(), 6);
    // The first episode is always an unpin episode (probability 1 at episode 0).
    assert!(overrides[0] > 0.0, "{overrides:?}");
    std::fs::remove_dir_all(&root).ok();
}

#[test]
fn every_learner_trains_with_the_call_action_but_not_with_held_decisions() {
    let root = std::env::temp_dir().join(format!("roundup-call-{}", std::process::id()));
    let mut scenario = roundup_scenario("s2-simple-v3")
        .unwrap()
        .with_overrides(&["uav.backoff_call_steps=10".to_string()])
        .unwrap();
    scenario.max_steps = 30;
    for algo in Algo::ALL {
        let cfg = TrainConfig {
            algo,
            episodes: 2,
            warmup: 40,
            train_every: 1,
            batch_size: 16,
            buffer_size: 1000,
            eval_every: 2,
            eval_episodes: 2,
            final_eval_episodes: 2,
            ..Default::default()
        };
        let s = train_to_end(&cfg, &scenario, &root).unwrap();
        assert!(s.updates > 0, "{algo:?}");
        let csv = std::fs::read_to_string(s.run_dir.join("metrics.csv")).unwrap();
        assert!(csv.contains("charts/backoff_moves"), "{algo:?}");
    }
    let held = TrainConfig {
        action_repeat: 2,
        ..Default::default()
    };
    let e = train_to_end(&held, &scenario, &root)
        .unwrap_err()
        .to_string();
    assert!(e.contains("uav.backoff_call_steps"), "{e}");
    std::fs::remove_dir_all(&root).ok();
}
