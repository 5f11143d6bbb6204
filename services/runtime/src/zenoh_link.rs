//! Zenoh between hosts: how a run's processes open their sessions, and the key expressions a
//! run uses. Every host of a run has one router (the orchestrator on its host, `formation agent`
//! on the others); the orchestrator's router connects to each agent's, and every participant is
//! a client of its own host's router over a Unix socket. Nothing is scouted: no multicast, no
//! gossip, no address but those given.

use super::RuntimeError;
use zenoh::Wait;

fn zerr(what: impl std::fmt::Display, e: impl std::fmt::Display) -> RuntimeError {
    RuntimeError::Zenoh(format!("{what}: {}", plain(e)))
}

/// How long a silent link stays open, in ms.
pub const LEASE_MS: u64 = 30_000;

/// The most bytes one Zenoh message of a run may carry: a run's links are low-latency links,
/// which send no fragments, and a message larger than a batch (65,535 bytes) would close the
/// link. A bundle is sent in parts below this ([`super::crossing`]), and a scenario handed to an
/// agent in pieces.
pub const MAX_MESSAGE: usize = 60_000;

/// Zenoh's threads as this program runs them: its receive, network and accept runtimes handed
/// over to the application's, whose thread both waits on the sockets and reads them. Apart, a
/// message that arrived woke one runtime's thread to see its socket ready and another's to read
/// it. Measured over two network namespaces (circle, RV and RF on the second, 10 alternating
/// runs with all four handed over): split tick p50 × 0.86, 9 runs of 10 faster. The transmit
/// runtime stays apart: handed over too (about 5 % faster still, 5 alternating runs), a run
/// whose links are not low-latency ones hung before its first tick.
pub const RUNTIME: &str = "(rx: (handover: app), net: (handover: app), acc: (handover: app))";

/// Sets Zenoh's runtimes to [`RUNTIME`] for this process and the processes it starts, unless
/// `ZENOH_RUNTIME` is set already (Zenoh's own variable, which a user may set): then it must
/// be one Zenoh can read, or this fails saying why (Zenoh itself would panic at its first
/// session). Call it first thing in `main`, while the process has one thread.
pub fn one_runtime() -> Result<(), RuntimeError> {
    match std::env::var("ZENOH_RUNTIME") {
        Err(std::env::VarError::NotPresent) => {
            std::env::set_var("ZENOH_RUNTIME", RUNTIME);
            Ok(())
        }
        Err(std::env::VarError::NotUnicode(_)) => {
            Err(RuntimeError::Argument("ZENOH_RUNTIME is not UTF-8".into()))
        }
        Ok(text) => check_runtime(&text).map_err(|e| {
            RuntimeError::Argument(format!(
                "ZENOH_RUNTIME={text:?}: Zenoh cannot read it ({e}); unset it, or write it as \
                 `{RUNTIME}`"
            ))
        }),
    }
}

/// What Zenoh reads from `ZENOH_RUNTIME` (zenoh-runtime's own parsing type is private): a
/// settings record per runtime, each optional.
#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(dead_code)] // read only to check the text
struct RuntimeSettings {
    #[serde(default)]
    app: Option<zenoh_runtime::RuntimeParam>,
    #[serde(default)]
    acc: Option<zenoh_runtime::RuntimeParam>,
    #[serde(default)]
    tx: Option<zenoh_runtime::RuntimeParam>,
    #[serde(default)]
    rx: Option<zenoh_runtime::RuntimeParam>,
    #[serde(default)]
    net: Option<zenoh_runtime::RuntimeParam>,
}

/// Reads `text` as Zenoh reads `ZENOH_RUNTIME` (RON, with implicit `Some`).
fn check_runtime(text: &str) -> Result<(), ron::error::SpannedError> {
    ron::Options::default()
        .with_default_extension(ron::extensions::Extensions::IMPLICIT_SOME)
        .from_str::<RuntimeSettings>(text)
        .map(|_| ())
}

