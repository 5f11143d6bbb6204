//! `formation certs`: the certificates of mutual TLS between the hosts of a run. One authority
//! (`ca.pem`, its key `ca.key`) made once in a folder and reused, and for each host a key and a
//! certificate it signed, naming the addresses the host is reached at (an agent's `--listen`).
//! Every host is given its own pair and `ca.pem`; `ca.key` stays where it was made.

use anyhow::{bail, Context, Result};
use rcgen::{
    BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair,
    KeyUsagePurpose,
};
use std::io::Write;
use std::os::unix::fs::OpenOptionsExt;
use std::path::{Path, PathBuf};

#[derive(clap::Args, Debug)]
pub struct CertsArgs {
    /// The folder of the certificates: its `ca.pem` and `ca.key` are used if there, made if
    /// not; each host's `NAME.pem` and `NAME.key` are written there (never over a file).
    pub dir: PathBuf,
    /// The hosts (repeatable): NAME=ADDRESS[,ADDRESS…], the name of `--host NAME=…` and the IP
    /// addresses or DNS names it is reached at (an agent's `--listen` address), or NAME alone
    /// for a host only connecting (the orchestrator's: `local`).
    #[arg(required = true, value_name = "NAME[=ADDRESS,…]")]
    pub hosts: Vec<String>,
    /// How many days the host certificates (and a new authority) are valid.
    #[arg(long, default_value_t = 365, value_parser = clap::value_parser!(u32).range(1..=3650))]
    pub days: u32,
}

/// One host of `formation certs`: its name and the addresses its certificate names.
struct HostSpec {
    name: String,
    addresses: Vec<String>,
}

fn parse_host(arg: &str) -> Result<HostSpec> {
    let (name, addresses) = match arg.split_once('=') {
        Some((n, a)) => (n, a.split(',').map(str::to_string).collect()),
        None => (arg, Vec::new()),
    };
    formation_tasks::placement::check_host_name(name).with_context(|| format!("host {arg}"))?;
    if name == "ca" {
        bail!("host {arg}: `ca` names the authority's files (ca.pem, ca.key): call the host otherwise");
    }
    for a in &addresses {
        let ok = a.parse::<std::net::IpAddr>().is_ok() || dns_name(a);
        if !ok {
            bail!("host {arg}: {a:?} is neither an IP address nor a DNS name");
        }
    }
    Ok(HostSpec {
        name: name.to_string(),
        addresses,
    })
}

/// A host name whose last label is not all digits (`999.1.1.1` is a mistyped address, not a
/// name).
fn dns_name(a: &str) -> bool {
    formation_runtime::zenoh_link::dns_name(a)
        && !a
            .rsplit('.')
            .next()
            .is_some_and(|l| l.bytes().all(|b| b.is_ascii_digit()))
}

/// Whether anything is at `path`, a dangling symbolic link included.
fn taken(path: &Path) -> bool {
    std::fs::symlink_metadata(path).is_ok()
}

/// Writes `text` to a new file `path` (never over one), readable by its owner only if
/// `secret`.
fn write_new(path: &Path, text: &str, secret: bool) -> Result<()> {
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(if secret { 0o600 } else { 0o644 })
        .open(path)
        .with_context(|| match path.exists() {
            true => format!(
                "{} exists: remove it to make it again (its host then needs the new one)",
                path.display()
            ),
            false => format!("cannot write {}", path.display()),
        })?;
    f.write_all(text.as_bytes())
        .with_context(|| format!("writing {}", path.display()))
}

fn validity(params: &mut CertificateParams, days: u32) {
    let now = time::OffsetDateTime::now_utc();
    // a clock a little behind elsewhere still accepts it
    params.not_before = now - time::Duration::hours(1);
    params.not_after = now + time::Duration::days(days.into());
}

/// The authority of `dir`: read if both its files are there, made if neither is.
fn authority(dir: &Path, days: u32) -> Result<(Issuer<'static, KeyPair>, bool)> {
    let (cert, key) = (dir.join("ca.pem"), dir.join("ca.key"));
    match (taken(&cert), taken(&key)) {
        (true, true) => {
            let key_pem = std::fs::read_to_string(&key)
                .with_context(|| format!("cannot read {}", key.display()))?;
            let cert_pem = std::fs::read_to_string(&cert)
                .with_context(|| format!("cannot read {}", cert.display()))?;
            let pair = KeyPair::from_pem(&key_pem)
                .with_context(|| format!("{}: not a private key (PEM)", key.display()))?;
            let (_, pem) = x509_parser::pem::parse_x509_pem(cert_pem.as_bytes())
                .map_err(|e| anyhow::anyhow!("{}: not PEM ({e})", cert.display()))?;
            let parsed = crate::hosts::access::x509("authority", &cert, &pem)?;
            if !parsed.is_ca() {
                bail!(
                    "{}: not an authority's certificate (a host's?): it cannot sign hosts",
                    cert.display()
                );
            }
            if !crate::hosts::access::key_of(&pair, &parsed) {
                bail!("{} is not the key of {}", key.display(), cert.display());
            }
            let issuer = Issuer::from_ca_cert_pem(&cert_pem, pair)
                .with_context(|| format!("{}: not a certificate (PEM)", cert.display()))?;
            Ok((issuer, false))
        }
        (false, false) => {
            let pair = KeyPair::generate().context("making the authority's key")?;
            let mut params = CertificateParams::new(Vec::<String>::new())?;
            params
                .distinguished_name
                .push(DnType::CommonName, "formation hosts' authority");
            params.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
            params.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign];
            validity(&mut params, days.max(3650));
            let made = params.self_signed(&pair)?;
            write_new(&key, &pair.serialize_pem(), true)?;
            write_new(&cert, &made.pem(), false)?;
            Ok((Issuer::new(params, pair), true))
        }
        (true, false) => bail!(
            "{} is there but not {}: a host certificate needs the authority's key",
            cert.display(),
            key.display()
        ),
        (false, true) => bail!(
            "{} is there but not {}: put the authority's certificate back, or remove the key",
            key.display(),
            cert.display()
        ),
    }
}

