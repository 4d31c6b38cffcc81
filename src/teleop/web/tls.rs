//! The web input's HTTPS certificate: self-signed (rcgen, ECDSA P-256), made once and kept in the
//! user's config directory with its key (0600), reused while it names every host asked for and
//! has more than a day left; and the rustls server configuration over it (ring).

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{SystemTime, UNIX_EPOCH};

use base64::Engine;
use rcgen::PublicKeyData;
use serde::{Deserialize, Serialize};
use tokio_rustls::rustls;
use tokio_rustls::rustls::pki_types::pem::PemObject;
use tokio_rustls::rustls::pki_types::{CertificateDer, PrivateKeyDer};

const CERT_FILE: &str = "cert.pem";
const KEY_FILE: &str = "key.pem";
const META_FILE: &str = "ds4d-cert.json";
/// Browsers refuse server certificates valid for longer (Apple's limit for user-trusted ones is
/// 825 days; 397 is the public one); a new one is made when it runs out.
const VALID_DAYS: i64 = 397;

/// The certificate in use.
#[derive(Clone, Debug)]
pub struct Certificate {
    pub cert_pem: String,
    pub key_pem: String,
    /// The PEM file (what a user installs as trusted on the device, if they want no warning).
    pub cert_path: PathBuf,
    /// Made by this start (false: reused from an earlier one).
    pub made: bool,
    /// SHA-256 of the certificate (DER), colon-separated hex: what a browser's certificate
    /// viewer shows.
    pub sha256_hex: String,
    /// base64 SHA-256 of its SubjectPublicKeyInfo (Chromium's
    /// `--ignore-certificate-errors-spki-list`).
    pub spki_sha256_base64: String,
    /// The host names and addresses it is valid for.
    pub names: Vec<String>,
}

#[derive(Serialize, Deserialize)]
struct Meta {
    names: Vec<String>,
    not_after_unix: i64,
}

/// `$XDG_CONFIG_HOME/ds4d/web-tls`, else `~/.config/ds4d/web-tls`.
pub fn default_dir() -> Option<PathBuf> {
    let base = std::env::var_os("XDG_CONFIG_HOME")
        .filter(|v| !v.is_empty())
        .map(PathBuf::from)
        .or_else(|| {
            std::env::var_os("HOME")
                .filter(|v| !v.is_empty())
                .map(|h| PathBuf::from(h).join(".config"))
        })?;
    Some(base.join("ds4d").join("web-tls"))
}

fn now_unix() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_secs() as i64)
        .unwrap_or(0)
}

/// (year, month, day) of a day count since 1970-01-01 (the proleptic Gregorian calendar).
fn civil_from_days(days: i64) -> (i32, u8, u8) {
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = (doy - (153 * mp + 2) / 5 + 1) as u8;
    let month = if mp < 10 { mp + 3 } else { mp - 9 } as u8;
    let year = (yoe + era * 400 + i64::from(month <= 2)) as i32;
    (year, month, day)
}

fn sha256(bytes: &[u8]) -> Vec<u8> {
    ring::digest::digest(&ring::digest::SHA256, bytes)
        .as_ref()
        .to_vec()
}

fn describe(
    cert_pem: String,
    key_pem: String,
    cert_path: PathBuf,
    made: bool,
    names: Vec<String>,
) -> Result<Certificate, String> {
    let der = CertificateDer::from_pem_slice(cert_pem.as_bytes())
        .map_err(|e| format!("{}: {e}", cert_path.display()))?;
    let key = rcgen::KeyPair::from_pem(&key_pem).map_err(|e| format!("the key: {e}"))?;
    let sha256_hex = sha256(der.as_ref())
        .iter()
        .map(|b| format!("{b:02X}"))
        .collect::<Vec<_>>()
        .join(":");
    let spki_sha256_base64 =
        base64::engine::general_purpose::STANDARD.encode(sha256(&key.subject_public_key_info()));
    Ok(Certificate {
        cert_pem,
        key_pem,
        cert_path,
        made,
        sha256_hex,
        spki_sha256_base64,
        names,
    })
}

