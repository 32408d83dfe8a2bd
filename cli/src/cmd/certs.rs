//! `claimnav certs`: a secure fleet's CA and certificates (docs/security.md).

use std::process::ExitCode;

use anyhow::Result;

use crate::args::CertsArgs;

pub fn run(a: CertsArgs) -> Result<ExitCode> {
    match &a.renew {
        Some(name) => {
            claimnav_runtime::certs::renew(&a.out, name)?;
            println!(
                "renewed {name}: {} and {} (restart that process to use them)",
                a.out.join(format!("{name}.pem")).display(),
                a.out.join(format!("{name}.key")).display()
            );
        }
        None => {
            let written = claimnav_runtime::certs::make(&a.out, &a.fleet, a.robots)?;
            println!(
                "fleet {}: a CA and {} certificates in {} ({} files). Keep ca.key offline; give each process ca.pem, fleet.json and its own NAME.pem and NAME.key, and start it with --tls DIR.",
                a.fleet,
                written.len() - 3,
                a.out.display(),
                3 + 2 * (written.len() - 3)
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}
