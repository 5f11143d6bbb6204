//! Runs spread over hosts. Each "host" is a network namespace of the test's own with a private
//! /dev/shm and temporary folder ([`Net`]); host 0 runs the orchestrator, the others `formation agent`.
//! Every split run must give the in-process run's bytes; faults across hosts (a kill, a link
//! down for 2 s, an agent killed), a wrong token and certificates of another authority are each
//! tested; no process may be left on any host. Links are mutual TLS (certificates made by
//! `formation certs`) but in one test, which links in clear (`--plain-tcp`).

use formation_tests::netns::Net;
use formation_tests::{assert_same_run, bin_dir, summary, Sandbox};
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Output, Stdio};
use std::time::Duration;

/// A folder every namespace sees (their temporary folders are their own), removed when the
/// test ends, passed or failed.
struct Shared(PathBuf);

impl Shared {
    fn new(name: &str) -> Self {
        let d =
            Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("mh{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        Shared(d)
    }
}

impl std::ops::Deref for Shared {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.0
    }
}

impl Drop for Shared {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A token file in `dir`.
fn token(dir: &Path, name: &str, text: &str) -> String {
    let p = dir.join(name);
    std::fs::write(&p, format!("{text}\n")).unwrap();
    p.display().to_string()
}

const TOKEN: &str = "a-test-token-of-enough-length";

/// `formation certs DIR` for hosts `0..hosts` (host 0 only connects, the others at their
/// addresses): the folder of their certificates.
fn certs(dir: &Path, hosts: usize) -> PathBuf {
    let mut args = vec!["certs".to_string(), dir.display().to_string()];
    args.extend((0..hosts).map(|i| match i {
        0 => Hosts::name(0),
        _ => format!("{}={}", Hosts::name(i), Net::addr(i)),
    }));
    let o = std::process::Command::new(bin_dir().join("formation"))
        .args(&args)
        .output()
        .unwrap();
    ok(&o, "formation certs");
    dir.to_path_buf()
}

/// The TLS flags of host `name` with the certificates of `dir`, checked against the authority
/// of `ca`.
fn tls_args(dir: &Path, name: &str, ca: &Path) -> Vec<String> {
    let file = |f: String| dir.join(f).display().to_string();
    vec![
        "--tls-cert".into(),
        file(format!("{name}.pem")),
        "--tls-key".into(),
        file(format!("{name}.key")),
        "--tls-ca".into(),
        ca.join("ca.pem").display().to_string(),
    ]
}

/// A test's hosts: the network, an agent on each host but 0, and a shared folder.
struct Hosts {
    /// Dropped first: no process of the test is left when its folder goes.
    net: Net,
    dir: Shared,
    token: String,
    /// The hosts' certificates, or `None` for links in clear.
    certs: Option<PathBuf>,
    /// Agent processes' indices in the net, by host.
    agents: Vec<usize>,
}

impl Hosts {
    /// Hosts linked by mutual TLS.
    fn new(tag: &str, hosts: usize) -> Self {
        Self::with_links(tag, hosts, true)
    }

    /// Hosts linked by TLS (`tls`) or in clear.
    fn with_links(tag: &str, hosts: usize, tls: bool) -> Self {
        let dir = Shared::new(tag);
        let token = token(&dir, "token", TOKEN);
        let certs = tls.then(|| certs(&dir.join("certs"), hosts));
        let mut h = Hosts {
            net: Net::new(tag, hosts),
            dir,
            token,
            certs,
            agents: Vec::new(),
        };
        for i in 1..hosts {
            let a = h.start_agent(i);
            h.agents.push(a);
        }
        h
    }

    fn name(i: usize) -> String {
        ((b'a' + i as u8) as char).to_string()
    }

    fn endpoint(&self, i: usize) -> String {
        let scheme = if self.certs.is_some() { "tls" } else { "tcp" };
        format!("{scheme}/{}:7447", Net::addr(i))
    }

