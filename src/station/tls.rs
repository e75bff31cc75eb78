//! The station's TLS: a configured certificate and key (PEM), or a self-signed pair made on
//! first start and kept, so a browser that accepted it once keeps accepting it. Browsers give a
//! page the microphone only on https or on localhost, hence TLS whenever the station listens
//! beyond loopback.

use rustls::pki_types::pem::PemObject;
use rustls::pki_types::{CertificateDer, PrivateKeyDer};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Where the certificate comes from.
#[derive(Clone, Debug, PartialEq)]
pub enum CertSource {
    Files {
        cert: PathBuf,
        key: PathBuf,
    },
    /// Made for these names (host names or addresses) in this folder the first time.
    SelfSigned {
        dir: PathBuf,
        names: Vec<String>,
    },
}

/// The rustls configuration for `source`; errors name the file and what was wrong with it.
pub fn server_config(source: &CertSource) -> Result<rustls::ServerConfig, String> {
    let (cert, key) = match source {
        CertSource::Files { cert, key } => (cert.clone(), key.clone()),
        CertSource::SelfSigned { dir, names } => self_signed(dir, names)?,
    };
    let chain: Vec<CertificateDer<'static>> = CertificateDer::pem_file_iter(&cert)
        .and_then(|it| it.collect::<Result<_, _>>())
        .map_err(|e| format!("{}: expected PEM certificates: {e}", cert.display()))?;
    if chain.is_empty() {
        return Err(format!("{}: no certificate in it", cert.display()));
    }
    let key_der = PrivateKeyDer::from_pem_file(&key)
        .map_err(|e| format!("{}: expected a PEM private key: {e}", key.display()))?;
    // ring rather than rustls's newer default, aws-lc-rs: that one builds minutes of C with
    // cmake on every clean build, and ring lacks only the post-quantum key exchange.
    #[allow(deprecated)]
    let provider = rustls::crypto::ring::default_provider();
    rustls::ServerConfig::builder_with_provider(Arc::new(provider))
        .with_safe_default_protocol_versions()
        .map_err(|e| format!("TLS: {e}"))?
        .with_no_client_auth()
        .with_single_cert(chain, key_der)
        .map_err(|e| {
            format!(
                "{} and {}: the key does not fit the certificate: {e}",
                cert.display(),
                key.display()
            )
        })
}

/// The kept self-signed pair in `dir`, made now if it is not there.
fn self_signed(dir: &Path, names: &[String]) -> Result<(PathBuf, PathBuf), String> {
    let cert = dir.join("remote-cert.pem");
    let key = dir.join("remote-key.pem");
    if cert.is_file() && key.is_file() {
        return Ok((cert, key));
    }
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let made = rcgen::generate_simple_self_signed(names.to_vec())
        .map_err(|e| format!("cannot make a self-signed certificate for {names:?}: {e}"))?;
    std::fs::write(&cert, made.cert.pem()).map_err(|e| format!("{}: {e}", cert.display()))?;
    write_private(&key, &made.signing_key.serialize_pem())?;
    tracing::info!(
        "made a self-signed certificate for the remote station: {}",
        cert.display()
    );
    Ok((cert, key))
}

/// Writes a key readable by its owner only.
fn write_private(path: &Path, text: &str) -> Result<(), String> {
    use std::io::Write;
    use std::os::unix::fs::OpenOptionsExt;
    std::fs::OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(true)
        .mode(0o600)
        .open(path)
        .and_then(|mut f| f.write_all(text.as_bytes()))
        .map_err(|e| format!("{}: {e}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_self_signed_pair_is_made_once_and_kept() {
        let dir = tempfile::tempdir().unwrap();
        let source = CertSource::SelfSigned {
            dir: dir.path().to_path_buf(),
            names: vec!["localhost".into(), "192.168.1.20".into()],
        };
        server_config(&source).unwrap();
        let first = std::fs::read(dir.path().join("remote-cert.pem")).unwrap();
        server_config(&source).unwrap();
        let second = std::fs::read(dir.path().join("remote-cert.pem")).unwrap();
        assert_eq!(first, second, "the kept certificate was replaced");
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(dir.path().join("remote-key.pem"))
            .unwrap()
            .permissions()
            .mode();
        assert_eq!(mode & 0o077, 0, "the key is readable by others: {mode:o}");
    }

    #[test]
    fn a_file_that_is_not_pem_is_named_in_the_error() {
        let dir = tempfile::tempdir().unwrap();
        let cert = dir.path().join("cert.pem");
        std::fs::write(&cert, "not a certificate").unwrap();
        let source = CertSource::Files {
            cert: cert.clone(),
            key: dir.path().join("key.pem"),
        };
        let err = server_config(&source).unwrap_err();
        assert!(err.contains("cert.pem"), "{err}");
    }
}
