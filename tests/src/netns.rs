//! Hosts for multi-host tests on one machine: each a Linux network namespace of this test's
//! own, host 0 joined to every other by a veth pair with an address on each end only (no route
//! out, no loopback address in use), and every command run in a mount namespace of its own
//! whose /dev/shm and temporary folder (`TMPDIR`, with the runtime folder in it) are fresh
//! tmpfs mounts, so nothing but the network joins two hosts. (The temporary folder is one of
//! the host's own, not /tmp itself: the programs under test may live under /tmp.)
//! Dropping [`Net`] kills whatever runs in its namespaces and removes them, even when the test
//! fails.

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

pub struct Net {
    /// Namespace names, host 0 first.
    pub ns: Vec<String>,
    /// Each host's temporary folder, a tmpfs of its own inside its mount namespace (an empty
    /// folder outside).
    tmp: Vec<std::path::PathBuf>,
    children: Vec<Child>,
}

fn ip(args: &[&str]) -> Result<(), String> {
    let o = Command::new("ip")
        .args(args)
        .output()
        .map_err(|e| format!("ip {args:?}: {e}"))?;
    if o.status.success() {
        Ok(())
    } else {
        Err(format!(
            "ip {}: {}",
            args.join(" "),
            String::from_utf8_lossy(&o.stderr).trim()
        ))
    }
}

impl Net {
    /// `hosts` namespaces named after `tag`; panics, loudly, where network namespaces cannot be
    /// made (a multi-host test never passes without them).
    pub fn new(tag: &str, hosts: usize) -> Net {
        let base = format!("f{}{tag}", std::process::id());
        let mut net = Net {
            ns: Vec::new(),
            tmp: Vec::new(),
            children: Vec::new(),
        };
        for i in 0..hosts {
            // short: the runtime folder in it is at most 30 bytes
            let tmp = std::env::temp_dir().join(format!("{base}{i}"));
            let _ = std::fs::remove_dir_all(&tmp);
            if let Err(e) = std::fs::create_dir_all(&tmp) {
                panic!("making {}: {e}", tmp.display());
            }
            net.tmp.push(tmp);
            let name = format!("{base}-{i}");
            if let Err(e) = ip(&["netns", "add", &name]) {
                panic!(
                    "MULTI-HOST TEST CANNOT RUN: this machine cannot make network namespaces \
                     (needs root and iproute2): {e}"
                );
            }
            net.ns.push(name);
        }
        for i in 1..hosts {
            let (a, b) = (format!("v{i}a"), format!("v{i}b"));
            let steps: [Vec<String>; 5] = [
                vec![
                    "-n".into(),
                    net.ns[0].clone(),
                    "link".into(),
                    "add".into(),
                    a.clone(),
                    "type".into(),
                    "veth".into(),
                    "peer".into(),
                    "name".into(),
                    b.clone(),
                    "netns".into(),
                    net.ns[i].clone(),
                ],
                vec![
                    "-n".into(),
                    net.ns[0].clone(),
                    "addr".into(),
                    "add".into(),
                    format!("10.77.{i}.1/24"),
                    "dev".into(),
                    a.clone(),
                ],
                vec![
                    "-n".into(),
                    net.ns[i].clone(),
                    "addr".into(),
                    "add".into(),
                    format!("10.77.{i}.2/24"),
                    "dev".into(),
                    b.clone(),
                ],
                vec![
                    "-n".into(),
                    net.ns[0].clone(),
                    "link".into(),
                    "set".into(),
                    a,
                    "up".into(),
                ],
                vec![
                    "-n".into(),
                    net.ns[i].clone(),
                    "link".into(),
                    "set".into(),
                    b,
                    "up".into(),
                ],
            ];
            for s in steps {
                let args: Vec<&str> = s.iter().map(String::as_str).collect();
                if let Err(e) = ip(&args) {
                    panic!("making the test's network: {e}");
                }
            }
        }
        net
    }

    /// The address of host `i` (≥ 1) on its link to host 0, and host 0's on that link.
    pub fn addr(i: usize) -> String {
        format!("10.77.{i}.2")
    }

