//! The `claimnav` binary: parses the command line and hands over to [`claimnav::run`].

use clap::Parser;

fn main() -> std::process::ExitCode {
    let cli = claimnav::Cli::parse();
    claimnav_runtime::transport::init_logs_from_env();
    match claimnav::run(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::from(2)
        }
    }
}
