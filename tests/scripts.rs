//! The report scripts that CI trusts: `scripts/matrix_check.py` passes a good fault matrix and
//! fails an empty one, a row with an unmeasured figure, a kill row where no agent was reported
//! gone and a drop row that dropped nothing.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test code

use std::io::Write as _;
use std::process::{Command, Stdio};

use claimnav_tests::{repo, text};

const HEADER: &str = "| scenario | fault | runs | success % | runs with a collision | double grants | physical overlaps | stranded robots (deadlock) | robots waiting on a dead agent's robot | runs with an agent gone / back | messages dropped by the injector | T_1 slowdown (mean makespan / fault-free) | wall s per run |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|\n";

/// Runs matrix_check.py on `matrix`: (exit code, what it printed).
fn check(matrix: &str) -> (i32, String) {
    let mut child = Command::new("python3")
        .arg(repo().join("scripts/matrix_check.py"))
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .expect("python3 runs");
    child
        .stdin
        .take()
        .unwrap()
        .write_all(matrix.as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    (out.status.code().unwrap(), text(&out.stdout))
}

#[test]
fn the_matrix_check_fails_on_what_it_must() {
    let good = format!(
        "{HEADER}| s1 | none | 1 | 100 | 0 | 0 | 0 | 0 | 0 | 0 / 0 | 0 | — | 2.0 |\n\
         | s1 | drop 20 % | 1 | 100 | 0 | 0 | 0 | 0 | 0 | 0 / 0 | 312 | 1.000 | 2.4 |\n\
         | s1 | agent 0 killed at 10 s | 1 | 0 | 0 | 0 | 0 | 0 | 2 | 1 / 0 | 0 | — | 3.0 |\n"
    );
    let (code, out) = check(&good);
    assert_eq!(code, 0, "{out}");
    assert!(out.contains("3 rows checked"), "{out}");

    let (code, out) = check(HEADER);
    assert_eq!(code, 1, "an empty matrix checked nothing: {out}");
    let (code, _) = check("");
    assert_eq!(code, 1);

    for (row, why) in [
        (
            "| s1 | none | 1 | 100 | 0 | 0 + 1 runs unmeasured | 0 | 0 | 0 | 0 / 0 | 0 | — | 2.0 |",
            "unmeasured double grants",
        ),
        (
            "| s1 | agent 0 killed at 10 s | 1 | 0 | 0 | 0 | 0 | 0 | 2 | 0 / 0 | 0 | — | 3.0 |",
            "nobody reported gone",
        ),
        (
            "| s1 | drop 20 % | 1 | 100 | 0 | 0 | 0 | 0 | 0 | 0 / 0 | 0 | 1.000 | 2.4 |",
            "nothing dropped",
        ),
        (
            "| s1 | agent 1 paused 15 s at 10 s (its lease expires; it comes back), wall-clock pace | 1 | 100 | 0 | 0 | 0 | 0 | 0 | 1 / 0 | 0 | 1.2 | 20.0 |",
            "never came back",
        ),
        (
            "| s1 | none | 1 | 100 | 1 | 0 | 0 | 0 | 0 | 0 / 0 | 0 | — | 2.0 |",
            "a collision",
        ),
        (
            "| s1 | none | 1 | 0 | 0 | 0 | 0 | 1 | 0 | 0 / 0 | 0 | — | 2.0 |",
            "a stranded robot",
        ),
    ] {
        let (code, out) = check(&format!("{HEADER}{row}\n"));
        assert_eq!(code, 1, "{why}: {out}");
        assert!(out.contains("failing row"), "{why}: {out}");
    }
}
