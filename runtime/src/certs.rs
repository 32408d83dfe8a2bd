//! A secure fleet's certificates: the fleet's CA, one certificate per process identity
//! ([`Identity`]), and the files a process reads to open its mutual-TLS links.
//!
//! A fleet's directory (`claimnav certs --out DIR`) holds:
//!
//! | file | what | who needs it |
//! |---|---|---|
//! | `ca.pem` | the fleet's CA certificate | every process |
//! | `ca.key` | the CA's private key | nobody at run time: keep it offline |
//! | `fleet.json` | the fleet's name and robot count | every process (its access control) |
//! | `<name>.pem`, `<name>.key` | one identity's certificate and key | that process only |
//!
//! `<name>` is the identity's common name: `coordinator`, `sim`, `agent-<i>`, `observer`,
//! `operator`. Keys are ECDSA P-256; leaf certificates are valid for a year, the CA for ten.

use std::path::{Path, PathBuf};
use std::time::Duration;

use crate::error::{Error, Result};
use claimnav_protocol::acl::Identity;
use rcgen::{
    BasicConstraints, CertificateParams, DistinguishedName, DnType, ExtendedKeyUsagePurpose, IsCa,
    Issuer, KeyPair, KeyUsagePurpose,
};
use serde::{Deserialize, Serialize};

/// `fleet.json`: what every process of a secure fleet must agree on.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FleetFile {
    pub fleet: String,
    pub robots: u32,
}

const CA_DAYS: u32 = 3650;
const LEAF_DAYS: u32 = 365;
const DAY: Duration = Duration::from_secs(86_400);

fn cert_error(what: impl std::fmt::Display) -> impl FnOnce(rcgen::Error) -> Error {
    let what = what.to_string();
    move |e| Error::Protocol(format!("{what}: {e}"))
}

/// The CA's parameters: rebuilt the same way to sign with an existing CA key (the issuer is
/// named by its distinguished name and its key).
fn ca_params(fleet: &str) -> Result<CertificateParams> {
    let mut p = CertificateParams::new(Vec::<String>::new()).map_err(cert_error("CA"))?;
    let mut dn = DistinguishedName::new();
    dn.push(DnType::OrganizationName, "claimnav");
    dn.push(DnType::CommonName, format!("claimnav fleet {fleet} CA"));
    p.distinguished_name = dn;
    p.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
    p.key_usages = vec![
        KeyUsagePurpose::KeyCertSign,
        KeyUsagePurpose::CrlSign,
        KeyUsagePurpose::DigitalSignature,
    ];
    set_validity(&mut p, CA_DAYS);
    Ok(p)
}

/// Valid from an hour ago (clocks differ) to `days` from now.
fn set_validity(p: &mut CertificateParams, days: u32) {
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap_or_default();
    let now = rcgen::date_time_ymd(1970, 1, 1) + now;
    p.not_before = now - Duration::from_secs(3600);
    p.not_after = now + DAY * days;
}

fn write(path: &Path, text: &str, secret: bool) -> Result<()> {
    std::fs::write(path, text).map_err(Error::io(format!("writing {}", path.display())))?;
    if secret {
        use std::os::unix::fs::PermissionsExt as _;
        std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o600))
            .map_err(Error::io(format!("making {} private", path.display())))?;
    }
    Ok(())
}

fn read(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(Error::io(format!("reading {}", path.display())))
}

/// Signs a new key and certificate for `who` with the CA and writes them to `dir`.
fn issue(dir: &Path, issuer: &Issuer<'_, KeyPair>, who: Identity) -> Result<()> {
    let name = who.common_name();
    // The names a peer may connect to it by: the loopback, and its name (a container's host
    // name in `deploy/`).
    let mut p = CertificateParams::new(vec![
        "localhost".to_owned(),
        "127.0.0.1".to_owned(),
        name.clone(),
    ])
    .map_err(cert_error(&name))?;
    let mut dn = DistinguishedName::new();
    dn.push(DnType::OrganizationName, "claimnav");
    dn.push(DnType::CommonName, name.clone());
    p.distinguished_name = dn;
    p.is_ca = IsCa::ExplicitNoCa;
    p.key_usages = vec![KeyUsagePurpose::DigitalSignature];
    // Every link is mutual: each end is a server to some peers and a client to others.
    p.extended_key_usages = vec![
        ExtendedKeyUsagePurpose::ServerAuth,
        ExtendedKeyUsagePurpose::ClientAuth,
    ];
    set_validity(&mut p, LEAF_DAYS);
    let key = KeyPair::generate().map_err(cert_error(&name))?;
    let cert = p.signed_by(&key, issuer).map_err(cert_error(&name))?;
    write(&dir.join(format!("{name}.key")), &key.serialize_pem(), true)?;
    write(&dir.join(format!("{name}.pem")), &cert.pem(), false)
}

