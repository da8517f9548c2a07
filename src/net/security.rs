//! Who may talk to whom between hosts: mutual TLS with the operator's certificates, or, when
//! the operator says so, plain TCP.
//!
//! Every peer holds a certificate signed by one authority (the fleet's CA, [`crate::certs`]
//! makes one) and trusts only that authority: an agent accepts a connection only from a peer
//! whose certificate the CA signed and that is valid today, and a launcher connects only to
//! such an agent. TLS encrypts the link and guards it against change, so a peer outside the
//! fleet can neither start a run nor publish into one. Plain TCP (Zenoh's `tcp/` endpoints)
//! authenticates nobody: it is kept for loopback (one host, tests) and, on a network, only
//! behind an explicit `--insecure`.

use std::net::ToSocketAddrs;
use std::path::{Path, PathBuf};

use super::HostError;

/// The files of one peer's credentials, in one directory (what `muv certs` writes for each
/// name): the authority it trusts, its certificate and its private key, all PEM.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TlsFiles {
    /// `ca.pem`: the authority whose certificates this peer accepts.
    pub ca: PathBuf,
    /// `cert.pem`: this peer's certificate, signed by the authority.
    pub cert: PathBuf,
    /// `key.pem`: this peer's private key (readable by its owner only).
    pub key: PathBuf,
}

impl TlsFiles {
    /// The authority's certificate in a credentials directory.
    pub const CA: &'static str = "ca.pem";
    /// The peer's certificate in a credentials directory.
    pub const CERT: &'static str = "cert.pem";
    /// The peer's private key in a credentials directory.
    pub const KEY: &'static str = "key.pem";

    /// The credentials in `dir` (`--tls DIR`), checked: each file there and readable, and the
    /// key readable by its owner alone (as ssh insists of its keys: a key others can read is
    /// anyone's).
    pub fn from_dir(dir: &Path) -> Result<Self, HostError> {
        let files = TlsFiles { ca: dir.join(Self::CA), cert: dir.join(Self::CERT), key: dir.join(Self::KEY) };
        for path in [&files.ca, &files.cert, &files.key] {
            let bad = |reason: String| HostError::Credentials { path: path.clone(), reason };
            let meta = std::fs::metadata(path).map_err(|e| bad(format!("cannot read it: {e}")))?;
            if !meta.is_file() {
                return Err(bad("not a file".into()));
            }
            std::fs::File::open(path).map_err(|e| bad(format!("cannot read it: {e}")))?;
        }
        let meta = std::fs::metadata(&files.key)
            .map_err(|e| HostError::Credentials { path: files.key.clone(), reason: format!("cannot read it: {e}") })?;
        let mode = std::os::unix::fs::PermissionsExt::mode(&meta.permissions());
        if mode & 0o077 != 0 {
            return Err(HostError::Credentials {
                path: files.key.clone(),
                reason: format!("a private key others can read (mode {:o}): chmod 600 it", mode & 0o777),
            });
        }
        Ok(files)
    }
}

/// How a session authenticates its peers.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Security {
    /// Mutual TLS: every endpoint `tls/…`, every peer's certificate signed by the CA of
    /// [`TlsFiles::ca`].
    Tls(TlsFiles),
    /// Plain TCP, nobody authenticated, nothing encrypted. `insecure`: the operator allowed it
    /// on addresses other than loopback (`--insecure`).
    Plain {
        /// `--insecure` was given.
        insecure: bool,
    },
}

impl Security {
    /// `--tls DIR` and `--insecure` as given.
    pub fn from_flags(tls: Option<&Path>, insecure: bool) -> Result<Self, HostError> {
        match (tls, insecure) {
            (Some(_), true) => Err(HostError::Insecure {
                reason: "--tls and --insecure together: with credentials, every link is authenticated".into(),
            }),
            (Some(dir), false) => Ok(Security::Tls(TlsFiles::from_dir(dir)?)),
            (None, insecure) => Ok(Security::Plain { insecure }),
        }
    }

