//! The `roundup` binary: outputs users and scripts rely on, and clear errors.

use std::process::Command;

fn roundup(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_roundup"))
        .args(args)
        .output()
        .expect("run roundup")
}

/// The stdout of a run that must have succeeded (its stderr in the failure message).
fn success_stdout(out: std::process::Output) -> String {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

#[test]
fn simulate_json_last_line_has_the_documented_keys() {
    let out = roundup(&[
        "simulate",
        "--scenario",
        "s2-simple-v0",
        "--policy",
        "heuristic",
        "--episodes",
        "6",
        "--seed",
        "0",
        "--json",
    ]);
    let text = success_stdout(out);
    let last = text.lines().last().unwrap();
    let v: serde_json::Value = serde_json::from_str(last).unwrap();
    for key in [
        "scenario",
        "policy",
        "episodes",
        "success_rate",
        "mean_steps",
        "mean_return",
    ] {
        assert!(v.get(key).is_some(), "missing `{key}` in {last}");
    }
    assert_eq!(v["episodes"], 6);
    let sr = v["success_rate"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&sr));
}

#[test]
fn simulate_is_reproducible() {
    let args = [
        "simulate",
        "--policy",
        "random",
        "--episodes",
        "4",
        "--seed",
        "11",
        "--json",
    ];
    let a = String::from_utf8(roundup(&args).stdout).unwrap();
    let b = String::from_utf8(roundup(&args).stdout).unwrap();
    assert_eq!(a.lines().last(), b.lines().last());
}