/// The configuration every session of ours starts from: no scouting, only the endpoints given.
/// With `lowlatency` (every session of a run: its routers and its participants), a message is
/// written to the link by the thread that sends it, not queued for a transmit thread to wake
/// up for: one thread hop less per message at each session and router it passes. That needs
/// Zenoh's QoS off (there are no priorities to keep apart), and both ends of a link to ask for
/// it.
fn base(mode: &str, lowlatency: bool) -> Result<zenoh::Config, RuntimeError> {
    let mut c = zenoh::Config::default();
    for (key, value) in [
        ("mode", format!("\"{mode}\"")),
        ("scouting/multicast/enabled", "false".into()),
        ("scouting/gossip/enabled", "false".into()),
        ("listen/endpoints", "[]".into()),
        ("connect/endpoints", "[]".into()),
        // the admin space answers queries about the session: ours answer nothing
        ("adminspace/enabled", "false".into()),
        // a link may be silent this long before its session is closed (Zenoh's default is
        // 10 s): as long as a participant waits for a peer by default (`--give-up`)
        ("transport/link/tx/lease", LEASE_MS.to_string()),
    ] {
        c.insert_json5(key, &value)
            .map_err(|e| zerr(format!("setting {key}"), e))?;
    }
    if lowlatency {
        for (key, value) in [
            ("transport/unicast/lowlatency", "true"),
            ("transport/unicast/qos/enabled", "false"),
        ] {
            c.insert_json5(key, value)
                .map_err(|e| zerr(format!("setting {key}"), e))?;
        }
    }
    Ok(c)
}

/// The user every session of a run with a token authenticates as; the token is its password.
const USER: &str = "formation";

/// Writes the credentials file of a run with `token` to `path` (owner-only): Zenoh's
/// user-password dictionary, which also gives this host's participants their credentials.
pub fn write_credentials(path: &std::path::Path, token: &str) -> Result<(), RuntimeError> {
    use std::io::Write;
    use std::os::unix::fs::OpenOptionsExt;
    let _ = std::fs::remove_file(path);
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(0o600)
        .custom_flags(nix::libc::O_NOFOLLOW)
        .open(path)
        .map_err(|e| zerr(format!("writing {}", path.display()), e))?;
    writeln!(f, "{USER}:{token}").map_err(|e| zerr(format!("writing {}", path.display()), e))
}

/// Makes the sessions of `c` authenticate (and require authentication) with the credentials
/// in the file at `path` (made by [`write_credentials`]): Zenoh's challenge-response, so the
/// token itself never crosses the wire.
fn authenticate(c: &mut zenoh::Config, path: &std::path::Path) -> Result<(), RuntimeError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| zerr(format!("reading the credentials {}", path.display()), e))?;
    let password = text
        .lines()
        .next()
        .and_then(|l| l.strip_prefix(&format!("{USER}:")))
        .ok_or_else(|| RuntimeError::File {
            path: path.display().to_string(),
            problem: "not a credentials file".into(),
        })?;
    for (key, value) in [
        ("transport/auth/usrpwd/user", serde_json::to_string(USER)),
        (
            "transport/auth/usrpwd/password",
            serde_json::to_string(password),
        ),
        (
            "transport/auth/usrpwd/dictionary_file",
            serde_json::to_string(&path.display().to_string()),
        ),
    ] {
        let value = value.map_err(|e| zerr(key, e))?;
        c.insert_json5(key, &value).map_err(|e| zerr(key, e))?;
    }
    Ok(())
}

/// A host's certificate and key and the authority every host of the run is certified by:
/// links between hosts are then TLS 1.3, each side proving itself to the other (mutual TLS).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Tls {
    /// This host's certificate (PEM), signed by `ca`; an agent's names the address it listens on.
    pub cert: std::path::PathBuf,
    /// Its private key (PEM).
    pub key: std::path::PathBuf,
    /// The certificate of the authority the other hosts' certificates must be signed by (PEM).
    pub ca: std::path::PathBuf,
}

/// Makes the links of `c` to and from other hosts TLS with `tls`, refusing any peer without a
/// certificate of the same authority.
fn encrypt(c: &mut zenoh::Config, tls: &Tls) -> Result<(), RuntimeError> {
    let path = |p: &std::path::Path| serde_json::to_string(&p.display().to_string());
    for (key, value) in [
        ("transport/link/tls/root_ca_certificate", path(&tls.ca)),
        ("transport/link/tls/listen_certificate", path(&tls.cert)),
        ("transport/link/tls/listen_private_key", path(&tls.key)),
        ("transport/link/tls/connect_certificate", path(&tls.cert)),
        ("transport/link/tls/connect_private_key", path(&tls.key)),
        ("transport/link/tls/enable_mtls", Ok("true".into())),
        (
            "transport/link/tls/verify_name_on_connect",
            Ok("true".into()),
        ),
    ] {
        let value = value.map_err(|e| zerr(key, e))?;
        c.insert_json5(key, &value).map_err(|e| zerr(key, e))?;
    }
    Ok(())
}

