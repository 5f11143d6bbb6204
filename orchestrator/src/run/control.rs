//! The control socket of a live run (`<run folder>/control.sock`): how `formation fault` (and a
//! viewer, in process) asks the run's orchestrator for a fault now. A request is one JSON line,
//! `{"fault": "kill:RF1"}`; the answer is one JSON line, `{"record": {…}}` (the fault's record
//! as `summary.json` will list it, with the tick it went out at) or `{"error": "…"}`. The
//! orchestrator injects it at its next look, through the same path as `--fault`, so it is
//! recorded and recovered like any other; nothing here signals a process.
//!
//! The socket lives in the user's own runtime folder (mode 0700), so only the user reaches it.

use anyhow::{anyhow, bail, Context, Result};
use formation_runtime::RunDir;
use serde::{Deserialize, Serialize};
use std::io::{BufRead, BufReader, Read, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};
use std::time::Duration;

/// How long a request waits for the run to answer: the recorder looks at least every tick.
pub const ANSWER_WITHIN: Duration = Duration::from_secs(30);
/// How long a connection may take to send its request.
const READ_WITHIN: Duration = Duration::from_secs(5);
/// The longest request line.
const MAX_REQUEST: u64 = 4096;

/// What a client sends.
#[derive(Debug, Serialize, Deserialize)]
pub struct Wire {
    pub fault: String,
}

/// A request for a fault now, and where its answer goes.
pub struct Request {
    pub fault: String,
    pub answer: mpsc::Sender<Result<serde_json::Value, String>>,
}

impl Request {
    /// Asks the run behind `to` for `fault` and waits for the answer.
    pub fn ask(to: &mpsc::Sender<Request>, fault: String) -> Result<serde_json::Value, String> {
        let (answer, reply) = mpsc::channel();
        to.send(Request { fault, answer })
            .map_err(|_| "the run is over".to_string())?;
        match reply.recv_timeout(ANSWER_WITHIN) {
            Ok(result) => result,
            Err(mpsc::RecvTimeoutError::Timeout) => {
                Err(format!("the run did not answer within {ANSWER_WITHIN:?}"))
            }
            Err(mpsc::RecvTimeoutError::Disconnected) => Err("the run is over".into()),
        }
    }
}

/// The socket of run `dir`.
pub fn socket_path(dir: &RunDir) -> PathBuf {
    dir.path.join("control.sock")
}

/// Connections answered at once, at most: a client beyond them is told the run is busy.
const MAX_CLIENTS: usize = 16;

