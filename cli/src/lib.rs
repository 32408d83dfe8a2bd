//! The `claimnav` command line: argument parsing ([`args`]), dispatch ([`run`]) and printing
//! ([`report`]). Everything tests, benchmarks and other front ends reuse lives in the library
//! crates below it (`claimnav-runner` for in-process runs, `claimnav-runtime` for processes);
//! nothing depends on this crate.

pub mod args;
mod cmd;
pub mod report;
pub mod scenario;
pub mod view;

use std::io::Write as _;
use std::process::ExitCode;

use anyhow::Result;

pub use args::{Cli, Command};

/// The git commit this binary was built from (`-dirty` if the tree had changes).
pub const REVISION: &str = env!("CLAIMNAV_REVISION");

/// Runs one command. Exit code 0: ok; 1: a run failed or verification found a violation;
/// errors (bad input) are returned, and `main` exits 2 with them.
pub fn run(cli: Cli) -> Result<ExitCode> {
    match cli.command {
        Command::Map(m) => cmd::map::run(m),
        Command::Verify(v) => cmd::verify::run(v),
        Command::Sim(a) => cmd::sim::run(a),
        Command::Bench(a) => cmd::bench::run(a),
        Command::Run(a) => cmd::process::run(a),
        Command::Coordinator(a) => cmd::process::coordinator(a),
        Command::Agent(a) => cmd::process::agent(a),
        Command::View(a) => cmd::process::view(a),
        Command::Task(c) => cmd::task::run(c),
        Command::Certs(a) => cmd::certs::run(a),
    }
}

/// Runs `then` on a thread of its own when the user presses Ctrl-C (SIGINT).
pub(crate) fn on_ctrl_c(then: impl FnOnce() + Send + 'static) {
    std::thread::spawn(move || {
        let Ok(rt) = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
        else {
            return;
        };
        if rt.block_on(tokio::signal::ctrl_c()).is_ok() {
            then();
        }
    });
}

/// Writes to stdout; a closed pipe (`claimnav … | head`) ends output quietly instead of panicking.
pub(crate) fn emit(text: &str) -> Result<()> {
    let mut out = std::io::stdout().lock();
    match writeln!(out, "{text}").and_then(|()| out.flush()) {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        r => Ok(r?),
    }
}

/// The machine a figure was measured on.
fn machine() -> serde_json::Value {
    let cpu = std::fs::read_to_string("/proc/cpuinfo").ok().and_then(|t| {
        t.lines()
            .find_map(|l| l.strip_prefix("model name")?.split_once(':'))
            .map(|(_, m)| m.trim().to_owned())
    });
    serde_json::json!({
        "cores": std::thread::available_parallelism().map_or(1, |n| n.get()),
        "cpu": cpu,
        "os": std::env::consts::OS,
        "arch": std::env::consts::ARCH,
    })
}

/// Prints a JSON object with `revision` and `machine` added at its top, so that every figure
/// can be traced to the code and the machine that produced it.
pub(crate) fn emit_json(v: serde_json::Value) -> Result<()> {
    emit(&serde_json::to_string_pretty(&with_provenance(v))?)
}

/// [`emit_json`] on one line (the sim process's outcome, read line by line from its log).
pub(crate) fn emit_json_line(v: serde_json::Value) -> Result<()> {
    emit(&serde_json::to_string(&with_provenance(v))?)
}

fn with_provenance(v: serde_json::Value) -> serde_json::Value {
    let mut out = serde_json::Map::new();
    out.insert("revision".into(), REVISION.into());
    out.insert("machine".into(), machine());
    match v {
        serde_json::Value::Object(fields) => out.extend(fields),
        other => {
            out.insert("result".into(), other);
        }
    }
    serde_json::Value::Object(out)
}