/// Zenoh's error, without the source locations it puts in (`… at /…/x.rs:12.`, `… at
/// vendor/…/x.rs:202.. Retry in 4s`).
pub fn plain(e: impl std::fmt::Display) -> String {
    let mut text = e.to_string();
    let (mut from, mut removed) = (0, false);
    while let Some(i) = text[from..].find(" at ").map(|i| i + from) {
        let word_end = text[i + 4..]
            .find(char::is_whitespace)
            .map_or(text.len(), |j| i + 4 + j);
        let word = &text[i + 4..word_end];
        if word.contains(".rs:") {
            // `x.rs:202..`: the location's own full stop, then the sentence's
            let end_of_sentence = word.ends_with("..");
            text.replace_range(i..word_end, if end_of_sentence { "." } else { "" });
            removed = true;
        } else {
            from = i + 4;
        }
    }
    match removed {
        true => text.trim_end_matches('.').to_string(),
        false => text,
    }
}

fn json_list(endpoints: &[String]) -> String {
    serde_json::to_string(endpoints).unwrap_or_else(|_| "[]".into())
}

/// A router listening on `listen` and connecting to `connect` (each must answer within
/// `connect_timeout`, or opening fails naming it), authenticating with `credentials` if given
/// and with `tls` on its `tls/` links; later link failures are retried.
pub fn router(
    listen: &[String],
    connect: &[String],
    connect_timeout: std::time::Duration,
    credentials: Option<&std::path::Path>,
    tls: Option<&Tls>,
) -> Result<zenoh::Session, RuntimeError> {
    let mut c = base("router", true)?;
    if let Some(path) = credentials {
        authenticate(&mut c, path)?;
    }
    if let Some(tls) = tls {
        encrypt(&mut c, tls)?;
    }
    for (key, value) in [
        ("listen/endpoints", json_list(listen)),
        ("connect/endpoints", json_list(connect)),
        (
            "connect/timeout_ms",
            connect_timeout.as_millis().to_string(),
        ),
        ("connect/exit_on_failure", "true".into()),
    ] {
        c.insert_json5(key, &value)
            .map_err(|e| zerr(format!("setting {key} to {value}"), e))?;
    }
    zenoh::open(c).wait().map_err(|e| {
        zerr(
            format!(
                "opening a router (listening on {}, connecting to {})",
                json_list(listen),
                json_list(connect)
            ),
            e,
        )
    })
}

/// A client of the router at `endpoint`, authenticating with `credentials` if given.
pub fn client(
    endpoint: &str,
    credentials: Option<&std::path::Path>,
) -> Result<zenoh::Session, RuntimeError> {
    let mut c = base("client", true)?;
    if let Some(path) = credentials {
        authenticate(&mut c, path)?;
    }
    let value = json_list(&[endpoint.to_string()]);
    c.insert_json5("connect/endpoints", &value)
        .map_err(|e| zerr(format!("setting connect/endpoints to {value}"), e))?;
    zenoh::open(c)
        .wait()
        .map_err(|e| zerr(format!("connecting to {endpoint}"), e))
}

/// A peer that connects to the router at `endpoint` and listens nowhere (so every sample goes
/// through that router): opening does not wait for the router, the session connects in the
/// background, and again whenever the link is lost; a listener that never answers is given up
/// on after 2 s a try. How `--ros2` joins a ROS 2 graph.
pub fn peer_of(endpoint: &str) -> Result<zenoh::Session, RuntimeError> {
    let mut c = base("peer", false)?;
    let value = json_list(&[endpoint.to_string()]);
    for (key, value) in [
        ("connect/endpoints", value.as_str()),
        ("connect/exit_on_failure", "false"),
        ("connect/timeout_ms", "-1"),
        ("open/return_conditions/connect_scouted", "false"),
        ("transport/unicast/open_timeout", "2000"),
    ] {
        c.insert_json5(key, value)
            .map_err(|e| zerr(format!("setting {key} to {value}"), e))?;
    }
    zenoh::open(c)
        .wait()
        .map_err(|e| zerr(format!("opening a peer of {endpoint}"), e))
}

