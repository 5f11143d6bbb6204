//! What a link between hosts must show before anything crosses it, said once for `formation
//! agent`, `formation run --host` and `formation bench --split-host`: the token (Zenoh's
//! user-password challenge) and TLS (mutual: each host a certificate of one authority, made by
//! `formation certs`). A link in clear (`tcp/…`) is only made when asked for (`--plain-tcp`).

use anyhow::{bail, Context, Result};
use formation_runtime::zenoh_link::{self, Tls};
use std::path::{Path, PathBuf};

#[derive(clap::Args, Debug, Clone, Default)]
pub struct AccessArgs {
    /// The token the other side must present: the first line of this file (the same file on
    /// every host of a run).
    #[arg(long, value_name = "FILE")]
    pub token_file: Option<PathBuf>,
    /// This host's certificate (PEM), for `tls/` links: made by `formation certs`, signed by
    /// --tls-ca.
    #[arg(long, value_name = "FILE", requires_all = ["tls_key", "tls_ca"])]
    pub tls_cert: Option<PathBuf>,
    /// This host's private key (PEM), for --tls-cert.
    #[arg(long, value_name = "FILE", requires_all = ["tls_cert", "tls_ca"])]
    pub tls_key: Option<PathBuf>,
    /// The certificate of the authority every host's certificate must be signed by (PEM): a
    /// host whose certificate it did not sign is refused.
    #[arg(long, value_name = "FILE", requires_all = ["tls_cert", "tls_key"])]
    pub tls_ca: Option<PathBuf>,
    /// Allow `tcp/` links: robot states and requests crossing in clear, for a network you
    /// trust (without it a `tcp/` endpoint is refused).
    #[arg(long)]
    pub plain_tcp: bool,
}

/// What the links of a run (or an agent) need, checked.
#[derive(Debug, Clone, Default)]
pub struct Access {
    pub token: Option<String>,
    pub tls: Option<Tls>,
}

/// Reads a token file: its first line, trimmed, at least 16 characters.
pub fn read_token(path: &Path) -> Result<String> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("{}: cannot read the token file", path.display()))?;
    let token = text.lines().next().unwrap_or("").trim().to_string();
    if token.len() < 16 {
        bail!(
            "{}: line 1: a token is at least 16 characters (e.g. `head -c 24 /dev/urandom | \
             base64 > {}`)",
            path.display(),
            path.display()
        );
    }
    Ok(token)
}

/// The text of `path`, which must hold a PEM block of one of `labels` (e.g. `CERTIFICATE`):
/// naming the file, the flag and the line where it does not.
fn read_pem(flag: &str, path: &Path, labels: &[&str]) -> Result<String> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("{flag} {}: cannot read it", path.display()))?;
    let begins: Vec<(usize, &str)> = text
        .lines()
        .enumerate()
        .filter_map(|(i, l)| l.trim().strip_prefix("-----BEGIN ").map(|r| (i + 1, r)))
        .collect();
    let Some((line, first)) = begins.first() else {
        bail!(
            "{flag} {}: no PEM block in it (a line `-----BEGIN {}-----`): is it the right file?",
            path.display(),
            labels[0]
        );
    };
    let label = first.trim_end_matches('-');
    if !labels.contains(&label) {
        bail!(
            "{flag} {}: line {line}: a {label}, where {} was wanted",
            path.display(),
            labels.join(" or ")
        );
    }
    Ok(text)
}

/// Whether `pair` is the key of `cert`.
pub fn key_of(pair: &rcgen::KeyPair, cert: &x509_parser::certificate::X509Certificate) -> bool {
    pair.public_key_raw() == cert.public_key().subject_public_key.data.as_ref()
}

/// The certificate of `pem`, from `path` given to `flag`.
pub fn x509<'a>(
    flag: &str,
    path: &Path,
    pem: &'a x509_parser::pem::Pem,
) -> Result<x509_parser::certificate::X509Certificate<'a>> {
    pem.parse_x509()
        .map_err(|e| anyhow::anyhow!("{flag} {}: not a certificate ({e})", path.display()))
}