fn reuse(dir: &Path, names: &[String]) -> Option<Certificate> {
    let meta: Meta = serde_json::from_slice(&std::fs::read(dir.join(META_FILE)).ok()?).ok()?;
    if meta.not_after_unix < now_unix() + 86_400 || !names.iter().all(|n| meta.names.contains(n)) {
        return None;
    }
    let cert_pem = std::fs::read_to_string(dir.join(CERT_FILE)).ok()?;
    let key_pem = std::fs::read_to_string(dir.join(KEY_FILE)).ok()?;
    describe(cert_pem, key_pem, dir.join(CERT_FILE), false, meta.names).ok()
}

/// Writes `bytes` to `path` through a temporary file and a rename, with `mode`.
fn write_atomic(path: &Path, bytes: &[u8], mode: u32) -> std::io::Result<()> {
    use std::io::Write;
    #[cfg(unix)]
    use std::os::unix::fs::OpenOptionsExt;
    let temporary = path.with_extension(format!("tmp-{}", std::process::id()));
    let mut options = std::fs::OpenOptions::new();
    options.write(true).create(true).truncate(true);
    #[cfg(unix)]
    options.mode(mode);
    #[cfg(not(unix))]
    let _ = mode;
    let mut file = options.open(&temporary)?;
    file.write_all(bytes)?;
    file.sync_all()?;
    std::fs::rename(&temporary, path)
}

/// The certificate in `dir` if it is still good for `names`, else a new one (for `names` and
/// those it had), written there.
pub fn load_or_make(dir: &Path, names: &[String]) -> Result<Certificate, String> {
    if let Some(existing) = reuse(dir, names) {
        return Ok(existing);
    }
    let mut all: Vec<String> = ["localhost", "127.0.0.1", "::1"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    // keep the names of a certificate this one replaces (a phone that paired stays valid)
    if let Some(meta) = std::fs::read(dir.join(META_FILE))
        .ok()
        .and_then(|b| serde_json::from_slice::<Meta>(&b).ok())
    {
        all.extend(meta.names);
    }
    all.extend(names.iter().cloned());
    let mut seen = std::collections::BTreeSet::new();
    all.retain(|n| !n.is_empty() && seen.insert(n.clone()));

    let key = rcgen::KeyPair::generate().map_err(|e| format!("a new key: {e}"))?;
    let mut params =
        rcgen::CertificateParams::new(all.clone()).map_err(|e| format!("names {all:?}: {e}"))?;
    params.distinguished_name.push(
        rcgen::DnType::CommonName,
        "ds4d teleoperation (self-signed)",
    );
    let today = now_unix().div_euclid(86_400);
    let (y, m, d) = civil_from_days(today - 1);
    params.not_before = rcgen::date_time_ymd(y, m, d);
    let (y, m, d) = civil_from_days(today + VALID_DAYS);
    params.not_after = rcgen::date_time_ymd(y, m, d);
    let cert = params
        .self_signed(&key)
        .map_err(|e| format!("signing the certificate: {e}"))?;

    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let _ = std::fs::set_permissions(dir, std::fs::Permissions::from_mode(0o700));
    }
    let write = |file: &str, bytes: &[u8], mode: u32| {
        write_atomic(&dir.join(file), bytes, mode)
            .map_err(|e| format!("{}: {e}", dir.join(file).display()))
    };
    let key_pem = key.serialize_pem();
    write(KEY_FILE, key_pem.as_bytes(), 0o600)?;
    write(CERT_FILE, cert.pem().as_bytes(), 0o644)?;
    let meta = Meta {
        names: all.clone(),
        not_after_unix: (today + VALID_DAYS) * 86_400,
    };
    let meta_json = serde_json::to_vec_pretty(&meta).map_err(|e| e.to_string())?;
    write(META_FILE, &meta_json, 0o644)?;
    describe(cert.pem(), key_pem, dir.join(CERT_FILE), true, all)
}