pub fn main(args: CertsArgs) -> Result<()> {
    let hosts: Vec<HostSpec> = args
        .hosts
        .iter()
        .map(|h| parse_host(h))
        .collect::<Result<_>>()?;
    for (i, h) in hosts.iter().enumerate() {
        if hosts[..i].iter().any(|o| o.name == h.name) {
            bail!("host {} is given twice", h.name);
        }
        for file in [format!("{}.pem", h.name), format!("{}.key", h.name)] {
            let path = args.dir.join(file);
            if taken(&path) {
                bail!(
                    "{} exists: remove {1}.pem and {1}.key to make host {1} again",
                    path.display(),
                    h.name
                );
            }
        }
    }
    std::fs::create_dir_all(&args.dir)
        .with_context(|| format!("cannot make {}", args.dir.display()))?;
    let (issuer, new) = authority(&args.dir, args.days)?;
    if new {
        println!(
            "made the authority {0}/ca.pem and its key {0}/ca.key (keep the key here: it signs \
             new hosts)",
            args.dir.display()
        );
    }
    for h in &hosts {
        let mut names = h.addresses.clone();
        if names.is_empty() {
            names.push(h.name.clone());
        }
        let mut params = CertificateParams::new(names)?;
        params.distinguished_name.push(DnType::CommonName, &h.name);
        params.key_usages = vec![KeyUsagePurpose::DigitalSignature];
        params.extended_key_usages = vec![
            ExtendedKeyUsagePurpose::ServerAuth,
            ExtendedKeyUsagePurpose::ClientAuth,
        ];
        params.use_authority_key_identifier_extension = true;
        validity(&mut params, args.days);
        let pair = KeyPair::generate().context("making a host's key")?;
        let cert = params.signed_by(&pair, &issuer)?;
        write_new(
            &args.dir.join(format!("{}.key", h.name)),
            &pair.serialize_pem(),
            true,
        )?;
        write_new(
            &args.dir.join(format!("{}.pem", h.name)),
            &cert.pem(),
            false,
        )?;
        println!(
            "host {}: {1}/{0}.pem and {1}/{0}.key{2}: give them and {1}/ca.pem to its \
             --tls-cert, --tls-key and --tls-ca",
            h.name,
            args.dir.display(),
            match h.addresses.is_empty() {
                true => String::new(),
                false => format!(" (for {})", h.addresses.join(", ")),
            }
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn certs(dir: &Path, hosts: &[&str]) -> Result<()> {
        main(CertsArgs {
            dir: dir.to_path_buf(),
            hosts: hosts.iter().map(|h| h.to_string()).collect(),
            days: 1,
        })
    }

    #[test]
    fn nothing_is_made_over_a_file_nor_signed_by_what_is_not_the_authority() {
        let dir = std::env::temp_dir().join(format!("certs-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let err = |d: &Path, hosts: &[&str]| certs(d, hosts).unwrap_err().to_string();
        let (a, b, c) = (dir.join("a"), dir.join("b"), dir.join("c"));
        assert!(err(&a, &["ca"]).contains("authority's files"));
        assert!(err(&a, &["n=999.1.1.1"]).contains("neither an IP address nor a DNS name"));
        certs(&a, &["h=10.0.0.2", "k"]).unwrap();
        // a stray key of a host refuses the run before any host is made
        std::fs::write(a.join("d.key"), "").unwrap();
        assert!(err(&a, &["e", "d"]).contains("d.key exists"));
        assert!(!a.join("e.pem").exists());
        // a host's certificate and key in the authority's place
        std::fs::create_dir_all(&b).unwrap();
        std::fs::copy(a.join("h.pem"), b.join("ca.pem")).unwrap();
        std::fs::copy(a.join("h.key"), b.join("ca.key")).unwrap();
        assert!(err(&b, &["x"]).contains("not an authority's certificate"));
        // the authority's certificate with another key
        std::fs::create_dir_all(&c).unwrap();
        std::fs::copy(a.join("ca.pem"), c.join("ca.pem")).unwrap();
        std::fs::copy(a.join("h.key"), c.join("ca.key")).unwrap();
        assert!(err(&c, &["x"]).contains("is not the key of"));
        for d in [&b, &c] {
            assert!(!d.join("x.pem").exists() && !d.join("x.key").exists());
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
