//! Records the git revision the binary is built from (`CLAIMNAV_REVISION`: the commit, with
//! `-dirty` when the tree had uncommitted changes; `unknown` outside a git checkout), so that
//! every `--json` output can say which code produced it.

use std::process::Command;

fn git(args: &[&str]) -> Option<String> {
    let out = Command::new("git").args(args).output().ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_owned())
}

fn main() {
    // Re-run when the commit moves or any source of the workspace changes (a change makes the
    // tree dirty without moving HEAD).
    for path in [
        "../.git/HEAD",
        "../.git/index",
        "../.git/refs",
        "../map",
        "../coordinator",
        "../agent",
        "../sim",
        "../protocol",
        "../runtime",
        "../runner",
        "../scenarios",
        "src",
        "Cargo.toml",
        "../Cargo.toml",
        "../Cargo.lock",
    ] {
        println!("cargo:rerun-if-changed={path}");
    }
    let revision = match git(&["rev-parse", "HEAD"]) {
        Some(commit) if !commit.is_empty() => {
            let dirty = git(&["status", "--porcelain", "--untracked-files=no"])
                .is_none_or(|s| !s.is_empty());
            if dirty {
                format!("{commit}-dirty")
            } else {
                commit
            }
        }
        _ => "unknown".to_owned(),
    };
    println!("cargo:rustc-env=CLAIMNAV_REVISION={revision}");
}