/// rustls over `certificate` (HTTP/1.1, TLS 1.2 and 1.3, ring).
pub fn server_config(certificate: &Certificate) -> Result<Arc<rustls::ServerConfig>, String> {
    let chain = CertificateDer::pem_slice_iter(certificate.cert_pem.as_bytes())
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| format!("the certificate: {e}"))?;
    let key = PrivateKeyDer::from_pem_slice(certificate.key_pem.as_bytes())
        .map_err(|e| format!("the key: {e}"))?;
    // ring, deprecated in rustls 0.23.48 for having no post-quantum key exchange: aws-lc-rs
    // has it but needs cmake and a C build; for a pairing page on loopback or the LAN, X25519 and
    // P-256 are what the browsers offer alongside
    #[allow(deprecated)]
    let provider = rustls::crypto::ring::default_provider();
    let mut config = rustls::ServerConfig::builder_with_provider(Arc::new(provider))
        .with_safe_default_protocol_versions()
        .map_err(|e| e.to_string())?
        .with_no_client_auth()
        .with_single_cert(chain, key)
        .map_err(|e| format!("the certificate and key: {e}"))?;
    config.alpn_protocols = vec![b"http/1.1".to_vec()];
    // No TLS 1.3 session tickets (rustls sends two after every handshake): a paired device
    // reconnects rarely and a new start has a new certificate anyway, and a ticket that arrives
    // while a client writes its first request races in clients that read and write one TLS
    // socket from two threads (Python's websockets sync client on Debian 12's Python 3.11 and
    // OpenSSL 3.0: tests/teleop_web_refusals.rs, four side by side, had a handshake request go
    // unanswered in 11 of 112 runs with tickets; in 0 of 40 with the client held to TLS 1.2,
    // which sends none after the handshake, and 0 of 96 without them)
    config.send_tls13_tickets = 0;
    Ok(Arc::new(config))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn civil_dates() {
        assert_eq!(civil_from_days(0), (1970, 1, 1));
        assert_eq!(civil_from_days(19_723), (2024, 1, 1));
        assert_eq!(civil_from_days(20_453), (2025, 12, 31));
        assert_eq!(civil_from_days(11_016), (2000, 2, 29));
    }

    #[test]
    fn the_certificate_is_made_once_reused_and_remade_for_a_new_name() {
        let dir = std::env::temp_dir().join(format!("ds4d-tls-test-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let first = load_or_make(&dir, &["127.0.0.1".into()]).unwrap();
        assert!(first.made);
        assert!(first.names.contains(&"localhost".to_string()));
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            let mode = std::fs::metadata(dir.join(KEY_FILE))
                .unwrap()
                .permissions()
                .mode();
            assert_eq!(mode & 0o777, 0o600, "the key is private");
        }
        let again = load_or_make(&dir, &["127.0.0.1".into()]).unwrap();
        assert!(!again.made, "reused");
        assert_eq!(again.sha256_hex, first.sha256_hex);
        assert_eq!(again.spki_sha256_base64, first.spki_sha256_base64);
        assert_eq!(first.sha256_hex.len(), 32 * 3 - 1);
        server_config(&again).unwrap();
        // a host it does not name: a new certificate naming both
        let wider = load_or_make(&dir, &["192.168.1.20".into()]).unwrap();
        assert!(wider.made);
        assert_ne!(wider.sha256_hex, first.sha256_hex);
        assert!(wider.names.contains(&"127.0.0.1".to_string()));
        assert!(wider.names.contains(&"192.168.1.20".to_string()));
        assert!(!load_or_make(&dir, &["127.0.0.1".into()]).unwrap().made);
        // a damaged file: a new one, not an error
        std::fs::write(dir.join(CERT_FILE), "garbage").unwrap();
        assert!(load_or_make(&dir, &["127.0.0.1".into()]).unwrap().made);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
