//! Bad input, part 2 (issue 39): every class of the corpus answered the way the rest of the
//! binary answers: a clear error naming the input and its allowed range, exit status 2, no
//! panic, and nothing changed on disk. Each test names its class; the cases go beyond the
//! issue's examples (the siblings of each).

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

fn roundup_cmd() -> Command {
    Command::new(env!("CARGO_BIN_EXE_roundup"))
}

fn roundup(args: &[&str]) -> Output {
    roundup_cmd().args(args).output().expect("run roundup")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A refusal: status 2, one `error:` line that contains every one of `words`, no panic.
fn assert_refused(o: &Output, words: &[&str]) {
    let e = stderr(o);
    assert_eq!(o.status.code(), Some(2), "status {:?}: {e}", o.status);
    assert!(!e.contains("panicked"), "{e}");
    for w in words {
        assert!(e.contains(w), "`{w}` not in: {e}");
    }
}

/// A fresh empty directory for one test.
fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("roundup-bad-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Every file under `dir` with its bytes, to show that a refusal changed nothing.
fn snapshot(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut out = vec![];
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else if p.file_name().is_some_and(|n| n != "lock") {
                out.push((p.clone(), std::fs::read(&p).unwrap_or_default()));
            }
        }
    }
    out.sort();
    out
}

/// A finished one-episode IDQN run under `out` (checkpoint and model); its directory.
fn tiny_run(out: &Path, extra: &[&str]) -> PathBuf {
    let out_s = out.to_string_lossy().to_string();
    let mut args = vec![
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
        "eval_every=1",
        "--set",
        "eval_episodes=1",
        "--set",
        "final_eval_episodes=1",
        "--json",
    ];
    args.extend_from_slice(extra);
    let t = roundup(&args);
    assert!(t.status.success(), "{}", stderr(&t));
    let text = String::from_utf8_lossy(&t.stdout);
    let s: serde_json::Value = serde_json::from_str(text.lines().last().unwrap()).unwrap();
    PathBuf::from(s["run_dir"].as_str().unwrap())
}

// ---- aborts ---------------------------------------------------------------------------

/// Regression: `roundup scenarios | head -1` panicked ("failed printing to stdout").
#[test]
fn a_closed_pipe_ends_quietly_for_every_printing_command() {
    for args in [
        vec!["scenarios"],
        vec!["scenarios", "--show", "s2-simple-v4"],
        vec!["simulate", "--episodes", "2", "--json"],
        vec!["--help"],
    ] {
        let (reader, writer) = std::io::pipe().unwrap();
        drop(reader); // every write now fails with EPIPE
        let o = roundup_cmd()
            .args(&args)
            .stdout(writer)
            .stderr(Stdio::piped())
            .output()
            .unwrap();
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(0), "{args:?}: {e}");
        assert!(e.is_empty(), "{args:?}: a closed pipe is no error: {e}");
    }
}

/// Regression: `roundup scenarios > /dev/full` panicked.
#[test]
fn a_full_stdout_is_an_error_not_a_panic() {
    let Ok(full) = std::fs::File::create("/dev/full") else {
        return; // not Linux
    };
    for args in [
        vec!["scenarios"],
        vec!["simulate", "--episodes", "1", "--json"],
    ] {
        let o = roundup_cmd()
            .args(&args)
            .stdout(full.try_clone().unwrap())
            .output()
            .unwrap();
        assert_refused(&o, &["cannot write to standard output"]);
    }
}

#[cfg(unix)]
#[test]
fn a_non_utf8_argument_is_refused_not_a_panic() {
    use std::os::unix::ffi::OsStrExt;
    let bad = std::ffi::OsStr::from_bytes(b"runs\xff");
    for lead in [
        &["simulate", "--scenario"][..],
        &["train", "--out"],
        &["report", "--runs"],
    ] {
        let o = roundup_cmd().args(lead).arg(bad).output().unwrap();
        assert_refused(&o, &["not valid UTF-8"]);
    }
}