/// Makes a fleet's CA and a certificate for every identity of a fleet of `robots` robots in
/// `dir` (created if missing). Refuses a directory that already holds a CA: a new CA would
/// lock every running process out (renew one identity with [`renew`] instead).
pub fn make(dir: &Path, fleet: &str, robots: u32) -> Result<Vec<PathBuf>> {
    claimnav_protocol::keys::Keys::new(fleet)?;
    if dir.join("ca.key").exists() {
        return Err(Error::Argument(format!(
            "{} already holds a fleet CA (ca.key): remove it to start a new fleet, or renew one certificate with --renew NAME",
            dir.display()
        )));
    }
    std::fs::create_dir_all(dir).map_err(Error::io(format!("creating {}", dir.display())))?;
    let ca_key = KeyPair::generate().map_err(cert_error("CA key"))?;
    let params = ca_params(fleet)?;
    let ca = params.self_signed(&ca_key).map_err(cert_error("CA"))?;
    write(&dir.join("ca.key"), &ca_key.serialize_pem(), true)?;
    write(&dir.join("ca.pem"), &ca.pem(), false)?;
    let fleet_file = FleetFile {
        fleet: fleet.to_owned(),
        robots,
    };
    let text =
        serde_json::to_string_pretty(&fleet_file).map_err(|e| Error::Protocol(e.to_string()))?;
    write(&dir.join("fleet.json"), &(text + "\n"), false)?;
    let issuer = Issuer::new(params, ca_key);
    let mut written = vec![
        dir.join("ca.pem"),
        dir.join("ca.key"),
        dir.join("fleet.json"),
    ];
    for who in Identity::all(robots) {
        issue(dir, &issuer, who)?;
        written.push(dir.join(format!("{}.pem", who.common_name())));
    }
    Ok(written)
}

/// A new key and certificate for one identity, signed by the CA in `dir` (rotating a robot's
/// certificate: the old one is still valid until it expires, so a stolen one is cut off by a
/// new CA, not by a renewal).
pub fn renew(dir: &Path, name: &str) -> Result<()> {
    let who = Identity::parse(name).ok_or_else(|| {
        Error::Argument(format!(
            "{name:?} is not a fleet identity (coordinator, sim, agent-<i>, observer, operator)"
        ))
    })?;
    let fleet = read_fleet(dir)?;
    if let Identity::Agent(i) = who
        && i >= fleet.robots
    {
        return Err(Error::Argument(format!(
            "the fleet of {} has {} robots: no robot {i} (its access control would not know it)",
            dir.display(),
            fleet.robots
        )));
    }
    let ca_key = KeyPair::from_pem(&read(&dir.join("ca.key"))?)
        .map_err(cert_error(format!("{}", dir.join("ca.key").display())))?;
    let issuer = Issuer::new(ca_params(&fleet.fleet)?, ca_key);
    issue(dir, &issuer, who)
}

fn read_fleet(dir: &Path) -> Result<FleetFile> {
    let path = dir.join("fleet.json");
    serde_json::from_str(&read(&path)?)
        .map_err(|e| Error::Protocol(format!("{}: {e}", path.display())))
}

/// What a process of a secure fleet opens its links with.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Tls {
    pub ca: PathBuf,
    pub cert: PathBuf,
    pub key: PathBuf,
    pub fleet: FleetFile,
    pub me: Identity,
}

impl Tls {
    /// The files of `who` in a fleet's directory, checked to be there (a missing key is an
    /// error naming the file, not a session that silently fails to connect).
    pub fn load(dir: &Path, who: Identity) -> Result<Self> {
        let fleet = read_fleet(dir)?;
        let name = who.common_name();
        let t = Self {
            ca: dir.join("ca.pem"),
            cert: dir.join(format!("{name}.pem")),
            key: dir.join(format!("{name}.key")),
            fleet,
            me: who,
        };
        for f in [&t.ca, &t.cert, &t.key] {
            if !f.is_file() {
                return Err(Error::Argument(format!(
                    "{} is missing: {} holds no certificate for {name} (claimnav certs makes them)",
                    f.display(),
                    dir.display()
                )));
            }
        }
        Ok(t)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn a_fleet_is_made_once_and_an_identity_renewed() {
        let dir = std::env::temp_dir().join(format!("claimnav-certs-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let written = make(&dir, "f1", 3).unwrap();
        assert_eq!(written.len(), 3 + 7);
        let t = Tls::load(&dir, Identity::Agent(2)).unwrap();
        assert_eq!(t.fleet.robots, 3);
        assert!(read(&t.cert).unwrap().contains("BEGIN CERTIFICATE"));
        let e = make(&dir, "f1", 3).unwrap_err().to_string();
        assert!(e.contains("already holds a fleet CA"), "{e}");
        let before = read(&t.cert).unwrap();
        renew(&dir, "agent-2").unwrap();
        assert_ne!(read(&t.cert).unwrap(), before);
        assert!(
            renew(&dir, "agent-3")
                .unwrap_err()
                .to_string()
                .contains("no robot 3")
        );
        assert!(renew(&dir, "robot-1").is_err());
        assert!(
            Tls::load(&dir, Identity::Agent(5))
                .unwrap_err()
                .to_string()
                .contains("agent-5.pem")
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