/// Checks this host's TLS files against each other before Zenoh uses them (whose own errors
/// name neither the flag nor the file, or surface as the other side's refusal): the authority
/// is an authority, the certificate is within its dates and signed by it, the key is the
/// certificate's.
fn check_tls(cert: &Path, key: &Path, ca: &Path) -> Result<()> {
    use x509_parser::pem::parse_x509_pem;
    let parse = |flag: &str, path: &Path| -> Result<x509_parser::pem::Pem> {
        let text = read_pem(flag, path, &["CERTIFICATE"])?;
        let (_, pem) = parse_x509_pem(text.as_bytes())
            .map_err(|e| anyhow::anyhow!("{flag} {}: not PEM ({e})", path.display()))?;
        Ok(pem)
    };
    let (cert_pem, ca_pem) = (parse("--tls-cert", cert)?, parse("--tls-ca", ca)?);
    let (host, authority) = (
        x509("--tls-cert", cert, &cert_pem)?,
        x509("--tls-ca", ca, &ca_pem)?,
    );
    if !authority.is_ca() {
        bail!(
            "--tls-ca {}: a certificate, but not an authority's (a host's?): give the ca.pem \
             that `formation certs` made",
            ca.display()
        );
    }
    let (now, validity) = (x509_parser::time::ASN1Time::now(), host.validity());
    if now < validity.not_before {
        bail!(
            "--tls-cert {}: not valid until {} (is this host's clock right?)",
            cert.display(),
            validity.not_before
        );
    }
    if now > validity.not_after {
        bail!(
            "--tls-cert {}: expired on {}: make this host a new one (`formation certs`)",
            cert.display(),
            validity.not_after
        );
    }
    if host.verify_signature(Some(authority.public_key())).is_err() {
        bail!(
            "--tls-cert {} is not signed by the authority of --tls-ca {}",
            cert.display(),
            ca.display()
        );
    }
    let key_text = read_pem(
        "--tls-key",
        key,
        &["PRIVATE KEY", "EC PRIVATE KEY", "RSA PRIVATE KEY"],
    )?;
    // PKCS#8, as `formation certs` writes it (other forms are left to Zenoh)
    if key_text.contains("-----BEGIN PRIVATE KEY-----") {
        let pair = rcgen::KeyPair::from_pem(&key_text)
            .map_err(|e| anyhow::anyhow!("--tls-key {}: not a private key ({e})", key.display()))?;
        if !key_of(&pair, &host) {
            bail!(
                "--tls-key {} is not the key of --tls-cert {}",
                key.display(),
                cert.display()
            );
        }
    }
    Ok(())
}

impl AccessArgs {
    /// The access of links to (or, for an agent, from) `endpoints`, each named by the flag
    /// that gave it: every `tls/` one needs the three TLS files, every `tcp/` one
    /// `--plain-tcp`.
    pub fn resolve(&self, endpoints: &[(String, &str)]) -> Result<Access> {
        let tls = match (&self.tls_cert, &self.tls_key, &self.tls_ca) {
            (Some(cert), Some(key), Some(ca)) => {
                check_tls(cert, key, ca)?;
                Some(Tls {
                    cert: absolute(cert)?,
                    key: absolute(key)?,
                    ca: absolute(ca)?,
                })
            }
            _ => None,
        };
        for (flag, endpoint) in endpoints {
            if endpoint.starts_with("tls/") && tls.is_none() {
                bail!(
                    "{flag}: a tls/ link needs this host's certificate: give --tls-cert, \
                     --tls-key and --tls-ca (`formation certs` makes them; docs/multihost.md)"
                );
            }
            if endpoint.starts_with("tcp/") && !self.plain_tcp {
                bail!(
                    "{flag}: a tcp/ link carries the run in clear; write tls/{} with --tls-cert, \
                     --tls-key and --tls-ca (`formation certs` makes them), or say --plain-tcp \
                     on a network you trust",
                    zenoh_link::network_address(endpoint).unwrap_or_default()
                );
            }
        }
        let token = self.token_file.as_deref().map(read_token).transpose()?;
        Ok(Access { token, tls })
    }
}