    /// The runtime folder of host `i`'s processes (in its private temporary folder).
    pub fn runtime(&self, i: usize) -> std::path::PathBuf {
        self.tmp[i].join("rt")
    }

    /// `program args…` on host `i`, in a private mount namespace with a fresh /dev/shm and
    /// temporary folder (`TMPDIR`, and the runtime folder made in it, private); `env` is added
    /// to its environment.
    pub fn command(
        &self,
        i: usize,
        program: &Path,
        args: &[&str],
        env: &[(&str, &str)],
    ) -> Command {
        let mut c = Command::new("ip");
        c.args([
            "netns",
            "exec",
            &self.ns[i],
            "unshare",
            "--mount",
            "--propagation",
            "private",
        ])
        .args([
            "sh",
            "-c",
            "mount -t tmpfs -o mode=1777 tmpfs /dev/shm && mount -t tmpfs -o mode=700 tmpfs \
             \"$TMPDIR\" && mkdir -m 700 \"$FORMATION_RUNTIME_DIR\" && exec \"$@\"",
            "sh",
        ])
        .arg(program)
        .args(args)
        .env("TMPDIR", &self.tmp[i])
        .env("FORMATION_RUNTIME_DIR", self.runtime(i))
        .stdin(Stdio::null());
        for (k, v) in env {
            c.env(k, v);
        }
        c
    }

    /// Starts `command` and keeps it, to be killed when the network goes.
    pub fn spawn(&mut self, mut command: Command) -> usize {
        let child = command.spawn().expect("starting a command on a test host");
        self.children.push(child);
        self.children.len() - 1
    }

    pub fn child(&mut self, i: usize) -> &mut Child {
        &mut self.children[i]
    }

    /// Slows what host 0 sends to host `i` (≥ 1) to `rate` (tc's token bucket, as `400kbit`).
    pub fn slow(&self, i: usize, rate: &str) {
        let dev = format!("v{i}a");
        let ns = &self.ns[0];
        let tbf = [
            "root", "tbf", "rate", rate, "burst", "32kbit", "latency", "400ms",
        ];
        ip(&[
            &["netns", "exec", ns, "tc", "qdisc", "add", "dev", &dev][..],
            &tbf,
        ]
        .concat())
        .unwrap_or_else(|e| panic!("{e}"));
    }

    /// Takes the link of host `i` (≥ 1) down or up, on its side.
    pub fn link(&self, i: usize, up: bool) {
        let dev = format!("v{i}b");
        ip(&[
            "-n",
            &self.ns[i],
            "link",
            "set",
            &dev,
            if up { "up" } else { "down" },
        ])
        .unwrap_or_else(|e| panic!("{e}"));
    }

    /// The pids of every process in namespace `i`.
    pub fn pids(&self, i: usize) -> Vec<i32> {
        Command::new("ip")
            .args(["netns", "pids", &self.ns[i]])
            .output()
            .map(|o| {
                String::from_utf8_lossy(&o.stdout)
                    .split_whitespace()
                    .filter_map(|p| p.parse().ok())
                    .collect()
            })
            .unwrap_or_default()
    }

    /// Waits until namespace `i` has no process left, at most `timeout`; whether it has none.
    pub fn empties(&self, i: usize, timeout: Duration) -> bool {
        let end = Instant::now() + timeout;
        loop {
            if self.pids(i).is_empty() {
                return true;
            }
            if Instant::now() > end {
                return false;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

impl Drop for Net {
    fn drop(&mut self) {
        // whatever runs in our namespaces was started by this test
        for i in 0..self.ns.len() {
            for pid in self.pids(i) {
                let _ = nix::sys::signal::kill(
                    nix::unistd::Pid::from_raw(pid),
                    nix::sys::signal::Signal::SIGKILL,
                );
            }
        }
        for c in &mut self.children {
            let _ = c.kill();
            let _ = c.wait();
        }
        for ns in &self.ns {
            let _ = ip(&["netns", "del", ns]);
        }
        for tmp in &self.tmp {
            // empty outside the namespaces (their tmpfs went with them)
            let _ = std::fs::remove_dir(tmp);
        }
    }
}
