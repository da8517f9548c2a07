//! `muv certs`: the fleet's certificate authority and one identity per peer, for mutual TLS
//! between a launcher and its agents ([`crate::security`]).
//!
//! ```text
//! DIR/ca.pem  DIR/ca.key          the authority (keep ca.key on the operator's machine)
//! DIR/<name>/ca.pem cert.pem key.pem   one peer's credentials: `--tls DIR/<name>`
//! ```
//!
//! A second call with the same DIR reuses its authority, so a host can join the fleet later. The
//! keys are ECDSA P-256 (rcgen's default), readable by their owner only.

use std::io::Write as _;
use std::os::unix::fs::{DirBuilderExt as _, OpenOptionsExt as _};
use std::path::{Path, PathBuf};

use rcgen::{
    BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair, KeyUsagePurpose,
};
use time::{Duration, OffsetDateTime};

use super::HostError;
use super::security::TlsFiles;

/// The authority's key in a certificates directory.
pub const CA_KEY: &str = "ca.key";

/// From when to when a certificate is valid.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Validity {
    /// The first moment it is valid.
    pub not_before: OffsetDateTime,
    /// The last.
    pub not_after: OffsetDateTime,
}

impl Validity {
    /// From an hour ago (clocks of two hosts differ a little) for `days` days.
    pub fn days(days: u32) -> Self {
        let now = OffsetDateTime::now_utc();
        Validity { not_before: now - Duration::hours(1), not_after: now + Duration::days(i64::from(days)) }
    }

    /// From `start` to `end` days from now, either in the past (negative): (-10, -1) is a
    /// certificate that expired yesterday, (7, 372) one that takes over next week.
    pub fn relative(start: i64, end: i64) -> Self {
        let now = OffsetDateTime::now_utc();
        Validity { not_before: now + Duration::days(start), not_after: now + Duration::days(end) }
    }
}

/// Makes (or reuses) the authority in `dir` and writes credentials for each of `names` into
/// `dir/<name>/`; returns those directories. An identity that exists already is refused
/// before anything is written (re-issuing one is removing its directory first).
pub fn make(dir: &Path, names: &[String], validity: Validity) -> Result<Vec<PathBuf>, HostError> {
    let bad = |path: &Path, reason: String| HostError::Credentials { path: path.to_path_buf(), reason };
    if names.is_empty() {
        return Err(bad(dir, "no identity asked for: give --name NAME (a launcher, an agent) once or more".into()));
    }
    for name in names {
        check_name(name).map_err(|reason| bad(&dir.join(name), reason))?;
        if dir.join(name).exists() {
            return Err(bad(&dir.join(name), "exists already: remove it to issue this identity again".into()));
        }
    }
    std::fs::DirBuilder::new().recursive(true).mode(0o700).create(dir).map_err(|e| bad(dir, e.to_string()))?;
    let (ca_pem, ca_key) = authority(dir, validity)?;
    let issuer = Issuer::from_ca_cert_pem(&ca_pem, &ca_key)
        .map_err(|e| bad(&dir.join(TlsFiles::CA), format!("not a certificate this can sign with: {e}")))?;
    let mut made = Vec::new();
    for name in names {
        let out = dir.join(name);
        issue(&issuer, &ca_pem, name, validity, &out)?;
        made.push(out);
    }
    Ok(made)
}

/// Writes one identity signed by `issuer` into `out` (created): ca.pem, cert.pem, key.pem.
/// Tests use it with a validity in the past (an expired certificate) or another authority's
/// issuer (a foreign one).
pub fn issue(
    issuer: &Issuer<'_, impl rcgen::SigningKey>,
    ca_pem: &str,
    name: &str,
    validity: Validity,
    out: &Path,
) -> Result<(), HostError> {
    let bad = |reason: String| HostError::Credentials { path: out.to_path_buf(), reason };
    let mut params = CertificateParams::new(vec![name.to_owned()]).map_err(|e| bad(e.to_string()))?;
    params.distinguished_name.push(DnType::CommonName, name);
    params.not_before = validity.not_before;
    params.not_after = validity.not_after;
    params.key_usages = vec![KeyUsagePurpose::DigitalSignature];
    // Every peer both listens and connects (a Zenoh peer): a server and a client certificate.
    params.extended_key_usages = vec![ExtendedKeyUsagePurpose::ServerAuth, ExtendedKeyUsagePurpose::ClientAuth];
    let key = KeyPair::generate().map_err(|e| bad(e.to_string()))?;
    let cert = params.signed_by(&key, issuer).map_err(|e| bad(e.to_string()))?;
    std::fs::DirBuilder::new().recursive(true).mode(0o700).create(out).map_err(|e| bad(e.to_string()))?;
    write(&out.join(TlsFiles::CA), ca_pem, 0o644)?;
    write(&out.join(TlsFiles::CERT), &cert.pem(), 0o644)?;
    write(&out.join(TlsFiles::KEY), &key.serialize_pem(), 0o600)
}