/// The run's control socket, served by a thread of its own until dropped; each connection is
/// answered by a thread of its own, so no client holds up another, the run or its end.
pub struct Control {
    /// Requests from the socket and from a viewer (none once the run is over).
    requests: Option<mpsc::Receiver<Request>>,
    /// Where a request in process goes (a viewer's, [`crate::view::steer`]).
    sender: mpsc::Sender<Request>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Control {
    /// Listens on run `dir`'s control socket.
    pub fn serve(dir: &RunDir) -> Result<Self> {
        let path = socket_path(dir);
        let listener = UnixListener::bind(&path)
            .with_context(|| format!("listening on {}", path.display()))?;
        listener.set_nonblocking(true)?;
        let (sender, requests) = mpsc::channel();
        let stop = Arc::new(AtomicBool::new(false));
        let thread = {
            let stop = Arc::clone(&stop);
            let sender = sender.clone();
            std::thread::Builder::new()
                .name("control".into())
                .spawn(move || accept(listener, sender, stop))?
        };
        Ok(Self {
            requests: Some(requests),
            sender,
            stop,
            thread: Some(thread),
        })
    }

    /// Where requests from this process go, answered as the socket's are.
    pub fn sender(&self) -> mpsc::Sender<Request> {
        self.sender.clone()
    }

    /// The requests that came since the last call.
    pub fn take_requests(&self) -> Vec<Request> {
        self.requests
            .as_ref()
            .map(|r| r.try_iter().collect())
            .unwrap_or_default()
    }
}

impl Drop for Control {
    fn drop(&mut self) {
        // the requests still queued are answered "the run is over" as they are dropped
        self.requests = None;
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Takes connections until `stop`, each answered by a thread of its own.
fn accept(listener: UnixListener, to: mpsc::Sender<Request>, stop: Arc<AtomicBool>) {
    use std::os::fd::AsFd;
    let clients = Arc::new(std::sync::atomic::AtomicUsize::new(0));
    while !stop.load(Ordering::Relaxed) {
        let mut fds = [nix::poll::PollFd::new(
            listener.as_fd(),
            nix::poll::PollFlags::POLLIN,
        )];
        // wakes for a connection, or to look at `stop`
        let _ = nix::poll::poll(&mut fds, nix::poll::PollTimeout::from(100u8));
        while let Ok((stream, _)) = listener.accept() {
            if clients.load(Ordering::Relaxed) >= MAX_CLIENTS {
                let _ = reply(
                    &stream,
                    &serde_json::json!({ "error": "the run is busy: ask again" }),
                );
                continue;
            }
            clients.fetch_add(1, Ordering::Relaxed);
            let (to, count) = (to.clone(), Arc::clone(&clients));
            let spawned = std::thread::Builder::new()
                .name("control-client".into())
                .spawn(move || {
                    if let Err(e) = answer(stream, &to) {
                        tracing::debug!("control socket: {e:#}");
                    }
                    count.fetch_sub(1, Ordering::Relaxed);
                });
            if spawned.is_err() {
                clients.fetch_sub(1, Ordering::Relaxed);
            }
        }
    }
}

/// Reads one request line from `stream` within [`READ_WITHIN`] in all, however slowly it
/// comes: what came, as text.
fn read_request(stream: &UnixStream) -> Result<String> {
    let end = std::time::Instant::now() + READ_WITHIN;
    let mut bytes = Vec::new();
    let mut buf = [0u8; 512];
    while !bytes.contains(&b'\n') && (bytes.len() as u64) < MAX_REQUEST {
        let left = end.saturating_duration_since(std::time::Instant::now());
        if left.is_zero() {
            anyhow::bail!("no request within {READ_WITHIN:?}");
        }
        stream.set_read_timeout(Some(left))?;
        match (&*stream).read(&mut buf)? {
            0 => break,
            n => bytes.extend_from_slice(&buf[..n]),
        }
    }
    Ok(String::from_utf8_lossy(&bytes).into_owned())
}

/// Reads one request from `stream`, hands it to the run and writes back its answer.
fn answer(stream: UnixStream, to: &mpsc::Sender<Request>) -> Result<()> {
    stream.set_nonblocking(false)?;
    let reply_of = match read_request(&stream) {
        Err(e) => serde_json::json!({ "error": format!("{e:#}") }),
        Ok(line) => match serde_json::from_str::<Wire>(line.trim()) {
            Ok(w) => match Request::ask(to, w.fault) {
                Ok(record) => serde_json::json!({ "record": record }),
                Err(e) => serde_json::json!({ "error": e }),
            },
            Err(e) => serde_json::json!({
                "error": format!("not a request ({e}): send {{\"fault\": \"kill:RF1\"}}")
            }),
        },
    };
    reply(&stream, &reply_of)
}

fn reply(stream: &UnixStream, value: &serde_json::Value) -> Result<()> {
    let mut out = stream;
    out.set_write_timeout(Some(READ_WITHIN))?;
    writeln!(out, "{value}")?;
    Ok(())
}

/// Asks the orchestrator of run `dir` for `fault` over its control socket: the fault's record,
/// or why not.
pub fn request(dir: &RunDir, fault: &str) -> Result<serde_json::Value> {
    let path = socket_path(dir);
    let replay = dir.path.join(crate::run::external::REPLAY_FILE);
    if let Ok(of) = std::fs::read_to_string(replay) {
        bail!(
            "run {} is a replay of {of} (formation replay --external): it takes no faults",
            dir.run
        );
    }
    let stream = UnixStream::connect(&path).with_context(|| {
        format!(
            "run {} has no control socket at {} (its orchestrator is gone, or older than this \
             formation)",
            dir.run,
            path.display()
        )
    })?;
    stream.set_read_timeout(Some(ANSWER_WITHIN + READ_WITHIN))?;
    let mut out = &stream;
    writeln!(
        out,
        "{}",
        serde_json::to_string(&Wire {
            fault: fault.into()
        })?
    )?;
    let mut line = String::new();
    BufReader::new(&stream).read_line(&mut line)?;
    let reply: serde_json::Value = serde_json::from_str(&line)
        .with_context(|| format!("run {}: an answer that is not one of ours", dir.run))?;
    match (reply.get("record"), reply.get("error")) {
        (Some(record), _) => Ok(record.clone()),
        (_, Some(e)) => Err(anyhow!("{}", e.as_str().unwrap_or("refused"))),
        _ => Err(anyhow!(
            "run {}: an answer with neither record nor error",
            dir.run
        )),
    }
}
