//! Parity with the reference `mpe2` 1.1.1 `simple_tag`: every trace written by
//! `scripts/mpe_parity.py` (from mpe2 itself) is replayed on `MpeTag` from the same
//! initial state with the same actions; positions, velocities, observations and rewards
//! must agree at every step. `MPE_PARITY_DIR` points at fresh traces (default: the
//! committed fixtures).

use roundup_env::mpe_tag::{MpeTag, MpeTagConfig};
use serde_json::Value;

fn pairs(v: &Value) -> Vec<[f64; 2]> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|p| [p[0].as_f64().unwrap(), p[1].as_f64().unwrap()])
        .collect()
}

fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

#[test]
fn mpe_tag_matches_mpe2_traces() {
    let dir = std::env::var("MPE_PARITY_DIR")
        .unwrap_or_else(|_| concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/mpe_tag").into());
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "json"))
        .collect();
    files.sort();
    assert!(files.len() >= 5, "expected mpe2 traces in {dir}");
    let mut worst = (0.0f64, 0.0f64, 0.0f64);
    for f in &files {
        let t: Value = serde_json::from_str(&std::fs::read_to_string(f).unwrap()).unwrap();
        let cfg = MpeTagConfig {
            adversaries: t["adversaries"].as_u64().unwrap() as usize,
            good: t["good"].as_u64().unwrap() as usize,
            obstacles: t["obstacles"].as_u64().unwrap() as usize,
            max_cycles: 25,
        };
        let continuous = t["continuous"].as_bool().unwrap();
        let mut env = MpeTag::new(cfg).unwrap();
        env.set_state(
            &pairs(&t["agent_pos"]),
            &pairs(&t["agent_vel"]),
            &pairs(&t["landmark_pos"]),
        )
        .unwrap();
        let n = env.n_agents();
        for (s, step) in t["steps"].as_array().unwrap().iter().enumerate() {
            let truncated = if continuous {
                let acts: Vec<[f64; 5]> = step["actions"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|a| {
                        let v = floats(a);
                        [v[0], v[1], v[2], v[3], v[4]]
                    })
                    .collect();
                env.step_continuous(&acts).unwrap()
            } else {
                let acts: Vec<u8> = step["actions"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|a| a.as_u64().unwrap() as u8)
                    .collect();
                env.step_discrete(&acts).unwrap()
            };
            assert_eq!(
                truncated,
                step["truncated"].as_bool().unwrap(),
                "{} step {s}: truncation",
                f.display()
            );
            let want_pos = pairs(&step["agent_pos"]);
            let want_vel = pairs(&step["agent_vel"]);
            for i in 0..n {
                for a in 0..2 {
                    let dp = (env.positions()[i][a] - want_pos[i][a]).abs();
                    let dv = (env.velocities()[i][a] - want_vel[i][a]).abs();
                    worst.0 = worst.0.max(dp.max(dv));
                    assert!(dp < 1e-9 && dv < 1e-9, "{} step {s} agent {i} axis {a}: pos/vel differ by {dp:e}/{dv:e} (got {:?} {:?}, want {:?} {:?})", f.display(), env.positions()[i], env.velocities()[i], want_pos[i], want_vel[i]);
                }
                let want_obs = floats(&step["obs"][i]);
                let got = env.obs(i);
                assert_eq!(
                    got.len(),
                    want_obs.len(),
                    "{} agent {i}: observation size",
                    f.display()
                );
                for (k, (g, w)) in got.iter().zip(&want_obs).enumerate() {
                    let d = (*g as f64 - w).abs();
                    worst.1 = worst.1.max(d);
                    assert!(
                        d <= 1e-6 * w.abs().max(1.0),
                        "{} step {s} agent {i} obs[{k}]: {g} vs {w}",
                        f.display()
                    );
                }
                let wr = step["rewards"][i].as_f64().unwrap();
                let dr = (env.rewards()[i] - wr).abs();
                worst.2 = worst.2.max(dr);
                assert!(
                    dr < 1e-9,
                    "{} step {s} agent {i}: reward {} vs {wr}",
                    f.display(),
                    env.rewards()[i]
                );
            }
        }
    }
    println!(
        "mpe2 parity: {} traces, max |Δ| pos/vel {:.1e}, obs {:.1e}, reward {:.1e}",
        files.len(),
        worst.0,
        worst.1,
        worst.2
    );
}
