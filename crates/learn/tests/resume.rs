//! `--resume`: a run stopped between checkpoints and resumed takes exactly the updates, logs
//! and weights of a run that was never stopped (issue 3: "resume gives the same next updates").

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use roundup_learn::trainer::{resume, train, RunSummary};
use roundup_learn::{cpu_device, Algo};

mod common;
use common::{go, tiny, train_stopped_after};

/// The metrics log without the wall-clock column (`charts/sps`), which no run repeats.
fn metrics_without_time(dir: &Path) -> Vec<String> {
    std::fs::read_to_string(dir.join("metrics.csv"))
        .unwrap()
        .lines()
        .filter(|l| !l.contains(",charts/sps,"))
        .map(String::from)
        .collect()
}

/// The tensors of a safetensors file by name (the header's metadata map has no fixed key
/// order, so the files are compared tensor by tensor, not byte by byte).
fn tensors(path: &Path) -> BTreeMap<String, (serde_json::Value, Vec<u8>)> {
    let bytes = std::fs::read(path).unwrap();
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let header: BTreeMap<String, serde_json::Value> =
        serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    let data = &bytes[8 + n..];
    header
        .into_iter()
        .filter(|(k, _)| k != "__metadata__")
        .map(|(k, v)| {
            let o = &v["data_offsets"];
            let (lo, hi) = (
                o[0].as_u64().unwrap() as usize,
                o[1].as_u64().unwrap() as usize,
            );
            (k, (v["shape"].clone(), data[lo..hi].to_vec()))
        })
        .collect()
}

fn assert_same_run(a: &RunSummary, b: &RunSummary, what: &str) {
    assert_eq!(a.final_eval, b.final_eval, "{what}: final evaluation");
    assert_eq!(a.updates, b.updates, "{what}: updates");
    assert_eq!(a.env_steps, b.env_steps, "{what}: env steps");
    let (ma, mb) = (
        metrics_without_time(&a.run_dir),
        metrics_without_time(&b.run_dir),
    );
    if let Some((x, y)) = ma.iter().zip(&mb).find(|(x, y)| x != y) {
        panic!("{what}: metrics.csv first differs at\n  {x}\n  {y}");
    }
    assert_eq!(ma.len(), mb.len(), "{what}: metrics.csv rows");
    assert_eq!(
        tensors(&a.run_dir.join("model.safetensors")),
        tensors(&b.run_dir.join("model.safetensors")),
        "{what}: final weights bit for bit"
    );
    assert_eq!(
        std::fs::read_to_string(a.run_dir.join("eval.jsonl")).unwrap(),
        std::fs::read_to_string(b.run_dir.join("eval.jsonl")).unwrap(),
        "{what}: eval.jsonl"
    );
}

fn root(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("roundup-resume-{name}-{}", std::process::id()))
}

#[test]
fn interrupted_then_resumed_equals_uninterrupted_for_every_algorithm() {
    let root = root("all");
    let d = cpu_device();
    for algo in Algo::ALL {
        let (cfg, scenario) = tiny(algo, 6);
        let straight = train(&cfg, &scenario, &root, "test", &d, &mut go).unwrap();
        // Stop after episode 3: the last checkpoint is episode 2, so episode 3 is redone.
        let (run_dir, episode) = train_stopped_after(&cfg, &scenario, &root, 3);
        assert_eq!(episode, 3);
        let resumed = resume(&run_dir, None, &d, &mut go).unwrap();
        assert_same_run(&straight, &resumed, algo.name());
    }
    let _ = std::fs::remove_dir_all(root);
}

#[test]
fn extending_a_finished_run_equals_training_longer_from_the_start() {
    let root = root("extend");
    let d = cpu_device();
    let (cfg6, scenario) = tiny(Algo::Vdn, 6);
    let straight = train(&cfg6, &scenario, &root, "test", &d, &mut go).unwrap();
    let (cfg4, _) = tiny(Algo::Vdn, 4);
    let short = train(&cfg4, &scenario, &root, "test", &d, &mut go).unwrap();
    let again = resume(&short.run_dir, None, &d, &mut go).unwrap_err();
    assert!(
        again.to_string().contains("already trained for 4 episodes"),
        "{again}"
    );
    let extended = resume(&short.run_dir, Some(6), &d, &mut go).unwrap();
    assert_same_run(&straight, &extended, "extended");
    let _ = std::fs::remove_dir_all(root);
}

#[test]
fn resuming_without_a_checkpoint_says_so() {
    let root = root("none");
    let (cfg, scenario) = tiny(Algo::Idqn, 6);
    // Stopped after episode 1, before the first checkpoint (episode 2).
    let (run_dir, _) = train_stopped_after(&cfg, &scenario, &root, 1);
    let msg = resume(&run_dir, None, &cpu_device(), &mut go)
        .unwrap_err()
        .to_string();
    assert!(msg.contains("no checkpoint to resume from"), "{msg}");
    let _ = std::fs::remove_dir_all(root);
}

