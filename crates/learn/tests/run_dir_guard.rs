//! Run directories that cannot be damaged (issue 11): one process at a time, checkpoints
//! verified before use, short logs refused (not padded), a refused resume changes nothing,
//! and runs too big for memory refused before anything is allocated.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use roundup_learn::run::{Manifest, RunLock};
use roundup_learn::trainer::{load_trained, resume, train};
use roundup_learn::{cpu_device, Algo};

mod common;
use common::{go, tiny, train_stopped_after};

fn root(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("roundup-guard-{name}-{}", std::process::id()))
}

/// A VDN run stopped after episode 3 (its last checkpoint is episode 2).
fn interrupted_run(root: &Path) -> PathBuf {
    let (cfg, scenario) = tiny(Algo::Vdn, 6);
    train_stopped_after(&cfg, &scenario, root, 3).0
}

/// Every file of a directory tree, by relative path.
fn snapshot(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.insert(
                    p.strip_prefix(dir).unwrap().to_path_buf(),
                    std::fs::read(&p).unwrap(),
                );
            }
        }
    }
    out
}

fn flip_byte(path: &Path) -> Vec<u8> {
    let orig = std::fs::read(path).unwrap();
    let mut bytes = orig.clone();
    let at = bytes.len() / 2;
    bytes[at] ^= 0xA5;
    std::fs::write(path, &bytes).unwrap();
    orig
}

#[test]
fn a_run_directory_in_use_is_refused_with_the_holders_pid() {
    let root = root("lock");
    let dir = interrupted_run(&root);
    let held = RunLock::acquire(&dir).unwrap();
    let before = snapshot(&dir);
    let msg = resume(&dir, None, &cpu_device(), &mut go)
        .unwrap_err()
        .to_string();
    assert!(msg.contains("in use by another roundup process"), "{msg}");
    assert_eq!(snapshot(&dir), before, "a refused resume changes nothing");
    drop(held);
    resume(&dir, None, &cpu_device(), &mut go).expect("free again once released");
    let _ = std::fs::remove_dir_all(root);
}

#[test]
fn a_log_shorter_than_its_checkpoint_is_refused_not_padded() {
    let root = root("short");
    let dir = interrupted_run(&root);
    for log in ["metrics.csv", "eval.jsonl"] {
        let p = dir.join(log);
        let orig = std::fs::read(&p).unwrap();
        std::fs::write(&p, &orig[..orig.len() / 4]).unwrap();
        let before = snapshot(&dir);
        let msg = resume(&dir, Some(8), &cpu_device(), &mut go)
            .unwrap_err()
            .to_string();
        assert!(
            msg.contains(log) && msg.contains("fewer than the checkpoint recorded"),
            "{msg}"
        );
        assert_eq!(
            snapshot(&dir),
            before,
            "{log}: nothing written, not even the new episode count"
        );
        std::fs::write(&p, orig).unwrap();
    }
    let _ = std::fs::remove_dir_all(root);
}

#[test]
fn a_flipped_byte_in_any_checkpointed_file_is_named_and_changes_nothing() {
    let root = root("flip");
    let dir = interrupted_run(&root);
    let ck = dir.join("checkpoint");
    let manifest = Manifest::read(&dir, &ck).unwrap();
    let files: Vec<String> = manifest.files.keys().cloned().collect();
    assert!(
        files.iter().any(|f| f.ends_with("replay.bin"))
            && files.iter().any(|f| f == "config.resolved.toml")
            && files.iter().any(|f| f == "scenario.resolved.toml")
            && files.iter().any(|f| f == "model.safetensors")
            && files.len() >= 6,
        "the manifest covers the checkpoint, configs and model: {files:?}"
    );
    for rel in &files {
        let p = dir.join(rel);
        let orig = flip_byte(&p);
        let before = snapshot(&dir);
        let err = if rel.starts_with("model") {
            load_trained(&dir, &cpu_device()).err().unwrap().to_string()
        } else {
            resume(&dir, Some(8), &cpu_device(), &mut go)
                .unwrap_err()
                .to_string()
        };
        assert!(
            err.contains(rel.as_str()) && err.contains("damaged"),
            "{rel}: {err}"
        );
        assert_eq!(snapshot(&dir), before, "{rel}: the refusal changed the run");
        std::fs::write(&p, orig).unwrap();
    }
    // Restored, it resumes.
    resume(&dir, None, &cpu_device(), &mut go).unwrap();
    let _ = std::fs::remove_dir_all(root);
}