    /// The flags that let host `i`'s links through: its certificate, or `--plain-tcp`.
    fn link_args(&self, i: usize) -> Vec<String> {
        match &self.certs {
            Some(dir) => tls_args(dir, &Self::name(i), dir),
            None => vec!["--plain-tcp".into()],
        }
    }

    /// Starts host `i`'s agent and waits until it listens.
    fn start_agent(&mut self, i: usize) -> usize {
        let mut args = vec!["--token-file".to_string(), self.token.clone()];
        args.extend(self.link_args(i));
        self.start_agent_with(i, &strs(&args))
    }

    /// Starts host `i`'s agent with `extra` arguments and waits until it listens.
    fn start_agent_with(&mut self, i: usize, extra: &[&str]) -> usize {
        self.start_agent_under(i, &[], extra)
    }

    /// Starts host `i`'s agent with `extra` arguments under the command `under` (such as
    /// `prlimit …`), and waits until it listens.
    fn start_agent_under(&mut self, i: usize, under: &[&str], extra: &[&str]) -> usize {
        let bins = bin_dir();
        let (endpoint, name) = (self.endpoint(i), Self::name(i));
        let formation = bins.join("formation").display().to_string();
        let (program, mut args) = match under.split_first() {
            Some((p, rest)) => (PathBuf::from(p), [rest, &[formation.as_str()]].concat()),
            None => (bins.join("formation"), Vec::new()),
        };
        args.extend(["agent", "--listen", &endpoint, "--name", &name]);
        args.extend(extra);
        let mut c = self.net.command(
            i,
            &program,
            &args,
            &[("FORMATION_BIN_DIR", &bins.display().to_string())],
        );
        c.stdout(Stdio::piped()).stderr(Stdio::piped());
        let ix = self.net.spawn(c);
        let child = self.net.child(ix);
        let mut line = String::new();
        BufReader::new(child.stdout.take().unwrap())
            .read_line(&mut line)
            .unwrap();
        assert!(
            line.contains("listening"),
            "agent {i} did not start: {line:?}"
        );
        ix
    }

    /// `formation run <args> --host … --token-file <token> --out <out>` on host 0 with its
    /// certificate (unless `args` has TLS flags of its own), from the repository, its output
    /// not yet redirected.
    fn run_command(&self, args: &[&str], token: &str, out: &Path) -> std::process::Command {
        let bins = bin_dir();
        let mut all: Vec<String> = vec!["run".into()];
        all.extend(args.iter().map(|a| a.to_string()));
        if !args
            .iter()
            .any(|a| a.starts_with("--tls") || *a == "--plain-tcp")
        {
            all.extend(self.link_args(0));
        }
        for i in 1..self.net.ns.len() {
            if !args.contains(&"--host") {
                all.extend([
                    "--host".into(),
                    format!("{}={}", Self::name(i), self.endpoint(i)),
                ]);
            }
        }
        all.extend([
            "--token-file".into(),
            token.to_string(),
            "--out".into(),
            out.display().to_string(),
        ]);
        let mut c = self.net.command(
            0,
            &bins.join("formation"),
            &strs(&all),
            &[("FORMATION_BIN_DIR", &bins.display().to_string())],
        );
        c.current_dir(formation_tests::repo());
        c
    }

    /// `formation run <args> --quiet` as [`Hosts::run_command`] into `<dir>/<name>`, to its
    /// end; its output and folder.
    fn run(&mut self, name: &str, args: &[&str], token: &str) -> (Output, PathBuf) {
        let out = self.dir.join(name);
        let mut all = args.to_vec();
        all.push("--quiet");
        let o = self.run_command(&all, token, &out).output().unwrap();
        (o, out)
    }

    /// Starts [`Hosts::run_command`] with its stderr piped; its index in the net.
    fn start_run(&mut self, args: &[&str], out: &Path) -> usize {
        let mut c = self.run_command(args, &self.token.clone(), out);
        c.stdout(Stdio::null()).stderr(Stdio::piped());
        self.net.spawn(c)
    }