/// Regression: `--scenario-set world.half_width=0.1` panicked in scripted.rs (a clamp
/// whose minimum exceeded its maximum).
#[test]
fn an_arena_narrower_than_a_body_is_refused() {
    for (set, field) in [
        ("world.half_width=0.1", "uav.radius"),
        ("uav.radius=2.5", "uav.radius"),
        ("target.radius=2", "target.radius"),
    ] {
        let o = roundup(&["simulate", "--scenario-set", set, "--episodes", "1"]);
        assert_refused(&o, &[field, "world.half_width"]);
    }
}

#[test]
fn bench_update_refuses_an_unknown_scenario_naming_the_flag() {
    let o = roundup(&[
        "bench",
        "update",
        "--only",
        "algos",
        "--scenario",
        "s9-nowhere",
    ]);
    assert_refused(&o, &["--scenario", "s9-nowhere", "registered"]);
}

#[test]
fn sizes_beyond_memory_are_refused_before_anything_is_allocated() {
    let cases: [&[&str]; 4] = [
        &["bench", "env", "--envs", "1000000000", "--seconds", "0.1"],
        &[
            "bench",
            "mpe-tag",
            "--envs",
            "1000000000",
            "--seconds",
            "0.1",
        ],
        &[
            "imitate",
            "--hidden",
            "1000000",
            "--episodes",
            "1",
            "--dagger-iters",
            "0",
        ],
        &[
            "train",
            "--set",
            "buffer_size=100000000000",
            "--episodes",
            "1",
            "--out",
            "/nonexistent/x",
        ],
    ];
    for args in cases {
        let o = roundup(args);
        assert_refused(&o, &["GiB"]);
    }
}

#[test]
fn an_absurd_thread_count_is_refused_not_a_hang() {
    for value in ["100000000", "abc", "-1", "1.5"] {
        let o = roundup_cmd()
            .args(["simulate", "--episodes", "1"])
            .env("RAYON_NUM_THREADS", value)
            .output()
            .unwrap();
        assert_refused(&o, &["RAYON_NUM_THREADS", value]);
    }
    let ok = roundup_cmd()
        .args(["simulate", "--episodes", "1"])
        .env("RAYON_NUM_THREADS", "1")
        .output()
        .unwrap();
    assert!(ok.status.success(), "{}", stderr(&ok));
}

// ---- silent accepts -------------------------------------------------------------------

/// Regression: `--scenario-set id=../../escape` wrote a run outside `--out`.
#[test]
fn empty_and_path_like_scenario_ids_are_refused_and_nothing_is_written() {
    let out = scratch("ids");
    let runs = out.join("runs");
    for id in [
        "../../escape",
        "a/b",
        "",
        ".hidden",
        "a b",
        "x".repeat(65).as_str(),
    ] {
        let set = format!("id={id}");
        let o = roundup(&[
            "train",
            "--episodes",
            "1",
            "--out",
            runs.to_str().unwrap(),
            "--scenario-set",
            &set,
        ]);
        assert_refused(&o, &["`id`"]);
        let file = out.join("s.toml");
        std::fs::write(&file, format!("id = {id:?}\n")).unwrap();
        let o = roundup(&["simulate", "--scenario", file.to_str().unwrap()]);
        assert_eq!(o.status.code(), Some(2), "{id:?}: {}", stderr(&o));
    }
    assert!(!runs.exists(), "a refused run made {}", runs.display());
    assert!(!out.parent().unwrap().join("escape").exists());
    let _ = std::fs::remove_dir_all(out);
}

