//! The `claimnav` binary: parses the command line and hands over to [`claimnav::run`].

use clap::Parser;

fn main() -> std::process::ExitCode {
    let cli = claimnav::Cli::parse();
    match claimnav::run(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::from(2)
        }
    }
}
