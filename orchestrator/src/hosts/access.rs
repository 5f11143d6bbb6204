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

/// Checks that `path` holds a PEM block of `label` (e.g. `CERTIFICATE`), naming the file, the
/// flag and the line where it is not.
fn check_pem(flag: &str, path: &Path, labels: &[&str]) -> Result<()> {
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
    Ok(())
}

impl AccessArgs {
    /// The access of links to (or, for an agent, from) `endpoints`, each named by the flag
    /// that gave it: every `tls/` one needs the three TLS files, every `tcp/` one
    /// `--plain-tcp`.
    pub fn resolve(&self, endpoints: &[(String, &str)]) -> Result<Access> {
        let tls = match (&self.tls_cert, &self.tls_key, &self.tls_ca) {
            (Some(cert), Some(key), Some(ca)) => {
                check_pem("--tls-cert", cert, &["CERTIFICATE"])?;
                check_pem(
                    "--tls-key",
                    key,
                    &["PRIVATE KEY", "EC PRIVATE KEY", "RSA PRIVATE KEY"],
                )?;
                check_pem("--tls-ca", ca, &["CERTIFICATE"])?;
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

    fn args(dir: &Path, files: bool, plain: bool) -> AccessArgs {
        let f = |n: &str| files.then(|| dir.join(n));
        AccessArgs {
            token_file: None,
            tls_cert: f("b.pem"),
            tls_key: f("b.key"),
            tls_ca: f("ca.pem"),
            plain_tcp: plain,
        }
    }

    #[test]
    fn a_link_in_clear_only_when_asked_for_and_tls_only_with_its_files() {
        let dir = std::env::temp_dir().join(format!("access-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let cert = "-----BEGIN CERTIFICATE-----\nMII\n-----END CERTIFICATE-----\n";
        std::fs::write(dir.join("b.pem"), cert).unwrap();
        std::fs::write(dir.join("ca.pem"), cert).unwrap();
        std::fs::write(
            dir.join("b.key"),
            "-----BEGIN PRIVATE KEY-----\nMII\n-----END PRIVATE KEY-----\n",
        )
        .unwrap();
        let tcp = [("--host b".to_string(), "tcp/10.0.0.2:7447")];
        let tls = [("--host b".to_string(), "tls/10.0.0.2:7447")];
        let e = args(&dir, false, false).resolve(&tcp).unwrap_err();
        assert!(e.to_string().contains("--plain-tcp"), "{e}");
        assert!(e.to_string().contains("tls/10.0.0.2:7447"), "{e}");
        assert!(args(&dir, false, true).resolve(&tcp).is_ok());
        let e = args(&dir, false, true).resolve(&tls).unwrap_err();
        assert!(e.to_string().contains("--tls-cert"), "{e}");
        let a = args(&dir, true, false).resolve(&tls).unwrap();
        assert_eq!(a.tls.unwrap().ca, dir.join("ca.pem"));
        // a key given for the certificate is named, with its line
        let mut swapped = args(&dir, true, false);
        swapped.tls_cert = Some(dir.join("b.key"));
        let e = swapped.resolve(&tls).unwrap_err().to_string();
        assert!(
            e.contains("--tls-cert") && e.contains("line 1") && e.contains("PRIVATE KEY"),
            "{e}"
        );
        std::fs::write(dir.join("ca.pem"), "nothing\n").unwrap();
        let e = args(&dir, true, false)
            .resolve(&tls)
            .unwrap_err()
            .to_string();
        assert!(e.contains("--tls-ca") && e.contains("no PEM block"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