#[test]
fn learned_targets_train_resume_and_reload() {
    let root = root("learned");
    let d = cpu_device();
    let (mut cfg, scenario) = tiny(Algo::Vdn, 6);
    cfg.targets = roundup_learn::TargetMode::Learned;
    let straight = train(&cfg, &scenario, &root, "test", &d, &mut go).unwrap();
    let scen = std::fs::read_to_string(straight.run_dir.join("scenario.resolved.toml")).unwrap();
    assert!(
        scen.contains("strategy = \"external\""),
        "learned targets are external"
    );
    let csv = std::fs::read_to_string(straight.run_dir.join("metrics.csv")).unwrap();
    assert!(
        csv.contains("targets/losses_td"),
        "the target learner trains"
    );
    // Interrupted and resumed: the UAV and target sides both continue exactly.
    let (run_dir, _) = train_stopped_after(&cfg, &scenario, &root, 3);
    let resumed = resume(&run_dir, None, &d, &mut go).unwrap();
    assert_same_run(&straight, &resumed, "learned targets");
    assert_eq!(
        tensors(&straight.run_dir.join("model_targets.safetensors")),
        tensors(&resumed.run_dir.join("model_targets.safetensors")),
        "target weights"
    );
    // Reloaded UAV and target learners reproduce the final evaluation.
    let (_, scen2, learner, targets) =
        roundup_learn::trainer::load_trained(&straight.run_dir, &d).unwrap();
    let ev = roundup_learn::trainer::evaluate_with(
        learner.as_ref(),
        targets.as_deref(),
        &scen2,
        cfg.final_eval_episodes,
    )
    .unwrap();
    assert_eq!(ev, straight.final_eval);
    let _ = std::fs::remove_dir_all(root);
}

#[test]
fn action_repeat_runs_resume_exactly_and_decide_every_k_steps() {
    let root = root("repeat");
    let d = cpu_device();
    let (mut cfg, scenario) = tiny(Algo::Vdn, 6);
    cfg.action_repeat = 3;
    let straight = train(&cfg, &scenario, &root, "test", &d, &mut go).unwrap();
    assert_eq!(straight.env_steps, 6 * 25, "every step is still simulated");
    let (run_dir, _) = train_stopped_after(&cfg, &scenario, &root, 3);
    let resumed = resume(&run_dir, None, &d, &mut go).unwrap();
    assert_same_run(&straight, &resumed, "action_repeat = 3");
    // A repeat of 1 is the plain loop: the same run as the default config.
    let (plain, _) = tiny(Algo::Vdn, 6);
    let mut one = plain.clone();
    one.action_repeat = 1;
    let a = train(&plain, &scenario, &root, "test", &d, &mut go).unwrap();
    let b = train(&one, &scenario, &root, "test", &d, &mut go).unwrap();
    assert_same_run(&a, &b, "action_repeat = 1");
    let _ = std::fs::remove_dir_all(root);
}

/// Packed (`roundup pack`), the run's replay is a few actions a row; the copy resumes on a
/// machine without the original, exactly as the run that was never stopped.
#[test]
fn a_packed_run_resumes_elsewhere_as_if_never_stopped() {
    use roundup_learn::replay_pack::{pack_run, PACK_FILE};
    let root = root("pack");
    let d = cpu_device();
    // 60 rows of up-to-25-step episodes: wrapped by the checkpoint after episode 4, so the
    // oldest episode is kept as rows and the rest replayed; 10 000 rows: never wrapped.
    for (algo, buffer) in [(Algo::Vdn, 60), (Algo::Vdn, 10_000), (Algo::Hccl, 60)] {
        let (mut cfg, scenario) = tiny(algo, 8);
        cfg.buffer_size = buffer;
        let what = format!("{} with {buffer} rows", algo.name());
        let straight = train(&cfg, &scenario, &root, "test", &d, &mut go).unwrap();
        let (run_dir, _) = train_stopped_after(&cfg, &scenario, &root, 5);
        let packed = pack_run(&run_dir, &root.join("carried")).unwrap();
        assert_eq!(packed.episodes_done, 4, "{what}");
        assert!(
            packed.pack_bytes < packed.replay_bytes,
            "{what}: {packed:?}"
        );
        let ck = packed.dir.join("checkpoint");
        assert!(ck.join(PACK_FILE).is_file() && !ck.join("replay.bin").exists());
        std::fs::remove_dir_all(&run_dir).unwrap(); // the machine that trained it is gone
        let resumed = resume(&packed.dir, None, &d, &mut go).unwrap();
        assert_same_run(&straight, &resumed, &what);
    }
    let _ = std::fs::remove_dir_all(root);
}

#[test]
fn a_damaged_pack_is_refused_and_the_copy_left_as_it_was() {
    use roundup_learn::replay_pack::{pack_run, PACK_FILE};
    let root = root("badpack");
    let (mut cfg, scenario) = tiny(Algo::Vdn, 8);
    cfg.buffer_size = 60;
    let (run_dir, _) = train_stopped_after(&cfg, &scenario, &root, 5);
    let packed = pack_run(&run_dir, &root.join("carried")).unwrap();
    let p = packed.dir.join("checkpoint").join(PACK_FILE);
    let mut bytes = std::fs::read(&p).unwrap();
    // The last byte is an action of the newest episode: a different action replays otherwise.
    let last = bytes.len() - 1;
    bytes[last] = (bytes[last] + 1) % 5;
    std::fs::write(&p, &bytes).unwrap();
    let metrics = std::fs::read(packed.dir.join("metrics.csv")).unwrap();
    let msg = resume(&packed.dir, None, &cpu_device(), &mut go)
        .unwrap_err()
        .to_string();
    assert!(msg.contains("replay pack"), "{msg}");
    assert_eq!(
        std::fs::read(packed.dir.join("metrics.csv")).unwrap(),
        metrics,
        "nothing was cut"
    );
    // Learned targets are not packed (their replay is not rebuilt): refused, naming the key.
    cfg.targets = roundup_learn::TargetMode::Learned;
    let (learned, _) = train_stopped_after(&cfg, &scenario, &root, 3);
    let msg = pack_run(&learned, &root.join("carried"))
        .unwrap_err()
        .to_string();
    assert!(msg.contains("targets") && msg.contains("scripted"), "{msg}");
    let _ = std::fs::remove_dir_all(root);
}
