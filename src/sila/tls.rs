//! The SiLA 2 server's TLS (Part B, "Encryption"): a self-signed certificate made at the
//! server's first start and kept beside its identity, carrying the server's UUID in the
//! extension the standard gives it (OID 1.3.6.1.4.1.58583), so that a client can tell the
//! server it trusts from another.

use std::net::IpAddr;
use std::path::{Path, PathBuf};

use super::SilaError;

/// The standard's certificate extension for the server's UUID, written as ASCII.
pub const UUID_OID: &[u64] = &[1, 3, 6, 1, 4, 1, 58583];

/// A server's certificate and key, as PEM.
pub struct Tls {
    pub cert_pem: String,
    pub key_pem: String,
    pub cert_path: PathBuf,
    /// Whether they were made at this start (a client must be given the new certificate).
    pub made: bool,
}

impl Tls {
    /// The SHA-256 of the certificate's DER, as `AB:CD:…`: what a person compares when they
    /// trust it.
    pub fn fingerprint(&self) -> String {
        let der = pem_der(&self.cert_pem).unwrap_or_default();
        ring::digest::digest(&ring::digest::SHA256, &der)
            .as_ref()
            .iter()
            .map(|b| format!("{b:02X}"))
            .collect::<Vec<_>>()
            .join(":")
    }
}

fn pem_der(pem: &str) -> Option<Vec<u8>> {
    use base64::Engine;
    let body: String = pem
        .lines()
        .skip_while(|l| !l.starts_with("-----BEGIN CERTIFICATE-----"))
        .skip(1)
        .take_while(|l| !l.starts_with("-----END"))
        .collect();
    base64::engine::general_purpose::STANDARD.decode(body).ok()
}

/// The names a client may reach this host by: localhost and its loopback addresses, the
/// host's name, and the addresses discovery announces for the one it listens on.
pub fn names(listen: IpAddr) -> Vec<String> {
    let mut names = vec!["localhost".to_owned(), "127.0.0.1".into(), "::1".into()];
    if let Ok(h) = std::fs::read_to_string("/proc/sys/kernel/hostname") {
        let h = h.trim();
        if !h.is_empty() && h.len() <= 253 {
            names.push(h.to_owned());
        }
    }
    if !listen.is_loopback() {
        names.extend(
            super::discovery::addresses(listen)
                .iter()
                .map(IpAddr::to_string),
        );
    }
    names.dedup();
    names
}

/// The certificate and key kept as `<stem>.crt` and `<stem>.key`, or new ones made for
/// `uuid` and `names` and written there when neither exists. One without the other, or a
/// file that is no PEM, is an error, never overwritten.
pub fn load_or_create(stem: &Path, uuid: &str, names: &[String]) -> Result<Tls, SilaError> {
    let cert_path = stem.with_extension("crt");
    let key_path = stem.with_extension("key");
    let bad = |path: &Path, why: String| SilaError::Tls {
        path: path.display().to_string(),
        why,
    };
    let read = |path: &Path| match std::fs::read_to_string(path) {
        Ok(t) => Ok(Some(t)),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(bad(path, e.to_string())),
    };
    match (read(&cert_path)?, read(&key_path)?) {
        (Some(cert_pem), Some(key_pem)) => {
            if pem_der(&cert_pem).is_none_or(|d| d.is_empty()) {
                return Err(bad(&cert_path, "it holds no PEM certificate".into()));
            }
            if !key_pem.contains("-----BEGIN") || !key_pem.contains("PRIVATE KEY-----") {
                return Err(bad(&key_path, "it holds no PEM private key".into()));
            }
            Ok(Tls {
                cert_pem,
                key_pem,
                cert_path,
                made: false,
            })
        }
        (None, None) => {
            let (cert_pem, key_pem) =
                make(uuid, names).map_err(|e| bad(&cert_path, e.to_string()))?;
            write(&key_path, &key_pem, true).map_err(|e| bad(&key_path, e.to_string()))?;
            write(&cert_path, &cert_pem, false).map_err(|e| bad(&cert_path, e.to_string()))?;
            Ok(Tls {
                cert_pem,
                key_pem,
                cert_path,
                made: true,
            })
        }
        (Some(_), None) => Err(bad(
            &key_path,
            "the certificate is there but its key is not".into(),
        )),
        (None, Some(_)) => Err(bad(
            &cert_path,
            "the key is there but its certificate is not".into(),
        )),
    }
}

fn make(uuid: &str, names: &[String]) -> Result<(String, String), rcgen::Error> {
    let mut params = rcgen::CertificateParams::new(names.to_vec())?;
    // The standard's name for a self-signed server certificate, which clients that trust
    // one found by discovery insist on.
    params
        .distinguished_name
        .push(rcgen::DnType::CommonName, "SiLA2");
    params.distinguished_name.push(
        rcgen::DnType::OrganizationName,
        format!("labrun bench {uuid}"),
    );
    params.extended_key_usages = vec![
        rcgen::ExtendedKeyUsagePurpose::ServerAuth,
        rcgen::ExtendedKeyUsagePurpose::ClientAuth,
    ];
    params.key_usages = vec![
        rcgen::KeyUsagePurpose::DigitalSignature,
        rcgen::KeyUsagePurpose::KeyEncipherment,
    ];
    params.custom_extensions = vec![rcgen::CustomExtension::from_oid_content(
        UUID_OID,
        uuid.as_bytes().to_vec(),
    )];
    let key = rcgen::KeyPair::generate()?;
    let cert = params.self_signed(&key)?;
    Ok((cert.pem(), key.serialize_pem()))
}

/// Writes a new file, never over an existing one; the key readable by its owner only.
fn write(path: &Path, text: &str, private: bool) -> std::io::Result<()> {
    use std::io::Write;
    use std::os::unix::fs::OpenOptionsExt;
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)?;
    }
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(if private { 0o600 } else { 0o644 })
        .open(path)?;
    f.write_all(text.as_bytes())?;
    f.sync_all()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_certificate_is_made_once_then_kept_and_half_a_pair_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let stem = dir.path().join("sila-server");
        let uuid = super::super::identity::new_uuid();
        let a = load_or_create(&stem, &uuid, &names("127.0.0.1".parse().unwrap())).unwrap();
        assert!(a.made);
        let der = pem_der(&a.cert_pem).unwrap();
        // The UUID is in the certificate, as the extension's ASCII content.
        assert!(der.windows(36).any(|w| w == uuid.as_bytes()));
        let b = load_or_create(&stem, &uuid, &[]).unwrap();
        assert!(!b.made);
        assert_eq!(a.fingerprint(), b.fingerprint());
        assert_eq!(a.fingerprint().len(), 32 * 3 - 1);
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(stem.with_extension("key"))
            .unwrap()
            .permissions()
            .mode();
        assert_eq!(mode & 0o077, 0, "{mode:o}");

        std::fs::remove_file(stem.with_extension("key")).unwrap();
        assert!(matches!(
            load_or_create(&stem, &uuid, &[]),
            Err(SilaError::Tls { .. })
        ));
        assert!(
            stem.with_extension("crt").exists(),
            "the certificate is left as it was"
        );
    }
}
