//! The benchmark's baseline transport: the same tick protocol over Unix datagram sockets. Each
//! participant binds one socket, `<run folder>/<name>.uds`; a sink sends every message as one
//! datagram (an 8-byte service key, then the message's bytes) to each consumer's socket, and
//! the participant's sources sort what arrives by key. A blocking wait is a `recv` with a
//! timeout, a poll a `recv` with `MSG_DONTWAIT`.
//!
//! It has no recorder, no snapshots readers and no fault recovery: it exists so `formation
//! bench` can compare iceoryx2 against the kernel's own socket path.

use super::transport::{check_snapshot, Block, Endpoint, Sink, Source, Transport};
use super::RuntimeError;
use formation_tasks::graph::{Lag, Stream};
use ipc_types::{Message, Payload};
use nix::sys::socket::{recv, MsgFlags};
use std::cell::{Cell, RefCell};
use std::collections::{HashMap, VecDeque};
use std::os::fd::AsRawFd;
use std::os::unix::net::UnixDatagram;
use std::path::{Path, PathBuf};
use std::rc::Rc;
use std::time::Duration;

/// The largest datagram: the key, a header and the largest snapshot of any run.
const MAX_DATAGRAM: usize = 8
    + std::mem::size_of::<ipc_types::Header>()
    + formation_tasks::limits::snapshot_capacity(
        formation_tasks::limits::MAX_FOLLOWERS,
        formation_tasks::limits::MAX_OBSTACLES,
    );

/// The socket a participant named `name` receives on.
pub fn socket_path(dir: &super::RunDir, name: &str) -> PathBuf {
    dir.path.join(format!("{name}.uds"))
}

/// A service name as the 8-byte key in front of each datagram (FNV-1a).
fn key(service: &str) -> u64 {
    service.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

/// A participant's socket and what has arrived on it, by service.
struct Inbox {
    socket: UnixDatagram,
    queues: HashMap<u64, VecDeque<Vec<u8>>>,
    buf: Vec<u8>,
    /// The receive timeout the socket has now.
    timeout: Cell<Option<Duration>>,
    /// Datagrams were filed since the last wait: a source may not have looked at them yet, so
    /// the next wait must not block (they are no longer in the socket to wake it).
    fresh: bool,
}

impl Inbox {
    fn file(&mut self, n: usize) {
        if n < 8 {
            return;
        }
        let mut k = [0u8; 8];
        k.copy_from_slice(&self.buf[..8]);
        // datagrams of a service nobody here reads are dropped
        if let Some(q) = self.queues.get_mut(&u64::from_le_bytes(k)) {
            q.push_back(self.buf[8..n].to_vec());
            self.fresh = true;
        }
    }

    /// Takes in every datagram waiting, without blocking.
    fn pump(&mut self) -> Result<(), RuntimeError> {
        loop {
            match recv(
                self.socket.as_raw_fd(),
                &mut self.buf,
                MsgFlags::MSG_DONTWAIT,
            ) {
                Ok(n) => self.file(n),
                Err(nix::errno::Errno::EAGAIN) => return Ok(()),
                Err(nix::errno::Errno::EINTR) => continue,
                Err(e) => return Err(RuntimeError::Uds(format!("receive: {e}"))),
            }
        }
    }

    /// Blocks for one datagram, at most `slice`.
    fn wait(&mut self, slice: Duration) -> Result<(), RuntimeError> {
        if std::mem::take(&mut self.fresh) {
            return Ok(());
        }
        let slice = slice.max(Duration::from_micros(100));
        if self.timeout.get() != Some(slice) {
            self.socket.set_read_timeout(Some(slice))?;
            self.timeout.set(Some(slice));
        }
        match self.socket.recv(&mut self.buf) {
            Ok(n) => {
                self.file(n);
                Ok(())
            }
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock
                        | std::io::ErrorKind::TimedOut
                        | std::io::ErrorKind::Interrupted
                ) =>
            {
                Ok(())
            }
            Err(e) => Err(RuntimeError::Uds(format!("receive: {e}"))),
        }
    }
}