    /// Whether host `i` has nothing running but its agent.
    fn only_agent_left(&mut self, i: usize) -> bool {
        let agent = self.net.child(self.agents[i - 1]).id() as i32;
        let end = std::time::Instant::now() + formation_tests::HANG;
        loop {
            let others: Vec<i32> = self
                .net
                .pids(i)
                .into_iter()
                .filter(|p| *p != agent)
                .collect();
            if others.is_empty() {
                return true;
            }
            if std::time::Instant::now() > end {
                eprintln!("left on host {i}: {others:?}");
                return false;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

/// A copy of shipped scenario `name` that lasts `seconds` (the full 126 s crossing hosts is
/// minutes of a busy CI machine; what is checked happens within the first seconds), written
/// into `dir`: its path.
fn short(dir: &Path, name: &str, seconds: u32) -> String {
    let text =
        std::fs::read_to_string(formation_tests::repo().join(format!("configs/{name}.toml")))
            .unwrap();
    assert!(text.contains("duration = 126.0"), "{name}.toml");
    let path = dir.join(format!("{name}-{seconds}s.toml"));
    std::fs::write(
        &path,
        text.replacen("duration = 126.0", &format!("duration = {seconds}.0"), 1),
    )
    .unwrap();
    path.display().to_string()
}

/// The text of scenario file `path` with `description` as its description.
fn described(path: &Path, description: &str) -> String {
    let line = format!("description = \"{description}\"");
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(|l| match l.starts_with("description = ") {
            true => line.clone(),
            false => l.to_string(),
        })
        .collect::<Vec<_>>()
        .join("\n")
}

fn ok(o: &Output, what: &str) {
    formation_tests::assert_success(o, what);
}

/// The in-process run of `args`, the reference.
fn inproc(sb: &Sandbox, name: &str, args: &[&str]) -> PathBuf {
    let mut a = args.to_vec();
    a.extend(["--mode", "inproc"]);
    sb.run(name, &a)
}

fn places(pairs: &[(&str, usize)]) -> Vec<String> {
    pairs
        .iter()
        .flat_map(|(p, h)| ["--place".to_string(), format!("{p}={}", Hosts::name(*h))])
        .collect()
}

fn with(args: &[&str], extra: &[String]) -> Vec<String> {
    args.iter()
        .map(|a| a.to_string())
        .chain(extra.iter().cloned())
        .collect()
}

fn strs(v: &[String]) -> Vec<&str> {
    v.iter().map(String::as_str).collect()
}

#[test]
fn circle_and_obstacles_over_two_hosts_are_byte_identical() {
    let sb = Sandbox::new("mh2");
    let mut h = Hosts::new("two", 2);
    // circle placed by --place, obstacles by the scenario's [placement] table
    let away = places(&[("RV1", 1), ("RF1", 1), ("RV2", 1), ("RF2", 1)]);
    let circle = short(&h.dir, "circle", 40);
    // in 60 s the followers avoid obstacles for 2061 ticks (of 6000)
    let table = PathBuf::from(short(&h.dir, "obstacles", 60));
    // a description of 40 kB: the scenario reaches the agent in pieces (more than one request
    // of a low-latency link carries)
    let text = described(&table, &"a long description ".repeat(2000))
        + "\n[placement]\nRV1 = \"b\"\nRF1 = \"b\"\nRV2 = \"b\"\nRF2 = \"b\"\n";
    std::fs::write(&table, text).unwrap();
    let table = table.display().to_string();
    for (scenario, file, args) in [
        ("circle", circle.as_str(), with(&[&circle], &away)),
        ("obstacles", table.as_str(), with(&[&table], &[])),
    ] {
        let tok = h.token.clone();
        let (o, out) = h.run(scenario, &strs(&args), &tok);
        ok(&o, &format!("{scenario} over two hosts"));
        assert_same_run(&out, &inproc(&sb, scenario, &[file]));
        assert!(h.only_agent_left(1), "the run left processes on host b");
    }
    assert!(
        h.net.empties(0, formation_tests::HANG),
        "the orchestrator's host is not empty"
    );
}

#[test]
fn circle_over_three_hosts_one_follower_each_in_clear_is_byte_identical() {
    let sb = Sandbox::new("mh3");
    let mut h = Hosts::with_links("three", 3, false);
    let circle = short(&h.dir, "circle", 40);
    let args = with(
        &[&circle],
        &places(&[("RV1", 1), ("RF1", 1), ("RV2", 2), ("RF2", 2)]),
    );
    let tok = h.token.clone();
    let (o, out) = h.run("circle", &strs(&args), &tok);
    ok(&o, "circle over three hosts");
    assert_same_run(&out, &inproc(&sb, "circle", &[&circle]));
    assert!(h.only_agent_left(1) && h.only_agent_left(2));
}

#[test]
fn a_follower_killed_on_another_host_is_restarted_there_byte_identical() {
    let sb = Sandbox::new("mhk");
    let mut h = Hosts::new("kill", 2);
    let circle = short(&h.dir, "circle", 20);
    let args = with(
        &[&circle, "--fault", "kill:RF2@5s", "--fault", "kill:RV2@7s"],
        &places(&[("RV2", 1), ("RF2", 1)]),
    );
    let tok = h.token.clone();
    let (o, out) = h.run("kill", &strs(&args), &tok);
    ok(&o, "circle with kills on host b");
    assert_same_run(&out, &inproc(&sb, "circle", &[&circle]));
    let faults = summary(&out)["runtime"]["faults"].clone();
    let faults = faults.as_array().unwrap();
    assert_eq!(faults.len(), 2, "{faults:?}");
    for f in faults {
        assert_eq!(f["outcome"], "recovered", "{f}");
        assert_eq!(f["injected"], true, "{f}");
    }
    assert!(h.only_agent_left(1));
}

#[test]
fn a_link_down_for_two_seconds_holds_the_tick_and_the_run_completes_identical() {
    let sb = Sandbox::new("mhl");
    let mut h = Hosts::new("link", 2);
    let circle = short(&h.dir, "circle", 60);
    let args = with(
        &[&circle, "--realtime", "4"],
        &places(&[("RV2", 1), ("RF2", 1)]),
    );
    let out = h.dir.join("link");
    let ix = h.start_run(&strs(&args), &out);
    // 6000 ticks at 4x real time take 15 s: the link goes down 8 s in, for 2 s
    std::thread::sleep(Duration::from_secs(8));
    h.net.link(1, false);
    std::thread::sleep(Duration::from_secs(2));
    h.net.link(1, true);
    let child = h.net.child(ix);
    let mut err = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
    let status = child.wait().unwrap();
    assert!(
        status.success(),
        "the run failed after the link came back:\n{err}"
    );
    assert!(
        err.lines().any(|l| l.starts_with("clock: tick")
            && l.contains("held")
            && (l.contains("RF2") || l.contains("RV2"))),
        "the clock did not name what held the tick:\n{err}"
    );
    assert_same_run(&out, &inproc(&sb, "circle", &[&circle]));
    assert!(h.only_agent_left(1));
}

#[test]
fn an_agent_killed_ends_the_run_naming_its_host_or_the_run_goes_on_without_its_robots() {
    let mut h = Hosts::new("agent", 2);
    let circle = short(&h.dir, "circle", 60);
    let away = places(&[("RV2", 1), ("RF2", 1)]);
    for (name, policies, ends) in [
        ("wait", vec![], true),
        (
            "brake",
            vec!["--policy", "RF2=brake", "--policy", "RV2=hold"],
            false,
        ),
    ] {
        let out = h.dir.join(name);
        // not quiet: what the run says while it goes on without host b is checked; 15 s of
        // wall time, host b's agent killed 5 s in
        let mut all = vec![circle.as_str(), "--realtime", "4"];
        all.extend(policies.iter().copied());
        all.extend(strs(&away));
        let ix = h.start_run(&all, &out);
        std::thread::sleep(Duration::from_secs(5));
        let agent = h.agents[0];
        h.net.child(agent).kill().unwrap();
        h.net.child(agent).wait().unwrap();
        // its participants die with it
        assert!(
            h.net.empties(1, formation_tests::HANG),
            "processes left on host b"
        );
        let child = h.net.child(ix);
        let mut err = String::new();
        std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
        let status = child.wait().unwrap();
        if ends {
            assert!(
                !status.success(),
                "the run went on without host b under `wait`"
            );
            assert!(
                err.contains("lost host b") && err.contains("agent"),
                "the error does not name the host:\n{err}"
            );
        } else {
            assert!(
                status.success(),
                "the run did not go on without host b:\n{err}"
            );
            // the stand-ins publish at home at once: nothing waits for a subscriber on b
            assert!(
                !err.contains("nobody on another host subscribed"),
                "a stand-in waited for host b:\n{err}"
            );
            let s = summary(&out);
            let faults = s["runtime"]["faults"].as_array().unwrap().clone();
            assert!(
                faults
                    .iter()
                    .all(|f| f["outcome"] == "went_on_without_it" && f["lost_with_host"] == "b"),
                "{faults:?}"
            );
        }
        assert!(
            h.net.empties(0, formation_tests::HANG),
            "processes left on host a"
        );
        let a = h.start_agent(1);
        h.agents[0] = a;
    }
}

#[test]
fn a_wrong_token_is_refused_on_both_sides() {
    let mut h = Hosts::new("token", 2);
    let bad = token(&h.dir, "bad", "not-the-agents-token-at-all");
    let circle = short(&h.dir, "circle", 5);
    let args = with(&[&circle], &places(&[("RF2", 1)]));
    let (o, out) = h.run("refused", &strs(&args), &bad);
    assert!(!o.status.success(), "a run with a wrong token went ahead");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("host b") && err.contains("refused") && err.contains("token"),
        "the orchestrator's error does not say why:\n{err}"
    );
    assert!(!out.exists());
    // the agent says so too, and starts nothing
    let agent = h.agents[0];
    h.net.child(agent).kill().unwrap();
    let mut log = String::new();
    std::io::Read::read_to_string(&mut h.net.child(agent).stderr.take().unwrap(), &mut log)
        .unwrap();
    assert!(
        log.contains("refused a connection") && log.contains("token"),
        "the agent's log does not say it refused:\n{log}"
    );
    let _ = h.net.child(agent).wait();
    // an agent without a token, against a run that gives one: it is told the agent has none
    let links = h.link_args(1);
    let a = h.start_agent_with(1, &strs(&links));
    h.agents[0] = a;
    let tok = h.token.clone();
    let (o, _) = h.run("none", &strs(&args), &tok);
    assert!(
        !o.status.success(),
        "a run with a token used an agent without one"
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("host b") && err.contains("its agent has no token"),
        "the orchestrator's error does not say the agent has no token:\n{err}"
    );
}

/// Runs `args` against host b's agent (started with `agent_args`) and ends the agent: the run's
/// stderr and the agent's, after checking that the run was refused and wrote nothing.
fn refused(h: &mut Hosts, name: &str, args: &[String], agent_args: &[String]) -> (String, String) {
    let a = h.start_agent_with(1, &strs(agent_args));
    h.agents[0] = a;
    let tok = h.token.clone();
    let (o, out) = h.run(name, &strs(args), &tok);
    assert!(!o.status.success(), "{name}: the run went ahead");
    assert!(!out.exists(), "{name}: the refused run wrote its folder");
    let agent = h.agents[0];
    h.net.child(agent).kill().unwrap();
    let mut log = String::new();
    std::io::Read::read_to_string(&mut h.net.child(agent).stderr.take().unwrap(), &mut log)
        .unwrap();
    let _ = h.net.child(agent).wait();
    (String::from_utf8_lossy(&o.stderr).into_owned(), log)
}

#[test]
fn certificates_of_another_authority_are_refused_and_so_is_a_link_in_clear() {
    let mut h = Hosts::new("tls", 2);
    let (mine, other) = (h.certs.clone().unwrap(), certs(&h.dir.join("other"), 2));
    let circle = short(&h.dir, "circle", 5);
    let base = with(&[&circle], &places(&[("RF2", 1)]));
    let token = vec!["--token-file".to_string(), h.token.clone()];
    // host b's agent with the certificate and authority of `certs`: it is not running yet
    let agent = |certs: &Path| [token.clone(), tls_args(certs, "b", certs)].concat();
    let agent0 = h.agents[0];
    h.net.child(agent0).kill().unwrap();
    let _ = h.net.child(agent0).wait();
    let plain = [
        base.clone(),
        vec![
            "--plain-tcp".into(),
            "--host".into(),
            format!("b=tcp/{}:7447", Net::addr(1)),
        ],
    ]
    .concat();
    // (case, the run's arguments, the agent's, what the orchestrator says, what the agent says)
    let cases = [
        (
            "the orchestrator and the agent have authorities of their own",
            [base.clone(), tls_args(&other, "a", &other)].concat(),
            agent(&mine),
            "this orchestrator refused its agent's certificate",
            "refused this agent's certificate",
        ),
        (
            "a link in clear to an agent on tls/",
            plain.clone(),
            agent(&mine),
            "closed the link in clear",
            "does not speak TLS",
        ),
    ];
    for (i, (case, args, agent_args, ours, theirs)) in cases.iter().enumerate() {
        let (err, log) = refused(&mut h, &format!("case{i}"), args, agent_args);
        assert!(
            err.contains("host b") && err.contains(ours),
            "{case}: the orchestrator does not say `{ours}`:\n{err}"
        );
        assert!(
            log.contains(theirs),
            "{case}: the agent does not say `{theirs}`:\n{log}"
        );
    }
    // a certificate its own --tls-ca did not sign is refused before anything crosses
    let args = [base.clone(), tls_args(&other, "a", &mine)].concat();
    let tok = h.token.clone();
    let (o, _) = h.run("unsigned", &strs(&args), &tok);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("is not signed by the authority of --tls-ca"),
        "a certificate of another authority was used:\n{err}"
    );
    // and a tcp/ link is not made unless asked for
    let mut unasked = plain.clone();
    unasked.retain(|a| a != "--plain-tcp");
    let tok = h.token.clone();
    let (o, _) = h.run("unasked", &strs(&unasked), &tok);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("--plain-tcp") && err.contains("in clear"),
        "a tcp/ link was made without --plain-tcp:\n{err}"
    );
}

#[test]
fn an_agent_starting_removes_what_a_killed_run_left_on_its_host() {
    let mut h = Hosts::new("leftover", 2);
    let agent = h.agents[0];
    h.net.child(agent).kill().unwrap();
    let _ = h.net.child(agent).wait();
    // in the agent's own mount namespace (its /dev/shm, its runtime folder): a run started,
    // killed with SIGKILL once it ticks, and what it left counted, before the agent starts
    let (circle, left) = (short(&h.dir, "circle", 60), h.dir.join("left"));
    let script = format!(
        "\"$1\" run {circle} --realtime 1 --quiet --out \"$TMPDIR/dead\" >/dev/null 2>&1 & p=$!; \
         n=0; until ls \"$FORMATION_RUNTIME_DIR\"/*/started >/dev/null 2>&1; do \
         n=$((n+1)); [ $n -gt 1200 ] && exit 3; sleep 0.05; done; \
         kill -9 $p; wait $p; sleep 1; \
         echo $(ls /dev/shm | wc -l) $(ls \"$FORMATION_RUNTIME_DIR\" | wc -l) > {left}; \
         exec \"$@\"",
        left = left.display()
    );
    let mut args = vec!["--token-file".to_string(), h.token.clone()];
    args.extend(h.link_args(1));
    let a = h.start_agent_under(1, &["sh", "-c", &script, "sh"], &strs(&args));
    h.agents[0] = a;
    let counts = std::fs::read_to_string(&left).unwrap();
    let counts: Vec<usize> = counts
        .split_whitespace()
        .map(|n| n.parse().unwrap())
        .collect();
    assert!(
        counts[0] > 0 && counts[1] > 0,
        "the killed run left nothing to remove (shm files, runtime entries): {counts:?}"
    );
    // seen through the agent's root: its /dev/shm empties, and its runtime folder keeps no run
    let root = PathBuf::from(format!("/proc/{}/root", h.net.child(a).id()));
    let rt = root.join(h.net.runtime(1).strip_prefix("/").unwrap());
    let shm = || std::fs::read_dir(root.join("dev/shm")).map_or(usize::MAX, |e| e.count());
    let runs = || formation_runtime::run_dir::list_runs(&rt).len();
    let end = std::time::Instant::now() + Duration::from_secs(30);
    while shm() + runs() > 0 {
        let names: Vec<_> = std::fs::read_dir(&rt)
            .map(|d| d.flatten().map(|e| e.file_name()).collect())
            .unwrap_or_default();
        assert!(
            std::time::Instant::now() < end,
            "of {counts:?}, the agent left {} shared-memory files and {} runs ({names:?})",
            shm(),
            runs()
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(h.only_agent_left(1));
    // and it still serves a run
    let after = with(&[&short(&h.dir, "circle", 2)], &places(&[("RF2", 1)]));
    let tok = h.token.clone();
    let (o, out) = h.run("after", &strs(&after), &tok);
    ok(&o, "a run after the clean-up");
    assert!(out.join("summary.json").exists());
}

#[test]
fn a_host_that_cannot_hold_its_participants_is_refused_naming_it_and_its_limit() {
    let mut h = Hosts::new("limits", 2);
    let agent = h.agents[0];
    h.net.child(agent).kill().unwrap();
    let _ = h.net.child(agent).wait();
    // host b may open 160 files a process; a follower of 8 opens about 430
    let mut args = vec!["--token-file".to_string(), h.token.clone()];
    args.extend(h.link_args(1));
    let a = h.start_agent_under(1, &["prlimit", "--nofile=160:160", "--"], &strs(&args));
    h.agents[0] = a;
    let circle = short(&h.dir, "circle", 5);
    let placed = with(
        &[&circle, "--followers", "8"],
        &places(&[("RV8", 1), ("RF8", 1)]),
    );
    let tok = h.token.clone();
    let (o, out) = h.run("limits", &strs(&placed), &tok);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success(),
        "a run went ahead on a host that cannot hold it"
    );
    assert!(
        err.contains("host b refused")
            && err.contains("cannot hold the run")
            && err.contains("ulimit -n")
            && err.contains("RF8"),
        "the refusal does not name the host, the limit and the participant:\n{err}"
    );
    assert!(!out.exists());
    assert!(
        h.only_agent_left(1),
        "the refused run left processes on host b"
    );
}

#[test]
fn ctrl_c_while_a_large_scenario_goes_to_a_slow_host_stops_at_once_leaving_nothing() {
    let mut h = Hosts::new("slow", 2);
    // a scenario of 1 MB: 82 pieces, about 3 MB as JSON, a minute to send at 400 kbit/s
    let circle = short(&h.dir, "circle", 10);
    let text = described(Path::new(&circle), &"a".repeat(1_000_000));
    let big = h.dir.join("big.toml");
    std::fs::write(&big, text).unwrap();
    h.net.slow(1, "400kbit");
    let args = with(&[&big.display().to_string()], &places(&[("RF2", 1)]));
    let ix = h.start_run(&strs(&args), &h.dir.join("big"));
    std::thread::sleep(Duration::from_secs(4));
    let child = h.net.child(ix);
    let pid = nix::unistd::Pid::from_raw(child.id() as i32);
    nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGINT).unwrap();
    let asked = std::time::Instant::now();
    let status = formation_tests::wait_timeout(child, Duration::from_secs(90));
    let took = asked.elapsed();
    let mut err = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
    assert_eq!(status.and_then(|s| s.code()), Some(130), "{err}");
    // the piece in flight (about 37 kB at 50 kB/s) ends first; the whole upload would take
    // about a minute more
    assert!(
        took < Duration::from_secs(20),
        "stopped {took:?} after Ctrl-C:\n{err}"
    );
    assert!(err.contains("interrupted"), "{err}");
    assert!(h.only_agent_left(1), "the run left processes on host b");
}