#[test]
fn a_registered_id_with_other_values_is_refused() {
    let out = scratch("regid");
    let file = out.join("mine.toml");
    std::fs::write(&file, "id = \"s2-simple-v4\"\nuavs = 4\n").unwrap();
    let o = roundup(&["simulate", "--scenario", file.to_str().unwrap()]);
    assert_refused(&o, &["s2-simple-v4", "an id of its own"]);
    let o = roundup(&[
        "train",
        "--scenario",
        "s2-simple-v4",
        "--scenario-set",
        "reward.w_round=0.8",
        "--episodes",
        "1",
        "--out",
        out.join("runs").to_str().unwrap(),
    ]);
    assert_refused(&o, &["an id of its own"]);
    assert!(!out.join("runs").exists());
    // The registered values under the registered id, from a file, are the scenario itself.
    let shown = roundup(&["scenarios", "--show", "s2-simple-v4"]);
    std::fs::write(&file, &shown.stdout).unwrap();
    let o = roundup(&[
        "simulate",
        "--scenario",
        file.to_str().unwrap(),
        "--episodes",
        "1",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let _ = std::fs::remove_dir_all(out);
}

/// Regression: `--set seed=3 --seed 5` trained seed 3; `--set algo=...` another learner
/// than `--algo` named the directory after.
#[test]
fn set_may_not_contradict_the_flags() {
    for key in [
        "algo=hccl",
        "scenario=s3-simple-v4",
        "episodes=3",
        "seed=3",
        "targets=learned",
    ] {
        let o = roundup(&["train", "--set", key, "--out", "/nonexistent/x"]);
        let flag = format!("--{}", key.split('=').next().unwrap());
        assert_refused(&o, &[&flag]);
    }
}

/// Regression: `--scenario-set 'target={}'` reset the whole section to its defaults.
#[test]
fn a_section_cannot_be_replaced_by_one_override() {
    for (flag, kv) in [
        ("--scenario-set", "target={}"),
        ("--scenario-set", "reward={w_round = 1.0}"),
        ("--set", "hccl={}"),
    ] {
        let o = roundup(&[
            "train",
            flag,
            kv,
            "--episodes",
            "1",
            "--out",
            "/nonexistent/x",
        ]);
        assert_refused(&o, &["not the section itself"]);
    }
}

#[test]
fn zero_evaluation_episodes_are_refused_not_logged_as_zero() {
    let o = roundup(&[
        "train",
        "--set",
        "eval_episodes=0",
        "--out",
        "/nonexistent/x",
    ]);
    assert_refused(&o, &["eval_episodes", ">= 1"]);
}

/// Regression: `train --seed 2^63` was refused as "cannot parse scenario", while
/// `simulate` accepted it: one range, one message, everywhere.
#[test]
fn seeds_have_one_range_in_every_command() {
    for lead in [
        &["train", "--out", "/nonexistent/x"][..],
        &["simulate", "--episodes", "1"],
        &["calibrate"],
        &["imitate"],
    ] {
        let o = roundup_cmd()
            .args(lead)
            .args(["--seed", "9223372036854775808"])
            .output()
            .unwrap();
        assert_refused(&o, &["--seed", "9223372036854775807"]);
    }
}

#[test]
fn report_and_plot_refuse_what_they_cannot_pool() {
    let out = scratch("pool");
    let run = tiny_run(&out, &[]);
    let run_s = run.to_str().unwrap().to_string();
    let prefix = out.join("t");
    let prefix_s = prefix.to_str().unwrap();
    // One run given twice, also by another spelling of its path.
    let twice = format!(
        "{}/../{}",
        run_s,
        run.file_name().unwrap().to_str().unwrap()
    );
    let o = roundup(&["report", "--runs", &run_s, &twice, "--out", prefix_s]);
    assert_refused(&o, &["given twice"]);
    // A copy of the run (the same group and seed).
    let copy = out.join("copy");
    std::fs::create_dir_all(&copy).unwrap();
    for f in [
        "config.resolved.toml",
        "scenario.resolved.toml",
        "metrics.csv",
        "eval.jsonl",
        "summary.json",
    ] {
        std::fs::copy(run.join(f), copy.join(f)).unwrap();
    }
    let o = roundup(&[
        "report",
        "--runs",
        &run_s,
        copy.to_str().unwrap(),
        "--out",
        prefix_s,
    ]);
    assert_refused(&o, &["same seed"]);
    // The copy with another scenario under the same id.
    let scen = std::fs::read_to_string(copy.join("scenario.resolved.toml")).unwrap();
    let changed: String = scen
        .lines()
        .map(|l| match l.strip_prefix("max_steps = ") {
            Some(v) => format!("max_steps = {}\n", v.trim().parse::<u64>().unwrap() + 1),
            None => format!("{l}\n"),
        })
        .collect();
    assert_ne!(changed, scen);
    std::fs::write(copy.join("scenario.resolved.toml"), changed).unwrap();
    let o = roundup(&[
        "report",
        "--runs",
        &run_s,
        copy.to_str().unwrap(),
        "--out",
        prefix_s,
    ]);
    assert_refused(&o, &["different values"]);
    std::fs::remove_dir_all(&copy).unwrap();
    // A metric no run logged.
    let png = out.join("p.png");
    let o = roundup(&[
        "plot",
        "--runs",
        &run_s,
        "--out",
        png.to_str().unwrap(),
        "--metric",
        "nosuch",
    ]);
    assert_refused(&o, &["nosuch", "charts/success_rate"]);
    assert!(!png.exists());
    // An unreadable log is an error, not an empty one.
    std::fs::rename(run.join("eval.jsonl"), out.join("eval.jsonl")).unwrap();
    std::fs::create_dir(run.join("eval.jsonl")).unwrap();
    let o = roundup(&["report", "--runs", &run_s, "--out", prefix_s]);
    assert_refused(&o, &["eval.jsonl"]);
    assert!(!prefix.with_extension("md").exists());
    let _ = std::fs::remove_dir_all(out);
}

// ---- residue of a refusal -------------------------------------------------------------

#[test]
fn a_refused_train_leaves_no_directory_behind() {
    let out = scratch("residue");
    let runs = out.join("runs");
    let runs_s = runs.to_str().unwrap();
    let dir = out.join("a-directory");
    std::fs::create_dir(&dir).unwrap();
    let init_dir = format!("init_weights={}", dir.display());
    let cases: [&[&str]; 5] = [
        &["--set", "init_weights=/nonexistent/model.safetensors"],
        &["--set", &init_dir],
        &["--set", "init_weights=/dev/zero"],
        &[
            "--set",
            "curriculum_episodes=5",
            "--set",
            "curriculum_perception_start=1e9",
        ],
        &["--config", "/dev/zero"],
    ];
    for extra in cases {
        let o = roundup_cmd()
            .args(["train", "--episodes", "1", "--out", runs_s])
            .args(extra)
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(2), "{extra:?}: {}", stderr(&o));
        assert!(!runs.exists(), "{extra:?} left {}", runs.display());
    }
    let _ = std::fs::remove_dir_all(out);
}

/// Regression: a byte flipped in metrics.csv before the checkpoint's end was resumed into
/// (the logs were outside the checksums); the refusal changes nothing.
#[test]
fn resume_refuses_a_changed_log_and_leaves_the_run_as_it_was() {
    let out = scratch("resume");
    let run = tiny_run(&out, &["--set", "checkpoint_every=1"]);
    let mut csv = std::fs::read(run.join("metrics.csv")).unwrap();
    let i = csv.len() / 2;
    csv[i] = if csv[i] == b'1' { b'2' } else { b'1' };
    std::fs::write(run.join("metrics.csv"), &csv).unwrap();
    let before = snapshot(&run);
    let o = roundup(&[
        "train",
        "--resume",
        run.to_str().unwrap(),
        "--episodes",
        "2",
    ]);
    assert_refused(&o, &["metrics.csv", "changed"]);
    assert_eq!(before, snapshot(&run), "the refused resume changed the run");
    let _ = std::fs::remove_dir_all(out);
}

/// Regression: eval verified the model only while checkpoint/ existed.
#[test]
fn eval_verifies_the_model_also_without_its_checkpoint() {
    let out = scratch("evalsum");
    let run = tiny_run(&out, &[]);
    let run_s = run.to_str().unwrap();
    std::fs::remove_dir_all(run.join("checkpoint")).unwrap();
    let ok = roundup(&["eval", "--run", run_s, "--episodes", "1"]);
    assert!(ok.status.success(), "{}", stderr(&ok));
    let model = run.join("model.safetensors");
    let mut bytes = std::fs::read(&model).unwrap();
    let last = bytes.len() - 1;
    bytes[last] ^= 0x40;
    std::fs::write(&model, &bytes).unwrap();
    let o = roundup(&["eval", "--run", run_s, "--episodes", "1"]);
    assert_refused(&o, &["model.safetensors", "damaged"]);
    let _ = std::fs::remove_dir_all(out);
}

/// Figures are drawn to a hidden sibling and renamed: a failed write leaves no file under
/// the final name (here the directory cannot take new files).
#[cfg(unix)]
#[test]
fn a_figure_that_cannot_be_written_leaves_no_partial_file() {
    use std::os::unix::fs::PermissionsExt;
    let out = scratch("figure");
    let run = tiny_run(&out, &[]);
    let figs = out.join("figs");
    std::fs::create_dir(&figs).unwrap();
    std::fs::set_permissions(&figs, std::fs::Permissions::from_mode(0o555)).unwrap();
    let png = figs.join("curve.png");
    let o = roundup(&[
        "plot",
        "--runs",
        run.to_str().unwrap(),
        "--out",
        png.to_str().unwrap(),
    ]);
    let writable = std::fs::File::create(figs.join("probe")).is_ok(); // root ignores modes
    if !writable {
        assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
        assert!(
            !stderr(&o).contains("Os {"),
            "an error in Debug form: {}",
            stderr(&o)
        );
        assert_eq!(std::fs::read_dir(&figs).unwrap().count(), 0);
    } else {
        assert!(o.status.success(), "{}", stderr(&o));
        let names: Vec<String> = std::fs::read_dir(&figs)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        assert!(names.iter().all(|n| !n.contains(".tmp")), "{names:?}");
    }
    std::fs::set_permissions(&figs, std::fs::Permissions::from_mode(0o755)).unwrap();
    let _ = std::fs::remove_dir_all(out);
}

// ---- weak messages --------------------------------------------------------------------

/// Regression: a symlink to /dev/zero as a scenario or config was read until memory ran out.
#[cfg(unix)]
#[test]
fn endless_config_files_are_refused_after_a_bounded_read() {
    let out = scratch("zero");
    let link = out.join("zero.toml");
    std::os::unix::fs::symlink("/dev/zero", &link).unwrap();
    let l = link.to_str().unwrap();
    let o = roundup(&["simulate", "--scenario", l]);
    assert_refused(&o, &["larger than"]);
    let o = roundup(&[
        "train",
        "--config",
        l,
        "--out",
        out.join("runs").to_str().unwrap(),
    ]);
    assert_refused(&o, &["larger than"]);
    let _ = std::fs::remove_dir_all(out);
}

/// `simulate --episodes 10^11` pre-allocated its per-episode results and aborted.
#[test]
fn episode_counts_beyond_the_allowed_range_are_refused() {
    for lead in [
        &["simulate"][..],
        &["eval", "--run", "/nonexistent/run"],
        &["calibrate"],
    ] {
        let o = roundup_cmd()
            .args(lead)
            .args(["--episodes", "100000000000"])
            .output()
            .unwrap();
        assert_refused(&o, &["--episodes"]);
    }
}