/// One participant's socket.
pub struct Uds {
    inbox: Rc<RefCell<Inbox>>,
    dir: super::RunDir,
    path: PathBuf,
    snapshot_capacity: usize,
    ticks: Option<u64>,
}

impl Drop for Uds {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

impl Transport for Uds {
    fn open(at: &Endpoint<'_>) -> Result<Self, RuntimeError> {
        let path = socket_path(at.dir, at.me);
        if path.as_os_str().len() > super::run_dir::SOCKET_PATH_MAX {
            return Err(RuntimeError::File {
                path: path.display().to_string(),
                problem: "too long for a Unix socket; set FORMATION_RUNTIME_DIR to a shorter \
                          folder"
                    .into(),
            });
        }
        // a socket left by a killed predecessor of the same name
        let _ = std::fs::remove_file(&path);
        let socket = UnixDatagram::bind(&path)
            .map_err(|e| RuntimeError::Uds(format!("bind {}: {e}", path.display())))?;
        Ok(Self {
            inbox: Rc::new(RefCell::new(Inbox {
                socket,
                queues: HashMap::new(),
                buf: vec![0; MAX_DATAGRAM],
                timeout: Cell::new(None),
                fresh: false,
            })),
            dir: at.dir.clone(),
            path,
            snapshot_capacity: at.snapshot_capacity,
            ticks: at.ticks,
        })
    }

    fn source(&self, stream: &Stream) -> Result<Box<dyn Source>, RuntimeError> {
        let service = stream.service(&self.dir.run);
        let key = key(&service);
        self.inbox.borrow_mut().queues.entry(key).or_default();
        Ok(Box::new(UdsSource {
            inbox: Rc::clone(&self.inbox),
            key,
            payload: stream.payload,
            service,
        }))
    }

    fn sink(&self, stream: &Stream) -> Result<Box<dyn Sink>, RuntimeError> {
        let service = stream.service(&self.dir.run);
        let head = key(&service).to_le_bytes().to_vec();
        Ok(Box::new(UdsSink {
            // a datagram is both the message and the wake-up: every consumer gets it
            peers: stream
                .consumers
                .iter()
                .map(|c| Peer {
                    path: socket_path(&self.dir, &c.role.name()),
                    socket: RefCell::new(None),
                    // it takes tick k at its tick k + 1: the last tick's is never read
                    unread: match c.lag {
                        Lag::Same => None,
                        Lag::Previous => self.ticks.and_then(|n| n.checked_sub(1)),
                    },
                })
                .collect(),
            buf: RefCell::new(head),
            capacity: self.snapshot_capacity,
            service,
        }))
    }

