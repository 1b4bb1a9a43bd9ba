//! Test-time certificates for the TLS tests: a CA, a router certificate for
//! `localhost`/`127.0.0.1` and client certificates whose common name is a role, written as
//! PEM files into a fresh temporary folder that is removed when dropped. Nothing here is
//! ever committed: every run makes new keys (ECDSA P-256, rcgen).
//!
//! The files are named as `config/zenoh/tls-*.json5` expect under `certs/`: `ca.pem`,
//! `router.pem`, `router-key.pem`, `<role>.pem`, `<role>-key.pem`.

use std::path::{Path, PathBuf};

use rcgen::{
    BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair,
    KeyUsagePurpose,
};

/// A certificate authority that signs the certificates of one test.
pub struct Ca {
    issuer: Issuer<'static, KeyPair>,
    /// The CA's certificate (PEM): what clients and the router trust.
    pub cert_pem: String,
}

impl Ca {
    /// A new self-signed CA named `name`.
    pub fn new(name: &str) -> anyhow::Result<Self> {
        let mut params = CertificateParams::new(Vec::<String>::new())?;
        params.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
        params.distinguished_name.push(DnType::CommonName, name);
        params.key_usages = vec![
            KeyUsagePurpose::KeyCertSign,
            KeyUsagePurpose::CrlSign,
            KeyUsagePurpose::DigitalSignature,
        ];
        let key = KeyPair::generate()?;
        let cert_pem = params.self_signed(&key)?.pem();
        Ok(Self {
            issuer: Issuer::new(params, key),
            cert_pem,
        })
    }

    /// A certificate with common name `cn` and the subjectAltNames `names` (host names or
    /// IP addresses), for a TLS server (`server`) or client. Returns (certificate, key),
    /// both PEM.
    pub fn issue(
        &self,
        cn: &str,
        names: &[&str],
        server: bool,
    ) -> anyhow::Result<(String, String)> {
        let names: Vec<String> = names.iter().map(|n| (*n).to_owned()).collect();
        let mut params = CertificateParams::new(names)?;
        params.distinguished_name.push(DnType::CommonName, cn);
        params.use_authority_key_identifier_extension = true;
        params.key_usages = vec![KeyUsagePurpose::DigitalSignature];
        params.extended_key_usages = vec![if server {
            ExtendedKeyUsagePurpose::ServerAuth
        } else {
            ExtendedKeyUsagePurpose::ClientAuth
        }];
        let key = KeyPair::generate()?;
        let cert = params.signed_by(&key, &self.issuer)?;
        Ok((cert.pem(), key.serialize_pem()))
    }
}

/// A temporary folder of certificates, removed when dropped.
pub struct CertDir {
    /// The folder (the `certs/` of the configs).
    pub path: PathBuf,
    /// The CA that signed the router's and the roles' certificates.
    pub ca: Ca,
}

impl CertDir {
    /// A new folder under the system's temp dir holding `ca.pem`, the router's
    /// certificate (`router.pem`, `router-key.pem`: CN `router`, for `localhost` and
    /// `127.0.0.1`) and one client certificate per role (`<role>.pem`, `<role>-key.pem`,
    /// CN = the role).
    pub fn new(tag: &str, roles: &[&str]) -> anyhow::Result<Self> {
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)?
            .subsec_nanos();
        let path =
            std::env::temp_dir().join(format!("zenarm-tls-{tag}-{}-{nanos}", std::process::id()));
        std::fs::create_dir_all(&path)?;
        let dir = Self {
            path,
            ca: Ca::new("zenarm test CA")?,
        };
        dir.write("ca.pem", &dir.ca.cert_pem)?;
        let (cert, key) = dir.ca.issue("router", &["localhost", "127.0.0.1"], true)?;
        dir.write("router.pem", &cert)?;
        dir.write("router-key.pem", &key)?;
        for role in roles {
            dir.add_client(role, &dir.ca, role)?;
        }
        Ok(dir)
    }

    /// Writes `<file>.pem` and `<file>-key.pem`: a client certificate with common name
    /// `cn` signed by `ca` (which may be another CA than this folder's).
    pub fn add_client(&self, file: &str, ca: &Ca, cn: &str) -> anyhow::Result<()> {
        let (cert, key) = ca.issue(cn, &[], false)?;
        self.write(&format!("{file}.pem"), &cert)?;
        self.write(&format!("{file}-key.pem"), &key)?;
        Ok(())
    }

    /// Writes `text` to `name` in this folder.
    pub fn write(&self, name: &str, text: &str) -> anyhow::Result<PathBuf> {
        let file = self.path.join(name);
        std::fs::write(&file, text)?;
        Ok(file)
    }

    /// The shipped config `config/zenoh/<name>` with its `certs/` paths pointing into this
    /// folder, written here; returns its path.
    pub fn config(&self, repo: &Path, name: &str) -> anyhow::Result<PathBuf> {
        self.config_for(repo, name, &self.path)
    }

    /// As [`CertDir::config`], with its `certs/` paths pointing into `certs` instead.
    pub fn config_for(&self, repo: &Path, name: &str, certs: &Path) -> anyhow::Result<PathBuf> {
        let text = std::fs::read_to_string(repo.join("config/zenoh").join(name))?;
        let certs = format!("{}/", certs.display());
        anyhow::ensure!(text.contains("\"certs/"), "{name} names no certs/ file");
        self.write(name, &text.replace("\"certs/", &format!("\"{certs}")))
    }
}

impl Drop for CertDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.path);
    }
}