#[test]
fn an_edited_scenario_is_not_taken_silently_by_resume() {
    let root = root("edit");
    let dir = interrupted_run(&root);
    let p = dir.join("scenario.resolved.toml");
    let text = std::fs::read_to_string(&p).unwrap();
    let edited = text.replace("perception_range = 0.5", "perception_range = 0.9");
    assert_ne!(text, edited);
    std::fs::write(&p, edited).unwrap();
    let msg = resume(&dir, None, &cpu_device(), &mut go)
        .unwrap_err()
        .to_string();
    assert!(msg.contains("scenario.resolved.toml"), "{msg}");
    let _ = std::fs::remove_dir_all(root);
}

#[test]
fn extending_a_run_records_the_new_config_in_the_manifest() {
    let root = root("extend");
    let (cfg, scenario) = tiny(Algo::Vdn, 2);
    let done = train(&cfg, &scenario, &root, "test", &cpu_device(), &mut go).unwrap();
    resume(&done.run_dir, Some(4), &cpu_device(), &mut go).unwrap();
    // The config now says 4 episodes and still verifies (eval and a further extension work).
    load_trained(&done.run_dir, &cpu_device()).unwrap();
    resume(&done.run_dir, Some(5), &cpu_device(), &mut go).unwrap();
    let _ = std::fs::remove_dir_all(root);
}

#[test]
fn the_memory_estimate_refuses_before_allocating() {
    let root = root("memory");
    let (mut cfg, scenario) = tiny(Algo::Vdn, 2);
    for (key, value) in [
        ("buffer_size", 100_000_000_000usize),
        ("hidden", 1_000_000_000),
    ] {
        let mut c = cfg.clone();
        match key {
            "buffer_size" => c.buffer_size = value,
            _ => c.hidden = value,
        }
        let msg = train(&c, &scenario, &root, "test", &cpu_device(), &mut go)
            .unwrap_err()
            .to_string();
        assert!(
            msg.contains("estimated") && msg.contains("GiB"),
            "{key}: {msg}"
        );
        assert!(!root.exists(), "{key}: no run directory is left behind");
    }
    // An explicit limit applies too.
    cfg.max_memory_mib = 1;
    cfg.buffer_size = 100_000;
    let msg = train(&cfg, &scenario, &root, "test", &cpu_device(), &mut go)
        .unwrap_err()
        .to_string();
    assert!(msg.contains("max_memory_mib"), "{msg}");
}

/// Regression (CI, resume.rs under load): a lock released a moment later — as when a forked
/// child (`git rev-parse`) briefly holds the inherited descriptor — was refused at once.
#[test]
fn a_lock_released_a_moment_later_is_waited_for_not_refused() {
    let dir = root("brief");
    std::fs::create_dir_all(&dir).unwrap();
    let held = RunLock::acquire(&dir).unwrap();
    let releaser = std::thread::spawn(move || {
        std::thread::sleep(std::time::Duration::from_millis(300));
        drop(held);
    });
    let started = std::time::Instant::now();
    let again = RunLock::acquire(&dir);
    releaser.join().unwrap();
    assert!(again.is_ok(), "{:?}", again.err().map(|e| e.to_string()));
    assert!(
        started.elapsed().as_millis() >= 200,
        "it did wait for the holder"
    );
    let _ = std::fs::remove_dir_all(dir);
}

/// Regression (issue 39): `eval` of a run still training sometimes called the model
/// "damaged or changed after the checkpoint": it read the model between its rename and the
/// new checksums. While the run's lock is held the load is tried again; without it, a
/// mismatch is damage and is said at once.
#[test]
fn eval_of_a_run_being_trained_waits_out_its_checkpoint() {
    let root = root("held");
    let (cfg, scenario) = tiny(Algo::Vdn, 2);
    let dir = train(&cfg, &scenario, &root, "test", &cpu_device(), &mut go)
        .unwrap()
        .run_dir;
    let model = dir.join("model.safetensors");
    let orig = flip_byte(&model);
    let trainer = RunLock::acquire(&dir).unwrap(); // a trainer in the middle of a checkpoint
    assert!(RunLock::held(&dir));
    let finisher = {
        let (model, orig) = (model.clone(), orig.clone());
        std::thread::spawn(move || {
            std::thread::sleep(std::time::Duration::from_millis(600));
            std::fs::write(&model, orig).unwrap(); // ... and its checksums agree again
        })
    };
    load_trained(&dir, &cpu_device()).unwrap();
    finisher.join().unwrap();
    drop(trainer);
    assert!(!RunLock::held(&dir));
    flip_byte(&model);
    let t0 = std::time::Instant::now();
    let err = load_trained(&dir, &cpu_device()).err().unwrap().to_string();
    assert!(err.contains("damaged"), "{err}");
    assert!(
        t0.elapsed().as_secs_f64() < 2.0,
        "no run holds the lock: no waiting"
    );
    let _ = std::fs::remove_dir_all(root);
}