    fn with_block<R>(
        &self,
        f: impl FnOnce(&dyn Block) -> Result<R, RuntimeError>,
    ) -> Result<R, RuntimeError> {
        f(&InboxWait(&self.inbox))
    }
}

/// Messages of one service out of the participant's inbox.
pub struct UdsSource {
    inbox: Rc<RefCell<Inbox>>,
    key: u64,
    payload: Payload,
    service: String,
}

impl Source for UdsSource {
    fn next(&mut self) -> Result<Option<Message>, RuntimeError> {
        let mut inbox = self.inbox.borrow_mut();
        let empty = inbox.queues.get(&self.key).is_none_or(VecDeque::is_empty);
        if empty {
            inbox.pump()?;
        }
        let Some(bytes) = inbox
            .queues
            .get_mut(&self.key)
            .and_then(VecDeque::pop_front)
        else {
            return Ok(None);
        };
        Message::from_bytes(self.payload, &bytes)
            .map(Some)
            .ok_or_else(|| {
                RuntimeError::Uds(format!(
                    "a datagram of {} bytes on {}, which carries {}",
                    bytes.len(),
                    self.service,
                    self.payload.name()
                ))
            })
    }
}

/// One consumer's socket, connected on first use (it is bound by then: every participant binds
/// before it says READY, and nothing but acks is sent before the first tick).
struct Peer {
    path: PathBuf,
    socket: RefCell<Option<UnixDatagram>>,
    /// The tick it is not sent: a consumer of the tick before never reads the run's last tick,
    /// and a send blocks once 10 datagrams wait at its socket (`net.unix.max_dgram_qlen`), so
    /// the world, lingering after the last tick, held every follower past the tenth in its
    /// last send.
    unread: Option<u64>,
}

impl Peer {
    fn send(&self, bytes: &[u8]) -> Result<(), RuntimeError> {
        let mut socket = self.socket.borrow_mut();
        if socket.is_none() {
            match connect(&self.path) {
                Ok(s) => *socket = Some(s),
                Err(e) if gone(&e) => return Ok(()),
                Err(e) => {
                    return Err(RuntimeError::Uds(format!(
                        "connect to {}: {e}",
                        self.path.display()
                    )))
                }
            }
        }
        let Some(s) = socket.as_ref() else {
            return Ok(());
        };
        match s.send(bytes) {
            Ok(_) => Ok(()),
            Err(e) if gone(&e) => {
                *socket = None;
                Ok(())
            }
            Err(e) => Err(RuntimeError::Uds(format!(
                "send to {}: {e}",
                self.path.display()
            ))),
        }
    }
}

/// The consumer has finished its last tick and left, as an iceoryx2 subscriber would: what it
/// was sent is dropped. (A peer that dies mid-run is caught by the clock's deadline instead.)
fn gone(e: &std::io::Error) -> bool {
    matches!(
        e.kind(),
        std::io::ErrorKind::NotFound | std::io::ErrorKind::ConnectionRefused
    )
}

fn connect(path: &Path) -> std::io::Result<UnixDatagram> {
    let s = UnixDatagram::unbound()?;
    s.connect(path)?;
    Ok(s)
}

/// Sends each message as one datagram to every consumer.
pub struct UdsSink {
    peers: Vec<Peer>,
    /// The service key, then room for one message.
    buf: RefCell<Vec<u8>>,
    /// The largest snapshot of the run.
    capacity: usize,
    service: String,
}

impl Sink for UdsSink {
    fn send(&self, message: &Message) -> Result<(), RuntimeError> {
        check_snapshot(&self.service, message, self.capacity)?;
        let mut buf = self.buf.borrow_mut();
        buf.truncate(8);
        message.write_bytes(&mut buf);
        let tick = message.header().tick;
        for p in self.peers.iter().filter(|p| p.unread != Some(tick)) {
            p.send(&buf)
                .map_err(|e| RuntimeError::Uds(format!("{}: {e}", self.service)))?;
        }
        Ok(())
    }
}

struct InboxWait<'a>(&'a Rc<RefCell<Inbox>>);

