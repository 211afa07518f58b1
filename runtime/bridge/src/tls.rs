//! The run's certificates (`covey bridge-certs`): one CA made for the run, and a certificate per
//! host signed by it, with the host's name (`covey-host-<h>`, its common name: what Zenoh's
//! access control knows a peer by) and the addresses it listens on. The CA's private key is
//! never written: once the hosts' certificates exist nobody can make another, so a peer without
//! one of them cannot join. Files are owner-only (0600) in an owner-only folder (0700); the
//! launcher removes the folder at teardown.

use covey_node::hosts::HostPlan;
use rcgen::{
    BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair,
    KeyUsagePurpose, SanType, PKCS_ECDSA_P256_SHA256,
};
use std::fs::{DirBuilder, OpenOptions};
use std::io::Write;
use std::net::IpAddr;
use std::os::unix::fs::{DirBuilderExt, OpenOptionsExt};
use std::path::{Path, PathBuf};

/// The name host `h` is known by: its certificate's common name and DNS name.
pub fn host_name(h: u32) -> String {
    format!("covey-host-{h}")
}

/// The files of one host in a certificate folder.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct HostFiles {
    pub ca: PathBuf,
    pub cert: PathBuf,
    pub key: PathBuf,
}

impl HostFiles {
    /// Host `h`'s files in `dir`.
    pub fn in_dir(dir: &Path, h: u32) -> HostFiles {
        HostFiles {
            ca: dir.join("ca.pem"),
            cert: dir.join(format!("host-{h}.pem")),
            key: dir.join(format!("host-{h}.key")),
        }
    }

    /// # Errors
    /// A file is missing (one sentence naming it).
    pub fn check(&self) -> Result<(), TlsError> {
        for p in [&self.ca, &self.cert, &self.key] {
            if !p.is_file() {
                return Err(TlsError::Missing(p.display().to_string()));
            }
        }
        Ok(())
    }
}

/// Why the certificates could not be made.
#[derive(Debug, thiserror::Error)]
pub enum TlsError {
    #[error("cannot make the run's certificates: {0}")]
    Make(#[from] rcgen::Error),
    #[error("cannot write {path}: {detail}")]
    Write { path: String, detail: String },
    #[error("the certificate file {0} is missing")]
    Missing(String),
}

/// The IP addresses of a host's listen endpoints (`tcp/10.77.0.1:7447` gives 10.77.0.1).
fn listen_ips(endpoints: &[String]) -> Vec<IpAddr> {
    let mut out = Vec::new();
    for e in endpoints {
        let addr = e.split_once('/').map_or(e.as_str(), |(_, a)| a);
        let addr = addr.split(['?', '#']).next().unwrap_or(addr);
        let host = addr.rsplit_once(':').map_or(addr, |(h, _)| h).trim_matches(['[', ']']);
        if let Ok(ip) = host.parse::<IpAddr>() {
            if !out.contains(&ip) {
                out.push(ip);
            }
        }
    }
    out
}

fn write_private(path: &Path, text: &str) -> Result<(), TlsError> {
    let fail =
        |e: std::io::Error| TlsError::Write { path: path.display().to_string(), detail: e.to_string() };
    let mut f = OpenOptions::new().write(true).create_new(true).mode(0o600).open(path).map_err(fail)?;
    f.write_all(text.as_bytes()).map_err(fail)
}

/// Makes the CA and every host's certificate and key of `plan` in `dir` (created, 0700; it must
/// not exist yet, so no stale file is ever reused).
///
/// # Errors
/// The folder exists or cannot be written, or a certificate cannot be made.
pub fn make_run_certificates(plan: &HostPlan, dir: &Path) -> Result<Vec<HostFiles>, TlsError> {
    DirBuilder::new()
        .mode(0o700)
        .create(dir)
        .map_err(|e| TlsError::Write { path: dir.display().to_string(), detail: e.to_string() })?;
    let ca_key = KeyPair::generate_for(&PKCS_ECDSA_P256_SHA256)?;
    let mut ca = CertificateParams::new(Vec::<String>::new())?;
    ca.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
    ca.distinguished_name.push(DnType::CommonName, "covey run CA");
    ca.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::DigitalSignature];
    let ca_cert = ca.self_signed(&ca_key)?;
    let issuer = Issuer::new(ca, ca_key);
    let first = HostFiles::in_dir(dir, 0);
    write_private(&first.ca, &ca_cert.pem())?;
    let mut out = Vec::new();
    for host in &plan.hosts {
        let name = host_name(host.id);
        let mut p = CertificateParams::new(vec![name.clone()])?;
        p.distinguished_name.push(DnType::CommonName, name);
        p.subject_alt_names.extend(listen_ips(&host.listen).into_iter().map(SanType::IpAddress));
        p.extended_key_usages =
            vec![ExtendedKeyUsagePurpose::ServerAuth, ExtendedKeyUsagePurpose::ClientAuth];
        p.key_usages = vec![KeyUsagePurpose::DigitalSignature];
        let key = KeyPair::generate_for(&PKCS_ECDSA_P256_SHA256)?;
        let cert = p.signed_by(&key, &issuer)?;
        let files = HostFiles::in_dir(dir, host.id);
        write_private(&files.cert, &cert.pem())?;
        write_private(&files.key, &key.serialize_pem())?;
        out.push(files);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use covey_node::hosts::{Assignment, Network};
    use std::os::unix::fs::PermissionsExt;

    #[test]
    fn the_addresses_of_endpoints_are_found() {
        let e =
            ["tcp/10.77.0.1:7447".to_string(), "tls/[::1]:9000".into(), "tcp/10.77.0.1:7448#iface=h1".into()];
        assert_eq!(listen_ips(&e), vec!["10.77.0.1".parse::<IpAddr>().unwrap(), "::1".parse().unwrap()]);
        assert!(listen_ips(&["tcp/localhost:7447".into()]).is_empty());
    }

    #[test]
    fn every_host_gets_owner_only_files_and_the_ca_key_is_never_written() {
        let dir = std::env::temp_dir().join(format!("covey-certs-test-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let pts: Vec<covey_core::Point> =
            (0..4).map(|i| covey_core::Point::new(0.1 * i as f64, 0.5)).collect();
        let plan =
            HostPlan::emulated(Network::Namespaces, &Assignment::RoundRobin, 3, &pts, "cvy1x2", &[]).unwrap();
        let files = make_run_certificates(&plan, &dir).unwrap();
        assert_eq!(files.len(), 3);
        assert_eq!(std::fs::metadata(&dir).unwrap().permissions().mode() & 0o777, 0o700);
        let mut names: Vec<String> =
            std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().file_name().into_string().unwrap()).collect();
        names.sort();
        assert_eq!(
            names,
            ["ca.pem", "host-0.key", "host-0.pem", "host-1.key", "host-1.pem", "host-2.key", "host-2.pem"]
        );
        for n in &names {
            let meta = std::fs::metadata(dir.join(n)).unwrap();
            assert_eq!(meta.permissions().mode() & 0o777, 0o600, "{n}");
        }
        assert!(std::fs::read_to_string(&files[1].cert).unwrap().starts_with("-----BEGIN CERTIFICATE-----"));
        assert!(std::fs::read_to_string(&files[1].key).unwrap().starts_with("-----BEGIN PRIVATE KEY-----"));
        files[2].check().unwrap();
        assert!(make_run_certificates(&plan, &dir).is_err(), "an existing folder is never reused");
        std::fs::remove_dir_all(&dir).unwrap();
        assert!(matches!(files[0].check(), Err(TlsError::Missing(_))));
    }
}