/// The Unix-socket endpoint of a host's router in `dir`, for its own participants.
pub fn local_endpoint(dir: &std::path::Path) -> String {
    format!("unixsock-stream/{}", dir.join("zenoh.sock").display())
}

/// The key a message of iceoryx2 service `service` published on `host` travels under.
pub fn data_key(service: &str, host: &str) -> String {
    format!("{service}/from/{host}")
}

/// The key expressions of an agent's requests, of its participants' exits and of its
/// liveliness.
pub mod agent {
    pub fn requests(name: &str) -> String {
        format!("formation/agent/{name}/request")
    }
    pub fn exits(name: &str, run: &str) -> String {
        format!("formation/agent/{name}/exits/{run}")
    }
    pub fn alive(name: &str) -> String {
        format!("formation/agent/{name}/alive")
    }
    /// The orchestrator's liveliness for run `run`: an agent ends the run's processes when it
    /// goes.
    pub fn orchestrator(run: &str) -> String {
        format!("formation/orchestrator/{run}")
    }
}

/// Whether `host` is an IP address (IPv6 in brackets) or a host name (labels of letters,
/// digits and `-`, not at a label's ends, at most 253 bytes).
fn is_host(host: &str) -> bool {
    if let Some(v6) = host.strip_prefix('[').and_then(|h| h.strip_suffix(']')) {
        return v6.parse::<std::net::Ipv6Addr>().is_ok();
    }
    host.parse::<std::net::Ipv4Addr>().is_ok() || dns_name(host)
}

/// Whether `name` is a host name: labels of letters, digits and `-` (not at a label's ends),
/// at most 253 bytes.
pub fn dns_name(name: &str) -> bool {
    name.len() <= 253
        && name.split('.').all(|label| {
            !label.is_empty()
                && label.len() <= 63
                && label
                    .bytes()
                    .all(|b| b.is_ascii_alphanumeric() || b == b'-')
                && !label.starts_with('-')
                && !label.ends_with('-')
        })
}

/// The `HOST:PORT` of a link to another host (`tcp/HOST:PORT` or `tls/HOST:PORT`).
pub fn network_address(e: &str) -> Option<&str> {
    e.strip_prefix("tcp/").or_else(|| e.strip_prefix("tls/"))
}

/// Whether `e` can be a Zenoh endpoint of ours (`tls/HOST:PORT`, `tcp/HOST:PORT` or
/// `unixsock-stream/PATH`, a path that is a socket or nothing yet).
pub fn check_endpoint(e: &str) -> Result<(), RuntimeError> {
    let ok = network_address(e).is_some_and(|a| {
        a.rsplit_once(':').is_some_and(|(host, p)| {
            is_host(host)
                && p.bytes().all(|b| b.is_ascii_digit())
                && p.parse::<u16>().is_ok_and(|p| p > 0)
        })
    }) || e.strip_prefix("unixsock-stream/").is_some_and(|p| {
        use std::os::unix::fs::FileTypeExt;
        !p.is_empty() && std::fs::metadata(p).map_or(true, |m| m.file_type().is_socket())
    });
    if ok {
        Ok(())
    } else {
        Err(RuntimeError::Argument(format!(
            "endpoint {e:?}: write tls/ADDRESS:PORT (e.g. tls/192.168.1.20:7447), or \
             tcp/ADDRESS:PORT for a link in clear"
        )))
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn zenoh_runtime_settings_are_read_as_zenoh_reads_them() {
        for good in [
            super::RUNTIME,
            "()",
            "(tx: (handover: app))",
            "(app: (worker_threads: 2), rx: (max_blocking_threads: 1))",
        ] {
            assert!(super::check_runtime(good).is_ok(), "{good}");
        }
        for bad in [
            "",
            "garbage((",
            "(foo: (worker_threads: 1))",
            "(rx: (handover: nowhere))",
            "(app: (threads: 1))",
        ] {
            assert!(super::check_runtime(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn zenoh_s_source_locations_are_left_out() {
        assert_eq!(
            super::plain("Timeout! at /root/.cargo/registry/src/x/zenoh-1.10.2/src/a.rs:388."),
            "Timeout!"
        );
        assert_eq!(
            super::plain(
                "alert DecryptError at vendor/zenoh-link-tls/src/unicast.rs:202.. Retry in 4s"
            ),
            "alert DecryptError. Retry in 4s"
        );
        assert_eq!(super::plain("look at this."), "look at this.");
    }
}
