//! The trained teams committed under `models/` (issue 38): each loads from the repository as
//! it is, its checksums hold, and its greedy evaluation equals the final evaluation in its
//! committed summary, number for number.

use std::path::{Path, PathBuf};
use std::process::Command;

/// The committed model directories (those holding a `summary.json`), sorted.
fn models() -> Vec<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models");
    let mut dirs: Vec<PathBuf> = std::fs::read_dir(&root)
        .expect("models/ exists")
        .map(|e| e.expect("a readable entry").path())
        .filter(|p| p.join("summary.json").is_file())
        .collect();
    dirs.sort();
    dirs
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).expect("readable")).expect("JSON")
}

#[test]
fn the_readme_names_a_committed_model_of_each_learner_it_promises() {
    let names: Vec<String> = models()
        .iter()
        .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    for want in [
        "hccl-s2-simple-v4",
        "maddpg-s2-simple-v4",
        "vdn-s2-simple-v4",
    ] {
        assert!(
            names.iter().any(|n| n == want),
            "models/{want} missing: {names:?}"
        );
    }
}

#[test]
fn each_committed_model_evaluates_to_its_committed_summary() {
    for dir in models() {
        let summary = json(&dir.join("summary.json"));
        let want = &summary["final_eval"];
        let out = Command::new(env!("CARGO_BIN_EXE_roundup"))
            .args(["eval", "--run"])
            .arg(&dir)
            .arg("--json")
            .output()
            .expect("run roundup eval");
        assert!(
            out.status.success(),
            "{}: {}",
            dir.display(),
            String::from_utf8_lossy(&out.stderr)
        );
        let text = String::from_utf8(out.stdout).expect("UTF-8");
        let got: serde_json::Value =
            serde_json::from_str(text.lines().last().expect("a last line")).expect("JSON");
        for key in [
            "episodes",
            "success_rate",
            "mean_steps",
            "mean_return",
            "mean_captured",
        ] {
            assert_eq!(got[key], want[key], "{}: {key}", dir.display());
        }
    }
}
