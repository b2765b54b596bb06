//! The git commit the binary is built from, as `ROUNDUP_BUILD_REVISION` (a run's
//! `meta.json` names it: a frozen campaign binary run from a newer checkout used to record
//! the checkout's commit instead). Uncommitted changes are not seen.

use std::path::PathBuf;
use std::process::Command;

fn main() {
    let root = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").unwrap()).join("../..");
    let git = root.join(".git");
    // Rebuilt when HEAD moves: HEAD itself, the branch it names, the packed refs (only the
    // files that exist: a missing one would rerun this script at every build).
    let mut watch = vec![git.join("HEAD"), git.join("packed-refs")];
    if let Ok(head) = std::fs::read_to_string(git.join("HEAD")) {
        if let Some(r) = head.trim().strip_prefix("ref: ") {
            watch.push(git.join(r));
        }
    }
    for f in watch.iter().filter(|f| f.exists()) {
        println!("cargo:rerun-if-changed={}", f.display());
    }
    let rev = Command::new("git")
        .args(["rev-parse", "HEAD"])
        .current_dir(&root)
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .unwrap_or_default();
    println!("cargo:rustc-env=ROUNDUP_BUILD_REVISION={rev}");
}