/// `path` from the root (participants and Zenoh read it from other working folders).
fn absolute(path: &Path) -> Result<PathBuf> {
    std::path::absolute(path).with_context(|| format!("{}: cannot resolve it", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::commands::certs::{main as certs, CertsArgs};

    fn make(dir: &Path, hosts: &[&str]) {
        certs(CertsArgs {
            dir: dir.to_path_buf(),
            hosts: hosts.iter().map(|h| h.to_string()).collect(),
            days: 1,
        })
        .unwrap();
    }

    fn args(cert: &Path, key: &Path, ca: &Path) -> AccessArgs {
        AccessArgs {
            token_file: None,
            tls_cert: Some(cert.to_path_buf()),
            tls_key: Some(key.to_path_buf()),
            tls_ca: Some(ca.to_path_buf()),
            plain_tcp: false,
        }
    }

    #[test]
    fn a_link_in_clear_only_when_asked_for_and_tls_only_with_files_that_fit_together() {
        let dir = std::env::temp_dir().join(format!("access-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let (mine, other) = (dir.join("mine"), dir.join("other"));
        make(&mine, &["b=10.0.0.2", "c=10.0.0.3"]);
        make(&other, &["b=10.0.0.2"]);
        let f = |d: &Path, n: &str| d.join(n);
        let tcp = [("--host b".to_string(), "tcp/10.0.0.2:7447")];
        let tls = [("--host b".to_string(), "tls/10.0.0.2:7447")];
        let none = AccessArgs::default();
        let e = none.resolve(&tcp).unwrap_err().to_string();
        assert!(
            e.contains("--plain-tcp") && e.contains("tls/10.0.0.2:7447"),
            "{e}"
        );
        let plain = AccessArgs {
            plain_tcp: true,
            ..none.clone()
        };
        assert!(plain.resolve(&tcp).is_ok());
        let e = plain.resolve(&tls).unwrap_err().to_string();
        assert!(e.contains("--tls-cert"), "{e}");
        let good = args(&f(&mine, "b.pem"), &f(&mine, "b.key"), &f(&mine, "ca.pem"));
        assert_eq!(
            good.resolve(&tls).unwrap().tls.unwrap().ca,
            f(&mine, "ca.pem")
        );
        std::fs::write(f(&dir, "garbage.pem"), "nothing\n").unwrap();
        // (the files given, what the refusal must say)
        let cases = [
            (
                args(&f(&mine, "b.key"), &f(&mine, "b.pem"), &f(&mine, "ca.pem")),
                vec!["--tls-cert", "line 1", "PRIVATE KEY"],
            ),
            (
                args(
                    &f(&mine, "b.pem"),
                    &f(&mine, "b.key"),
                    &f(&dir, "garbage.pem"),
                ),
                vec!["--tls-ca", "no PEM block"],
            ),
            (
                args(&f(&mine, "b.pem"), &f(&mine, "b.key"), &f(&mine, "c.pem")),
                vec!["--tls-ca", "not an authority's"],
            ),
            (
                args(
                    &f(&other, "b.pem"),
                    &f(&other, "b.key"),
                    &f(&mine, "ca.pem"),
                ),
                vec!["--tls-cert", "not signed by the authority of --tls-ca"],
            ),
            (
                args(&f(&mine, "b.pem"), &f(&mine, "c.key"), &f(&mine, "ca.pem")),
                vec!["--tls-key", "is not the key of --tls-cert"],
            ),
        ];
        for (a, says) in cases {
            let e = a.resolve(&tls).unwrap_err().to_string();
            assert!(says.iter().all(|w| e.contains(w)), "{says:?}: {e}");
        }
        // a certificate past its dates, signed by the right authority
        let key = rcgen::KeyPair::from_pem(&std::fs::read_to_string(f(&mine, "ca.key")).unwrap())
            .unwrap();
        let issuer = rcgen::Issuer::from_ca_cert_pem(
            &std::fs::read_to_string(f(&mine, "ca.pem")).unwrap(),
            key,
        )
        .unwrap();
        let mut params = rcgen::CertificateParams::new(vec!["10.0.0.2".to_string()]).unwrap();
        params.not_before = rcgen::date_time_ymd(2020, 1, 1);
        params.not_after = rcgen::date_time_ymd(2021, 1, 1);
        let pair = rcgen::KeyPair::generate().unwrap();
        let old = params.signed_by(&pair, &issuer).unwrap();
        std::fs::write(f(&dir, "old.pem"), old.pem()).unwrap();
        std::fs::write(f(&dir, "old.key"), pair.serialize_pem()).unwrap();
        let e = args(
            &f(&dir, "old.pem"),
            &f(&dir, "old.key"),
            &f(&mine, "ca.pem"),
        )
        .resolve(&tls)
        .unwrap_err()
        .to_string();
        assert!(e.contains("expired on"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