impl Block for InboxWait<'_> {
    fn block(&self, slice: Duration) -> Result<(), RuntimeError> {
        self.0.borrow_mut().wait(slice)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::run_dir::TestRun;
    use crate::RunDir;
    use formation_tasks::graph::{Consumer, Lag, StreamKind, Take};
    use formation_tasks::Role;
    use ipc_types::{Header, Tick};
    use std::time::Instant;

    fn tick(k: u64) -> Message {
        Message::Tick(Tick {
            header: Header::new(1, k),
            t: k as f64,
            last: 0,
            _pad: 0,
        })
    }

    fn endpoint<'a>(dir: &'a RunDir, me: &'a str) -> Endpoint<'a> {
        Endpoint {
            dir,
            me,
            participants: 2,
            snapshot_capacity: 64,
            notify: true,
            remote: None,
            ticks: None,
        }
    }

    /// A stream from the world to `to`.
    fn stream(name: &'static str, to: &[Role]) -> Stream {
        Stream {
            kind: StreamKind::Named(name),
            payload: Payload::Tick,
            publishers: vec![Role::World],
            consumers: to
                .iter()
                .map(|r| Consumer {
                    role: *r,
                    lag: Lag::Same,
                    take: Take::Wait,
                    wake: true,
                })
                .collect(),
        }
    }

    fn run_dir(name: &str) -> TestRun {
        TestRun::new(&format!("u{name}"))
    }

    #[test]
    fn messages_reach_their_own_source_and_a_filed_one_does_not_block_the_wait() {
        let tmp = run_dir("route");
        let dir = &tmp.dir;
        let a = Uds::open(&endpoint(dir, "world")).unwrap();
        let b = Uds::open(&endpoint(dir, "RL")).unwrap();
        let mut one = b.source(&stream("one", &[Role::Leader])).unwrap();
        let mut two = b.source(&stream("two", &[Role::Leader])).unwrap();
        let to_two = a.sink(&stream("two", &[Role::Leader])).unwrap();
        let to_nobody = a.sink(&stream("three", &[Role::Leader])).unwrap();
        to_nobody.send(&tick(9)).unwrap();
        to_two.send(&tick(5)).unwrap();
        // `one` takes in the socket's datagrams: `two`'s is filed, the unread service's dropped
        assert_eq!(one.next().unwrap(), None);
        let start = Instant::now();
        b.with_block(|w| w.block(Duration::from_secs(5))).unwrap();
        assert!(
            start.elapsed() < Duration::from_secs(4),
            "the wait blocked on a message already filed"
        );
        assert_eq!(two.next().unwrap(), Some(tick(5)));
        assert_eq!(two.next().unwrap(), None);
        // nothing new: the wait sleeps its slice
        let start = Instant::now();
        b.with_block(|w| w.block(Duration::from_millis(50)))
            .unwrap();
        assert!(start.elapsed() >= Duration::from_millis(40));
    }

    #[test]
    fn the_last_tick_is_not_sent_to_a_consumer_of_the_tick_before() {
        let tmp = run_dir("last");
        let dir = tmp.dir.clone();
        // the world lingers after the last tick and reads nothing more
        let world = Uds::open(&endpoint(&dir, "world")).unwrap();
        let mut commands = world.source(&stream("cmd", &[Role::World])).unwrap();
        let (done, finished) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let followers = Uds::open(&Endpoint {
                ticks: Some(5),
                ..endpoint(&dir, "RF1")
            })
            .unwrap();
            let mut cmd = stream("cmd", &[Role::World]);
            cmd.consumers[0].lag = Lag::Previous;
            let out = followers.sink(&cmd).unwrap();
            out.send(&tick(3)).unwrap();
            // more than the 10 datagrams a socket holds: a send that went out would block
            for _ in 0..30 {
                out.send(&tick(4)).unwrap();
            }
            let _ = done.send(());
        });
        finished
            .recv_timeout(Duration::from_secs(10))
            .expect("a send of the last tick blocked on a consumer that will never read it");
        assert_eq!(commands.next().unwrap(), Some(tick(3)));
        assert_eq!(commands.next().unwrap(), None);
    }

    #[test]
    fn a_consumer_that_has_left_is_not_an_error() {
        let tmp = run_dir("gone");
        let dir = &tmp.dir;
        let a = Uds::open(&endpoint(dir, "world")).unwrap();
        let b = Uds::open(&endpoint(dir, "RL")).unwrap();
        let out = a
            .sink(&stream("x", &[Role::Leader, Role::Follower(9)]))
            .unwrap();
        out.send(&tick(1)).unwrap();
        drop(b);
        assert!(
            !socket_path(dir, "RL").exists(),
            "a transport removes its socket"
        );
        out.send(&tick(2)).unwrap();
    }
}