/// A new authority's parameters (its name, and that it signs certificates).
pub fn authority_params(validity: Validity) -> CertificateParams {
    let mut params = CertificateParams::default();
    params.distinguished_name.push(DnType::CommonName, "muv fleet CA");
    params.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
    params.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign];
    params.not_before = validity.not_before;
    // The authority outlives what it signs by default: ten years.
    params.not_after = validity.not_after.max(validity.not_before + Duration::days(3650));
    params
}

/// The authority of `dir`: read if ca.pem and ca.key are there, else made and written.
fn authority(dir: &Path, validity: Validity) -> Result<(String, KeyPair), HostError> {
    let (cert_path, key_path) = (dir.join(TlsFiles::CA), dir.join(CA_KEY));
    let bad = |path: &Path, reason: String| HostError::Credentials { path: path.to_path_buf(), reason };
    if cert_path.exists() || key_path.exists() {
        let pem = std::fs::read_to_string(&cert_path).map_err(|e| bad(&cert_path, format!("cannot read it: {e}")))?;
        let key_pem = std::fs::read_to_string(&key_path).map_err(|e| bad(&key_path, format!("cannot read it: {e}")))?;
        let key = KeyPair::from_pem(&key_pem).map_err(|e| bad(&key_path, format!("not a private key: {e}")))?;
        return Ok((pem, key));
    }
    let key = KeyPair::generate().map_err(|e| bad(dir, e.to_string()))?;
    let cert = authority_params(validity).self_signed(&key).map_err(|e| bad(dir, e.to_string()))?;
    write(&key_path, &key.serialize_pem(), 0o600)?;
    write(&cert_path, &cert.pem(), 0o644)?;
    Ok((cert.pem(), key))
}

/// An identity's name: a directory name and a certificate's common name (an agent's name, or
/// `launcher`).
fn check_name(name: &str) -> Result<(), String> {
    let ok = !name.is_empty()
        && name.len() <= 64
        && name.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-' || b == b'.')
        && !name.starts_with('.');
    match ok {
        true => Ok(()),
        false => Err(format!("identity name {name:?}: 1 to 64 ASCII letters, digits, '_', '-' or '.'")),
    }
}

/// Writes a new file with `mode` (refusing one that exists: a key is never overwritten).
fn write(path: &Path, text: &str, mode: u32) -> Result<(), HostError> {
    let bad = |reason: String| HostError::Credentials { path: path.to_path_buf(), reason };
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(mode)
        .open(path)
        .map_err(|e| bad(format!("cannot create it: {e}")))?;
    f.write_all(text.as_bytes()).and_then(|()| f.sync_all()).map_err(|e| bad(format!("cannot write it: {e}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_identity_is_issued_once_and_its_key_is_private() {
        let dir = tempfile::tempdir().unwrap();
        let made = make(dir.path(), &["launcher".into(), "b".into()], Validity::days(1)).unwrap();
        assert_eq!(made.len(), 2);
        let files = TlsFiles::from_dir(&made[1]).unwrap();
        let mode = std::os::unix::fs::PermissionsExt::mode(&std::fs::metadata(&files.key).unwrap().permissions());
        assert_eq!(mode & 0o777, 0o600);
        // The same authority for a host added later; an identity twice is refused.
        let ca = std::fs::read(dir.path().join(TlsFiles::CA)).unwrap();
        make(dir.path(), &["c".into()], Validity::days(1)).unwrap();
        assert_eq!(std::fs::read(dir.path().join("c").join(TlsFiles::CA)).unwrap(), ca);
        let again = make(dir.path(), &["b".into()], Validity::days(1)).unwrap_err();
        assert!(again.to_string().contains("exists already"), "{again}");
        assert!(make(dir.path(), &["../x".into()], Validity::days(1)).is_err());
    }
}