    /// Whether the peers of a session are authenticated (and the link encrypted).
    pub fn authenticated(&self) -> bool {
        matches!(self, Security::Tls(_))
    }

    /// Checks the endpoints a session would use against the security asked for: with TLS,
    /// every endpoint is `tls/…` (a `tcp/` one would bypass it); without, every endpoint is
    /// `tcp/…` and, unless `--insecure`, on loopback. `flag` names them in the error.
    pub fn check(&self, flag: &'static str, endpoints: &[String]) -> Result<(), HostError> {
        for e in endpoints {
            let (protocol, address) = e.split_once('/').unwrap_or(("", e));
            match self {
                Security::Tls(_) if protocol != "tls" => {
                    return Err(HostError::Insecure {
                        reason: format!(
                            "{flag} {e}: with --tls every endpoint is tls/<address> (a {protocol}/ one would \
                             carry the run unauthenticated)"
                        ),
                    });
                }
                Security::Plain { .. } if protocol == "tls" => {
                    return Err(HostError::Insecure {
                        reason: format!("{flag} {e}: a tls/ endpoint needs credentials: give --tls DIR (`muv certs`)"),
                    });
                }
                Security::Plain { insecure: false } if is_loopback(address) == Some(false) => {
                    return Err(HostError::Insecure {
                        reason: format!(
                            "{flag} {e}: not a loopback address, and plain TCP authenticates nobody: anyone who \
                             reaches it could start runs or forge their messages. Give --tls DIR (credentials \
                             made by `muv certs`), or --insecure on a network you trust"
                        ),
                    });
                }
                _ => {}
            }
        }
        Ok(())
    }

    /// Zenoh's configuration for it (`transport/link/tls/…`): the same files to listen and to
    /// connect with, client certificates required, and no check of the peer's name — the CA is
    /// the fleet's, so a certificate it signed is a member whatever address it is reached at.
    pub(crate) fn zenoh_keys(&self) -> Vec<(&'static str, String)> {
        let Security::Tls(files) = self else { return Vec::new() };
        let path = |p: &Path| serde_json::to_string(&p.display().to_string()).unwrap_or_else(|_| "\"\"".into());
        vec![
            ("transport/link/tls/root_ca_certificate", path(&files.ca)),
            ("transport/link/tls/listen_certificate", path(&files.cert)),
            ("transport/link/tls/listen_private_key", path(&files.key)),
            ("transport/link/tls/connect_certificate", path(&files.cert)),
            ("transport/link/tls/connect_private_key", path(&files.key)),
            ("transport/link/tls/enable_mtls", "true".into()),
            ("transport/link/tls/verify_name_on_connect", "false".into()),
            // A certificate that expires during a session ends its links then.
            ("transport/link/tls/close_link_on_expiration", "true".into()),
        ]
    }
}

/// Whether an endpoint's address (`127.0.0.1:7447`, `localhost:0`, `[::1]:7447`) is on this
/// host's loopback only: every address it resolves to is. `None` for one that does not
/// resolve (a bad port, an unknown name): Zenoh, with the same resolver, will say why it cannot
/// use it, and nothing can be reached through it meanwhile.
///
/// ```
/// use muv_net::security::is_loopback;
/// assert_eq!(is_loopback("127.0.0.1:7447"), Some(true));
/// assert_eq!(is_loopback("[::1]:0"), Some(true));
/// assert_eq!(is_loopback("0.0.0.0:7447"), Some(false));
/// assert_eq!(is_loopback("10.0.0.2:7447"), Some(false));
/// assert_eq!(is_loopback("localhost:x"), None);
/// ```
pub fn is_loopback(address: &str) -> Option<bool> {
    // Zenoh's endpoint may carry `?metadata` or `#config` after the address.
    let address = address.split(['?', '#']).next().unwrap_or(address);
    let addrs: Vec<_> = address.to_socket_addrs().ok()?.collect();
    (!addrs.is_empty()).then(|| addrs.iter().all(|a| a.ip().is_loopback()))
}