#[test]
fn unknown_scenario_is_a_clear_error() {
    let out = roundup(&["simulate", "--scenario", "nope-v0", "--episodes", "1"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("unknown scenario `nope-v0`") && err.contains("s2-simple-v0"),
        "{err}"
    );
}

#[test]
fn bad_override_names_the_field() {
    let out = roundup(&["simulate", "--set", "uavs=2", "--episodes", "1"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("`uavs`") && err.contains(">= 3"), "{err}");
    let out = roundup(&["simulate", "--set", "target.speed=2", "--episodes", "1"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("unknown key `speed`"),
        "{err}"
    );
}

#[test]
fn render_writes_png_svg_and_gif() {
    let dir = std::env::temp_dir().join(format!("roundup-render-{}", std::process::id()));
    let out = roundup(&[
        "simulate",
        "--episodes",
        "1",
        "--render",
        dir.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for (f, magic) in [
        ("trajectory.png", &b"\x89PNG"[..]),
        ("episode.gif", &b"GIF8"[..]),
        ("trajectory.svg", &b"<svg"[..]),
    ] {
        let bytes = std::fs::read(dir.join(f)).unwrap();
        assert!(bytes.len() > 1000, "{f} is too small");
        assert!(
            bytes.windows(magic.len()).take(64).any(|w| w == magic),
            "{f} is not what it claims"
        );
    }
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn scenarios_lists_every_registered_id() {
    let out = roundup(&["scenarios"]);
    let text = String::from_utf8(out.stdout).unwrap();
    for id in [
        "s2-simple-v0",
        "s2-complex-v0",
        "s3-simple-v0",
        "mpe-tag-v0",
    ] {
        assert!(text.contains(id), "{id} missing");
    }
}

/// The campaign script's default scenario and the CLI's are one: a switch of the default
/// (`registry::DEFAULT_SCENARIO`) that forgets `scripts/reproduce.sh` fails here.
#[test]
fn reproduce_script_defaults_to_the_registry_default_scenario() {
    let script = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../scripts/reproduce.sh"
    ))
    .unwrap();
    let default = roundup_env::registry::DEFAULT_SCENARIO;
    assert!(
        script.contains(&format!("default_scenario={default} ")),
        "scripts/reproduce.sh must default to {default}"
    );
    let help = String::from_utf8(roundup(&["train", "--help"]).stdout).unwrap();
    assert!(
        help.contains(&format!("else {default}, the registry's default")),
        "{help}"
    );
    // What `train` runs when no flag or config names a scenario.
    let out = std::env::temp_dir().join(format!("roundup-cli-defscen-{}", std::process::id()));
    let run = tiny_run(&out);
    let name = std::path::Path::new(&run)
        .file_name()
        .unwrap()
        .to_string_lossy()
        .to_string();
    assert!(name.starts_with(&format!("{default}__")), "{name}");
    let _ = std::fs::remove_dir_all(out);
}

/// `run_job.sh` compares a job's update rate with its runs' and records': a job that names no
/// rate asks the built-in default, so the script's idea of it must be `TrainConfig`'s (issue
/// 37 moved it from 1 to 2), and the campaign's jobs all name theirs.
#[test]
fn campaign_scripts_know_the_built_in_update_rate() {
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/../..");
    let every = roundup_learn::config::TrainConfig::default().train_every;
    let job = std::fs::read_to_string(format!("{root}/scripts/run_job.sh")).unwrap();
    assert!(
        job.contains(&format!("want_every=${{want_every:-{every}}}")),
        "scripts/run_job.sh must default to train_every = {every}"
    );
    let campaign = std::fs::read_to_string(format!("{root}/scripts/reproduce.sh")).unwrap();
    assert!(campaign.contains(&format!("\ndefault_every={every} ")));
    let defaults = std::fs::read_to_string(format!("{root}/configs/defaults.toml")).unwrap();
    assert!(defaults.contains(&format!("\ntrain_every = {every} ")));
    let dry = Command::new("bash")
        .arg(format!("{root}/scripts/reproduce.sh"))
        .env("DRY", "1")
        .env(
            "PARTS",
            "table3 v0 scenarios learned regime long ablations paper issue36",
        )
        .output()
        .unwrap();
    let listed = String::from_utf8(dry.stdout).unwrap();
    let jobs: Vec<&str> = listed
        .lines()
        .filter(|l| l.contains("--episodes"))
        .collect();
    assert!(jobs.len() > 100, "{listed}");
    for j in jobs {
        assert!(j.contains("train_every="), "a job without its rate: {j}");
    }
}

/// `bash scripts/NAME`; add its arguments and environment.
fn script(name: &str) -> Command {
    let mut cmd = Command::new("bash");
    cmd.arg(format!(
        "{}/../../scripts/{name}",
        env!("CARGO_MANIFEST_DIR")
    ));
    cmd
}

/// `bash scripts/run_job.sh BIN OUT ALGO SEED` (the campaign's job runner); add the job's
/// arguments and environment.
fn run_job(bin: &str, out: &std::path::Path, algo: &str, seed: &str) -> Command {
    let mut cmd = script("run_job.sh");
    cmd.arg(bin).arg(out).args([algo, seed]);
    cmd
}

/// A run (or record) directory of VDN seed 0 under `parent` with only a config made at
/// `train_every`.
fn stub_vdn_run(parent: &std::path::Path, train_every: usize) -> std::path::PathBuf {
    let run = parent.join("s2-simple-v4__vdn__0__1");
    std::fs::create_dir_all(&run).unwrap();
    std::fs::write(
        run.join("config.resolved.toml"),
        format!("seed = 0\ntrain_every = {train_every}\n"),
    )
    .unwrap();
    run
}

/// Regression: when the campaign moved its learners to one update regime, `run_job.sh` found
/// the old regime's record of the same algo and seed and skipped the job as done. A record (or
/// a run) made at another `train_every` is now an error that names both, not a skip.
#[test]
fn run_job_refuses_a_record_made_at_another_update_regime() {
    let dir = std::env::temp_dir().join(format!("roundup-cli-runjob-{}", std::process::id()));
    let record = stub_vdn_run(&dir.join("archive"), 1);
    std::fs::write(record.join("summary.json"), "{}").unwrap();
    let job = |every: Option<&str>| {
        let mut cmd = run_job("/bin/false", &dir.join("out"), "vdn", "0");
        if let Some(every) = every {
            cmd.args(["--set", every]);
        }
        cmd.env("ARCHIVE", dir.join("archive")).output().unwrap()
    };
    let other = job(Some("train_every=4"));
    let said = String::from_utf8_lossy(&other.stdout).to_string();
    assert!(!other.status.success(), "{said}");
    assert!(said.contains("train_every = 1, the job asks 4"), "{said}");
    let same = job(Some("train_every=1"));
    let said = String::from_utf8_lossy(&same.stdout).to_string();
    assert!(same.status.success() && said.starts_with("skip"), "{said}");
    // A job that names no rate asks the built-in default (2 since issue 37), not the record's.
    let unnamed = job(None);
    let said = String::from_utf8_lossy(&unnamed.stdout).to_string();
    assert!(!unnamed.status.success(), "{said}");
    assert!(said.contains("train_every = 1, the job asks 2"), "{said}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Whether some process holds `lock` (flock(1) cannot take it without waiting).
fn lock_is_held(lock: &std::path::Path) -> bool {
    !Command::new("flock")
        .arg("-n")
        .arg(lock)
        .arg("true")
        .status()
        .unwrap()
        .success()
}

/// A process holding `lock` for 30 s, as a training process holds its run's; returned once
/// the lock is held. Kill it when done.
fn hold_lock(lock: &std::path::Path) -> std::process::Child {
    let holder = Command::new("flock")
        .arg(lock)
        .args(["sleep", "30"])
        .spawn()
        .unwrap();
    let t = std::time::Instant::now();
    while !lock_is_held(lock) && t.elapsed().as_secs() < 10 {
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    holder
}

/// Regression: a second lane given the same job found the run a first one was training, saw
/// no checkpoint yet, and removed the directory from under the live process (HCCL seed 3,
/// 2026-12-23). A run whose lock is held is now refused and left as it is.
#[test]
fn run_job_leaves_a_run_that_another_process_is_training() {
    if Command::new("flock").arg("--version").output().is_err() {
        eprintln!("no flock(1) here: the script skips the check, and so does this test");
        return;
    }
    let dir = std::env::temp_dir().join(format!("roundup-cli-busy-{}", std::process::id()));
    let run = stub_vdn_run(&dir.join("out"), 2);
    std::fs::write(run.join("lock"), "").unwrap();
    // The lock held, as a training process holds it, while the job runs.
    let mut holder = hold_lock(&run.join("lock"));
    let job = run_job("/bin/false", &dir.join("out"), "vdn", "0")
        .args(["--set", "train_every=2"])
        .output()
        .unwrap();
    holder.kill().unwrap();
    holder.wait().unwrap();
    let said = String::from_utf8_lossy(&job.stdout).to_string();
    assert!(!job.status.success(), "{said}");
    assert!(said.contains("being trained by another process"), "{said}");
    assert!(
        run.join("config.resolved.toml").exists(),
        "the run was removed"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `STATUS=1 scripts/reproduce.sh` tells each job's state from what is on disk (a record, a
/// run whose lock a live process holds, a checkpoint, a packed carry, nothing), estimates the
/// time left from the running process's rate and the records' wall times, and changes nothing:
/// the held lock stays held, and no campaign binary is built or copied.
#[test]
fn campaign_status_tells_recorded_running_stopped_carried_and_queued_jobs_apart() {
    if Command::new("flock").arg("--version").output().is_err() {
        eprintln!("no flock(1) here to hold a run's lock as training does: skipped");
        return;
    }
    let dir = std::env::temp_dir().join(format!("roundup-cli-status-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let run = |tree: &str, seed: usize| {
        let d = dir
            .join(tree)
            .join(format!("table3_every2/vdn/s2-simple-v4__vdn__{seed}__1"));
        std::fs::create_dir_all(&d).unwrap();
        std::fs::write(
            d.join("config.resolved.toml"),
            "episodes = 100\ntrain_every = 2\n",
        )
        .unwrap();
        d
    };
    let record = run("records", 0);
    std::fs::write(
        record.join("summary.json"),
        r#"{"algo": "vdn", "scenario": "s2-simple-v4", "episodes": 100, "wall_s": 3600,
            "final_eval": {"success_rate": 0.525}}"#,
    )
    .unwrap();
    // Seed 1 trains: 40 episodes of 100 steps at 50 steps/s, 2 s an episode.
    let running = run("runs", 1);
    let mut csv = String::from("env_step,episode,name,value\n");
    for e in 1..=40 {
        csv += &format!(
            "{0},{e},charts/episode_steps,100\n{0},{e},charts/sps,50\n",
            e * 100
        );
    }
    std::fs::write(running.join("metrics.csv"), csv).unwrap();
    std::fs::write(running.join("lock"), "").unwrap();
    for (tree, seed, done) in [("runs", 2, 50), ("carry", 3, 75)] {
        let d = run(tree, seed).join("checkpoint");
        std::fs::create_dir_all(&d).unwrap();
        std::fs::write(
            d.join("trainer.json"),
            format!(r#"{{"episodes_done": {done}}}"#),
        )
        .unwrap();
    }
    let mut holder = hold_lock(&running.join("lock"));
    let status = script("reproduce.sh")
        .envs([
            ("STATUS", "1"),
            ("PARTS", "table3_every2"),
            ("ALGOS", "vdn"),
            ("EPISODES", "100"),
        ])
        .env("OUT", dir.join("runs"))
        .env("RECORDS", dir.join("records"))
        .env("CARRY_ROOT", dir.join("carry"))
        .output()
        .unwrap();
    let still_held = lock_is_held(&running.join("lock"));
    holder.kill().unwrap();
    holder.wait().unwrap();
    let said = String::from_utf8_lossy(&status.stdout).to_string();
    assert!(
        status.status.success(),
        "{said}{}",
        String::from_utf8_lossy(&status.stderr)
    );
    let line = |seed: usize| {
        said.lines()
            .find(|l| l.contains(&format!(" vdn s{seed} ")))
            .unwrap_or_else(|| panic!("no line for seed {seed}: {said}"))
    };
    assert!(
        line(0).starts_with("recorded") && line(0).ends_with("52.5 %"),
        "{said}"
    );
    // 60 episodes left at 2 s each; the records say 3600 s for 100 episodes.
    assert!(
        line(1).starts_with("running") && line(1).contains("episode 40/100"),
        "{said}"
    );
    assert!(
        line(1).contains("~2 min left") && line(1).contains("median: ~36 min"),
        "{said}"
    );
    assert!(
        line(2).starts_with("stopped") && line(2).contains("episode 50"),
        "{said}"
    );
    assert!(line(2).contains("~30 min (median of 1 recorded)"), "{said}");
    assert!(
        line(3).starts_with("carried") && line(3).contains("episode 75"),
        "{said}"
    );
    assert!(line(3).contains("~15 min"), "{said}");
    assert!(
        line(4).starts_with("queued") && line(4).contains("~1 h 00 min"),
        "{said}"
    );
    assert!(
        said.contains("5 jobs: 1 recorded, 1 running, 1 stopped, 1 carried, 1 queued"),
        "{said}"
    );
    // 120 + 1800 + 900 + 3600 s
    assert!(
        said.contains("~1.8 lane-hours, ~0.9 h at 2 lanes"),
        "{said}"
    );
    assert!(still_held, "the status took the running job's lock");
    assert!(
        !dir.join("runs/bin").exists(),
        "the status made a campaign binary"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `run_job.sh` extends a finished run shorter than the job's `--episodes` (from a copy when
/// the run lives elsewhere, `EXTEND_FROM`), leaves the source as it was, and skips the
/// extended run the next time.
#[test]
fn run_job_extends_a_shorter_finished_run_from_a_copy() {
    let dir = std::env::temp_dir().join(format!("roundup-cli-extend-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let small = [
        "--set",
        "warmup=50",
        "--set",
        "batch_size=8",
        "--set",
        "eval_every=1",
        "--set",
        "eval_episodes=1",
        "--set",
        "final_eval_episodes=1",
    ];
    let job = |out: &str, episodes: &str, extend_from: Option<&std::path::Path>| {
        let mut cmd = run_job(env!("CARGO_BIN_EXE_roundup"), &dir.join(out), "idqn", "0");
        cmd.args(["--episodes", episodes]).args(small);
        if let Some(from) = extend_from {
            cmd.env("EXTEND_FROM", from);
        }
        let o = cmd.output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stdout));
        String::from_utf8_lossy(&o.stdout).to_string()
    };
    let episodes_of = |out: &str| {
        let run = std::fs::read_dir(dir.join(out))
            .unwrap()
            .map(|e| e.unwrap().path())
            .find(|p| p.is_dir())
            .unwrap();
        let config = std::fs::read_to_string(run.join("config.resolved.toml")).unwrap();
        config
            .lines()
            .find_map(|l| l.strip_prefix("episodes = "))
            .unwrap()
            .to_string()
    };
    job("short", "1", None);
    let said = job("long", "2", Some(&dir.join("short")));
    assert!(
        said.contains("copy") && said.contains("extended to 2 episodes"),
        "{said}"
    );
    assert_eq!(
        episodes_of("short"),
        "1",
        "the source run is left as it was"
    );
    assert_eq!(episodes_of("long"), "2");
    let again = job("long", "2", Some(&dir.join("short")));
    assert!(again.starts_with("skip"), "{again}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn train_then_resume_extends_the_run() {
    let out = std::env::temp_dir().join(format!("roundup-cli-resume-{}", std::process::id()));
    let out_s = out.to_string_lossy().to_string();
    let small = [
        "--set",
        "warmup=50",
        "--set",
        "batch_size=8",
        "--set",
        "eval_every=1",
        "--set",
        "eval_episodes=1",
        "--set",
        "final_eval_episodes=1",
    ];
    let mut args = vec![
        "train",
        "--algo",
        "idqn",
        "--episodes",
        "1",
        "--out",
        &out_s,
        "--json",
    ];
    args.extend(small);
    let first = roundup(&args);
    assert!(
        first.status.success(),
        "{}",
        String::from_utf8_lossy(&first.stderr)
    );
    let text = String::from_utf8_lossy(&first.stdout);
    let summary: serde_json::Value = serde_json::from_str(text.lines().last().unwrap()).unwrap();
    let dir = summary["run_dir"].as_str().unwrap().to_string();
    // Regression: meta.json named the commit of the directory a run started in, so a frozen
    // campaign binary run from a newer checkout recorded the checkout's commit.
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(format!("{dir}/meta.json")).unwrap())
            .unwrap();
    let built = env!("ROUNDUP_BUILD_REVISION");
    if !built.is_empty() {
        assert_eq!(meta["git_revision"], built, "{meta}");
        assert_eq!(meta["revision_of"], "build", "{meta}");
    }
    let again = roundup(&["train", "--resume", &dir, "--json"]);
    assert!(
        !again.status.success(),
        "a finished run is not resumed silently"
    );
    assert!(
        String::from_utf8_lossy(&again.stderr).contains("already trained for 1 episodes"),
        "{}",
        String::from_utf8_lossy(&again.stderr)
    );
    let ext = roundup(&["train", "--resume", &dir, "--episodes", "2", "--json"]);
    assert!(
        ext.status.success(),
        "{}",
        String::from_utf8_lossy(&ext.stderr)
    );
    let text = String::from_utf8_lossy(&ext.stdout);
    let s2: serde_json::Value = serde_json::from_str(text.lines().last().unwrap()).unwrap();
    assert_eq!(s2["episodes"], 2);
    assert_eq!(s2["run_dir"].as_str().unwrap(), dir);
    assert!(s2["env_steps"].as_u64().unwrap() > summary["env_steps"].as_u64().unwrap());
    let _ = std::fs::remove_dir_all(out);
}

#[test]
fn render_draws_a_trained_hccl_run_with_cognition_heat_maps() {
    let out = std::env::temp_dir().join(format!("roundup-cli-render-{}", std::process::id()));
    let out_s = out.to_string_lossy().to_string();
    let t = roundup(&[
        "train",
        "--algo",
        "hccl",
        "--episodes",
        "1",
        "--out",
        &out_s,
        "--json",
        "--set",
        "warmup=190",
        "--set",
        "batch_size=8",
        "--set",
        "eval_every=1",
        "--set",
        "eval_episodes=1",
        "--set",
        "final_eval_episodes=1",
    ]);
    assert!(t.status.success(), "{}", String::from_utf8_lossy(&t.stderr));
    let text = String::from_utf8_lossy(&t.stdout);
    let summary: serde_json::Value = serde_json::from_str(text.lines().last().unwrap()).unwrap();
    let run = summary["run_dir"].as_str().unwrap().to_string();
    let pics = out.join("pics");
    let r = roundup(&[
        "render",
        "--run",
        &run,
        "--seed",
        "4",
        "--out",
        pics.to_str().unwrap(),
        "--steps",
        "1,50",
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    for f in [
        "trajectory.png",
        "trajectory.svg",
        "episode.gif",
        "cognition.png",
        "cognition.json",
    ] {
        assert!(pics.join(f).exists(), "{f} missing");
    }
    let cog: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(pics.join("cognition.json")).unwrap())
            .unwrap();
    let maps = cog["maps"].as_array().unwrap();
    assert_eq!(maps.len(), 2);
    let s = maps[0]["similarity"].as_array().unwrap();
    assert_eq!(s.len(), 36);
    assert!(
        (s[0].as_f64().unwrap() - 1.0).abs() < 1e-9,
        "self-similarity is 1"
    );
    let _ = std::fs::remove_dir_all(out);
}

#[test]
fn train_scenario_overrides_reach_the_run_and_bad_keys_are_named() {
    let out = std::env::temp_dir().join(format!("roundup-cli-scenset-{}", std::process::id()));
    let out_s = out.to_string_lossy().to_string();
    let bad = roundup(&[
        "train",
        "--algo",
        "vdn",
        "--episodes",
        "1",
        "--out",
        &out_s,
        "--scenario-set",
        "reward.w_round=-1",
    ]);
    assert!(!bad.status.success());
    assert!(
        String::from_utf8_lossy(&bad.stderr).contains("w_round"),
        "{}",
        String::from_utf8_lossy(&bad.stderr)
    );
    let ok = roundup(&[
        "train",
        "--algo",
        "vdn",
        "--episodes",
        "1",
        "--out",
        &out_s,
        "--json",
        "--scenario-set",
        "reward.w_round=0.8",
        "--scenario-set",
        "reward.w_succ=0.2",
        "--scenario-set",
        "id=s2-simple-a08",
        "--set",
        "warmup=64",
        "--set",
        "eval_every=1",
        "--set",
        "eval_episodes=1",
        "--set",
        "final_eval_episodes=1",
    ]);
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    let text = String::from_utf8_lossy(&ok.stdout);
    let summary: serde_json::Value = serde_json::from_str(text.lines().last().unwrap()).unwrap();
    assert_eq!(summary["scenario"], "s2-simple-a08");
    let dir = std::path::PathBuf::from(summary["run_dir"].as_str().unwrap());
    let scen = std::fs::read_to_string(dir.join("scenario.resolved.toml")).unwrap();
    assert!(
        scen.contains("w_round = 0.8") && scen.contains("w_succ = 0.2"),
        "{scen}"
    );
    let _ = std::fs::remove_dir_all(out);
}

#[test]
fn a_second_process_cannot_resume_a_run_that_is_still_training() {
    let out = std::env::temp_dir().join(format!("roundup-cli-lock-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let mut child = Command::new(env!("CARGO_BIN_EXE_roundup"))
        .args(["train", "--algo", "vdn", "--episodes", "100000", "--out"])
        .arg(&out)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("start training");
    let pid = child.id().to_string();
    let started = std::time::Instant::now();
    let dir = loop {
        let found = std::fs::read_dir(&out).ok().and_then(|mut d| d.next());
        if let Some(Ok(e)) = found {
            let lock = std::fs::read_to_string(e.path().join("lock")).unwrap_or_default();
            if lock.trim() == pid {
                break e.path();
            }
        }
        assert!(
            started.elapsed().as_secs() < 120,
            "the training process never locked its run directory"
        );
        std::thread::sleep(std::time::Duration::from_millis(50));
    };
    let second = Command::new(env!("CARGO_BIN_EXE_roundup"))
        .args(["train", "--resume"])
        .arg(&dir)
        .output()
        .unwrap();
    let _ = child.kill();
    let _ = child.wait();
    let err = String::from_utf8_lossy(&second.stderr);
    assert_eq!(second.status.code(), Some(2), "{err}");
    assert!(
        err.contains("in use by another roundup process") && err.contains(&pid),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn json_errors_are_one_object_on_stdout_and_do_not_repeat_themselves() {
    let out = roundup(&["eval", "--run", "/nonexistent/run", "--json"]);
    assert_eq!(out.status.code(), Some(2));
    let stdout = String::from_utf8_lossy(&out.stdout);
    let v: serde_json::Value = serde_json::from_str(stdout.trim()).expect("one JSON object");
    let msg = v["error"].as_str().unwrap();
    assert!(msg.contains("/nonexistent/run"), "{msg}");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(
        stderr.matches("No such file or directory").count(),
        1,
        "{stderr}"
    );
}

/// The last line of a command's standard output, parsed as JSON (`--json`).
fn last_json(o: &std::process::Output) -> serde_json::Value {
    serde_json::from_str(String::from_utf8_lossy(&o.stdout).lines().last().unwrap()).unwrap()
}

/// A finished one-episode IDQN run under `out`; returns its directory.
fn tiny_run(out: &std::path::Path) -> String {
    let out_s = out.to_string_lossy().to_string();
    let t = roundup(&[
        "train",
        "--algo",
        "idqn",
        "--episodes",
        "1",
        "--out",
        &out_s,
        "--set",
        "warmup=50",
        "--set",
        "batch_size=8",
        "--set",
        "final_eval_episodes=1",
        "--json",
    ]);
    assert!(t.status.success(), "{}", String::from_utf8_lossy(&t.stderr));
    let text = String::from_utf8_lossy(&t.stdout);
    let s: serde_json::Value = serde_json::from_str(text.lines().last().unwrap()).unwrap();
    s["run_dir"].as_str().unwrap().to_string()
}

/// `--config F` used to train VDN on the default scenario whatever F said: `--algo` and
/// `--scenario` carried defaults that overwrote the file (found when `scripts/repro_check.sh`
/// retrained an HCCL record as VDN). A flag still overrides the file.
#[test]
fn a_config_file_keeps_its_own_algo_and_scenario() {
    let out = std::env::temp_dir().join(format!("roundup-cli-cfgalgo-{}", std::process::id()));
    std::fs::create_dir_all(&out).unwrap();
    let cfg = out.join("idqn_complex.toml");
    std::fs::write(
        &cfg,
        "algo = \"idqn\"\nscenario = \"s2-complex-v4\"\nwarmup = 50\nbatch_size = 8\nfinal_eval_episodes = 1\n",
    )
    .unwrap();
    let (out_s, cfg_s) = (
        out.to_string_lossy().to_string(),
        cfg.to_string_lossy().to_string(),
    );
    let train = |extra: &[&str]| {
        let mut args = vec![
            "train",
            "--config",
            &cfg_s,
            "--episodes",
            "1",
            "--out",
            &out_s,
            "--json",
        ];
        args.extend_from_slice(extra);
        let o = roundup(&args);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        last_json(&o)
    };
    let from_file = train(&[]);
    assert_eq!(from_file["algo"], "idqn");
    assert_eq!(from_file["scenario"], "s2-complex-v4");
    let flagged = train(&["--algo", "vdn", "--scenario", "s2-simple-v4"]);
    assert_eq!(flagged["algo"], "vdn");
    assert_eq!(flagged["scenario"], "s2-simple-v4");
    let _ = std::fs::remove_dir_all(out);
}

/// `scripts/repro_check.sh` on a fresh IDQN run: the retrained run equals it, and a binary
/// that trains another config than the record's (a wrapper adding `--set lr=...`, as the old
/// `--config` handling trained VDN for any record) is refused with exit 2, naming the key.
#[test]
fn repro_check_finds_a_run_identical_and_refuses_a_retrained_config_that_is_not_the_records() {
    let out = std::env::temp_dir().join(format!("roundup-cli-repro-{}", std::process::id()));
    let run = tiny_run(&out);
    let check_from = |bin: &str, from: &str| {
        script("repro_check.sh")
            .args([run.as_str(), "1"])
            .env("BIN", bin)
            .env("FROM", from)
            .output()
            .unwrap()
    };
    let check = |bin: &str| check_from(bin, "record");
    let same = check(env!("CARGO_BIN_EXE_roundup"));
    let text = String::from_utf8_lossy(&same.stdout).to_string();
    assert!(
        same.status.success() && text.contains("identical: 2 rows"),
        "{text}{}",
        String::from_utf8_lossy(&same.stderr)
    );
    let wrapper = out.join("other_lr.sh");
    std::fs::write(
        &wrapper,
        format!(
            "#!/bin/sh\nexec '{}' \"$@\" --set lr=0.0005\n",
            env!("CARGO_BIN_EXE_roundup")
        ),
    )
    .unwrap();
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&wrapper, std::fs::Permissions::from_mode(0o755)).unwrap();
    let other = check(&format!("{}", wrapper.display()));
    let text = String::from_utf8_lossy(&other.stdout).to_string();
    assert_eq!(other.status.code(), Some(2), "{text}");
    assert!(
        text.contains("NOT THE SAME RUN") && text.contains("lr: 0.001 -> 0.0005"),
        "{text}"
    );
    // FROM=defaults retrains with the plain `train --algo idqn --seed 0 --scenario ID`: the
    // record's overrides are exactly what the plain command does not give (and nothing else:
    // its algo, seed and scenario were read right).
    let plain = check_from(env!("CARGO_BIN_EXE_roundup"), "defaults");
    let text = String::from_utf8_lossy(&plain.stdout).to_string();
    assert_eq!(plain.status.code(), Some(2), "{text}");
    assert!(
        text.contains("retraining: roundup train --algo idqn --seed 0 --scenario s2-simple-v4 ")
            && text.contains(
                "not the record's: batch_size: 8 -> 64; final_eval_episodes: 1 -> 200; warmup: 50 -> 2000\n"
            ),
        "{text}"
    );
    let _ = std::fs::remove_dir_all(out);
}

#[test]
fn report_carries_each_runs_pinned_share_into_its_tables() {
    let out = std::env::temp_dir().join(format!("roundup-cli-pinned-{}", std::process::id()));
    let dir = tiny_run(&out);
    let summary: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(std::path::Path::new(&dir).join("summary.json")).unwrap(),
    )
    .unwrap();
    let pinned = summary["final_eval"]["pinned_at_end"].as_f64().unwrap();
    let prefix = out.join("report");
    let r = roundup(&["report", "--runs", &dir, "--out", &prefix.to_string_lossy()]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let rows: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(prefix.with_extension("json")).unwrap())
            .unwrap();
    assert_eq!(rows[0]["pinned_at_end"].as_f64(), Some(pinned));
    let md = std::fs::read_to_string(prefix.with_extension("md")).unwrap();
    assert!(md.contains("| captured | pinned | mean steps |"), "{md}");
    assert!(md.contains("| pinned at end, mean |"), "{md}");
    let cell = format!("{:.1} %", 100.0 * pinned);
    // The run's row: | algo | variant | scenario | seed | episodes | success | captured | pinned | ...
    let row: Vec<&str> = md
        .lines()
        .find(|l| l.starts_with("| idqn |"))
        .unwrap()
        .split('|')
        .collect();
    assert_eq!(row[8].trim(), cell, "{md}");
    // The group's row (two lines below the summary header) ends with the mean pinned share.
    let lines: Vec<&str> = md.lines().collect();
    let header = lines
        .iter()
        .position(|l| l.contains("pinned at end, mean"))
        .unwrap();
    let group: Vec<&str> = lines[header + 2].split('|').collect();
    assert_eq!(group[group.len() - 2].trim(), cell, "{md}");
    let _ = std::fs::remove_dir_all(out);
}

#[test]
fn report_names_the_file_and_line_of_a_damaged_log_and_render_refuses_a_file_as_out() {
    let out = std::env::temp_dir().join(format!("roundup-cli-damaged-{}", std::process::id()));
    let dir = tiny_run(&out);
    // render --out on an existing file: refused with the path, nothing overwritten.
    let file = out.join("not-a-dir.txt");
    std::fs::write(&file, "keep").unwrap();
    let r = roundup(&["render", "--run", &dir, "--out", &file.to_string_lossy()]);
    let err = String::from_utf8_lossy(&r.stderr);
    assert_eq!(r.status.code(), Some(2), "{err}");
    assert!(
        err.contains("not-a-dir.txt") && err.contains("not a directory"),
        "{err}"
    );
    assert_eq!(std::fs::read_to_string(&file).unwrap(), "keep");
    // A metrics line damaged in the middle: report names file and line.
    let metrics = std::path::Path::new(&dir).join("metrics.csv");
    let text = std::fs::read_to_string(&metrics).unwrap();
    let mut lines: Vec<&str> = text.lines().collect();
    lines[3] = "\0\0\0\0";
    std::fs::write(&metrics, lines.join("\n") + "\n").unwrap();
    let prefix = out.join("report");
    let r = roundup(&["report", "--runs", &dir, "--out", &prefix.to_string_lossy()]);
    let err = String::from_utf8_lossy(&r.stderr);
    assert_eq!(r.status.code(), Some(2), "{err}");
    assert!(err.contains("metrics.csv:4"), "{err}");
    let _ = std::fs::remove_dir_all(out);
}

#[test]
fn calibrate_refuses_zero_episodes() {
    let r = roundup(&["calibrate", "--episodes", "0"]);
    assert_eq!(r.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&r.stderr).contains("--episodes"));
}

#[test]
fn eval_on_another_scenario_of_other_dimensions_is_a_clear_error() {
    let out = std::env::temp_dir().join(format!("roundup-cli-evalscn-{}", std::process::id()));
    let dir = tiny_run(&out);
    let ok = roundup(&[
        "eval",
        "--run",
        &dir,
        "--scenario",
        "s2-complex-v1",
        "--episodes",
        "2",
        "--json",
    ]);
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    let v = last_json(&ok);
    assert_eq!(v["scenario"], "s2-complex-v1");
    let bad = roundup(&["eval", "--run", &dir, "--scenario", "s3-simple-v1"]);
    let err = String::from_utf8_lossy(&bad.stderr);
    assert_eq!(bad.status.code(), Some(2), "{err}");
    assert!(
        err.contains("9 UAVs") && err.contains("same dimensions"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(out);
}

#[test]
fn eval_with_epsilon_is_seeded_differs_from_greedy_and_refuses_out_of_range() {
    let out = std::env::temp_dir().join(format!("roundup-cli-evaleps-{}", std::process::id()));
    let dir = tiny_run(&out);
    let eval = |eps: &str, noise: &str| {
        let o = roundup(&[
            "eval",
            "--run",
            &dir,
            "--episodes",
            "2",
            "--epsilon",
            eps,
            "--noise",
            noise,
            "--json",
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        last_json(&o)
    };
    let (greedy, noisy, again) = (
        eval("0", "policy"),
        eval("1", "policy"),
        eval("1", "policy"),
    );
    assert_eq!(
        noisy, again,
        "the exploring evaluation draws from the seeded stream"
    );
    assert_eq!(noisy["epsilon"], 1.0);
    assert_ne!(greedy["mean_return"], noisy["mean_return"]);
    assert!(greedy["noise_differs"].is_null());
    let (uniform, again) = (eval("1", "uniform"), eval("1", "uniform"));
    assert_eq!(uniform, again);
    assert_eq!(uniform["noise"], "uniform");
    assert_ne!(greedy["mean_return"], uniform["mean_return"]);
    // ε = 1 replaces every action by a uniform draw: 4 in 5 differ from the greedy one.
    let differs = uniform["noise_differs"].as_f64().unwrap();
    assert!((0.6..0.95).contains(&differs), "{differs}");
    let bad = roundup(&["eval", "--run", &dir, "--epsilon", "1.5"]);
    let err = String::from_utf8_lossy(&bad.stderr);
    assert_eq!(bad.status.code(), Some(2), "{err}");
    assert!(
        err.contains("--epsilon 1.5") && err.contains("[0, 1]"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(out);
}

#[test]
fn bench_update_times_the_named_scenarios_sizes() {
    // S3's 9 UAVs, not the default S2's 6: the row says which sizes it timed.
    let out = roundup(&[
        "bench",
        "update",
        "--algo",
        "vdn",
        "--only",
        "algos",
        "--iters",
        "1",
        "--scenario",
        "s3-simple-v4",
        "--json",
    ]);
    let text = success_stdout(out);
    assert!(text.contains("s3-simple-v4: 9 UAVs, 3 targets"), "{text}");
    let v: serde_json::Value = serde_json::from_str(text.lines().last().unwrap()).unwrap();
    assert_eq!(v["scenario"], "s3-simple-v4");
    assert!(v["update_us"]["vdn"].as_f64().unwrap() > 0.0);
}
