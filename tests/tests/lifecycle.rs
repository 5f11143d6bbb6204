//! Process lifecycle: two runs at once, Ctrl-C, SIGKILL of the orchestrator, `ps`, `clean`.

use formation_tests::{
    assert_same_run, assert_success, participant_pids, pid_alive, wait_timeout, Sandbox, HANG,
};
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;
use std::process::Stdio;
use std::time::{Duration, Instant};

#[test]
fn two_runs_at_once_do_not_cross() {
    let sb = Sandbox::new("two");
    let spawn = |scenario: &str, out: &str| {
        sb.formation()
            .args(["run", scenario, "--quiet", "--out"])
            .arg(sb.out(out))
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    };
    let a = spawn("circle", "a");
    let b = spawn("obstacles", "b");
    assert_success(&a.wait_with_output().unwrap(), "run a");
    assert_success(&b.wait_with_output().unwrap(), "run b");
    let ia = sb.run("ia", &["circle", "--mode", "inproc"]);
    let ib = sb.run("ib", &["obstacles", "--mode", "inproc"]);
    assert_same_run(&sb.out("a"), &ia);
    assert_same_run(&sb.out("b"), &ib);
    for out in ["a", "b"] {
        let s = formation_tests::summary(&sb.out(out));
        assert_eq!(
            s["runtime"]["rejected_messages"], 0,
            "run {out} saw foreign traffic"
        );
    }
}

/// Starts a real-time circle run (126 s) and waits until it ticks.
fn start_long_run(sb: &Sandbox) -> (std::process::Child, formation_runtime::RunDir, Vec<u32>) {
    let (child, run) = sb.start_circle("1", "long", 20);
    let pids = participant_pids(&run);
    assert_eq!(
        pids.len(),
        1 + 7,
        "orchestrator and 7 participants: {pids:?}"
    );
    assert!(pids.iter().all(|p| pid_alive(*p)));
    (child, run, pids)
}

#[test]
fn ctrl_c_stops_everything_and_removes_the_run() {
    stops_everything_and_removes_the_run(Signal::SIGINT, "int");
}

/// A closed terminal (SIGHUP) and a plain `kill` (SIGTERM) stop a run as Ctrl-C does.
#[test]
fn sighup_and_sigterm_stop_everything_and_remove_the_run() {
    stops_everything_and_removes_the_run(Signal::SIGHUP, "hup");
    stops_everything_and_removes_the_run(Signal::SIGTERM, "term");
}

fn stops_everything_and_removes_the_run(signal: Signal, name: &str) {
    let sb = Sandbox::new(name);
    let (mut child, run, pids) = start_long_run(&sb);

    // formation ps sees it, with each participant's role, robot, pid and tick
    let ps = sb.formation().args(["ps", "--json"]).output().unwrap();
    assert_success(&ps, "formation ps --json");
    let rows: serde_json::Value = serde_json::from_slice(&ps.stdout).unwrap();
    let row = &rows[0];
    assert_eq!(row["run"], run.run.as_str());
    assert_eq!(row["alive"], true);
    let parts = row["participants"].as_array().unwrap();
    assert_eq!(parts.len(), 7);
    let rf2 = parts.iter().find(|p| p["name"] == "RF2").unwrap();
    assert_eq!(rf2["role"], "follower");
    assert_eq!(rf2["robot"], "RF2");
    assert_eq!(rf2["alive"], true);
    assert!(rf2["tick"].as_u64().unwrap() >= 20);
    // the table has the columns the README promises
    let table = sb.formation().arg("ps").output().unwrap();
    let table = String::from_utf8_lossy(&table.stdout);
    for column in ["compute_us", "wait_us", "late"] {
        assert!(table.contains(column), "no {column} in:\n{table}");
    }

    kill(Pid::from_raw(child.id() as i32), signal).unwrap();
    let status = wait_timeout(&mut child, HANG).expect("formation exits");
    assert_eq!(status.code(), Some(130), "after {signal}");
    for pid in &pids {
        assert!(!pid_alive(*pid), "pid {pid} survived Ctrl-C");
    }
    assert!(!run.path.exists(), "run folder left behind");
    assert!(
        run.shm_files().is_empty(),
        "shared memory left: {:?}",
        run.shm_files()
    );
}

#[test]
fn sigkill_of_formation_takes_every_participant_and_clean_removes_the_rest() {
    let sb = Sandbox::new("kill");
    let (mut child, run, pids) = start_long_run(&sb);
    kill(Pid::from_raw(child.id() as i32), Signal::SIGKILL).unwrap();
    let _ = child.wait();
    let start = Instant::now();
    // the parent-death signal ends them at once; without it they would wait for their peers
    // until they give up (30 s): well before that is at once, however busy the machine
    let within = Duration::from_secs(20);
    while pids[1..].iter().any(|p| pid_alive(*p)) && start.elapsed() < within {
        std::thread::sleep(Duration::from_millis(10));
    }
    for pid in &pids[1..] {
        assert!(
            !pid_alive(*pid),
            "participant {pid} outlived formation by {within:?}"
        );
    }
    // the dead run's files are still there until `formation clean`
    assert!(run.path.exists());
    let ps = sb.formation().args(["ps", "--json"]).output().unwrap();
    assert_eq!(
        serde_json::from_slice::<serde_json::Value>(&ps.stdout).unwrap(),
        serde_json::json!([])
    );
    let clean = sb.formation().arg("clean").output().unwrap();
    assert_success(&clean, "formation clean");
    assert!(String::from_utf8_lossy(&clean.stdout).contains(&run.run));
    assert!(!run.path.exists(), "clean left the run folder");
    assert!(
        run.shm_files().is_empty(),
        "clean left shared memory: {:?}",
        run.shm_files()
    );
}

#[test]
fn ps_watch_refreshes_until_ctrl_c() {
    let sb = Sandbox::new("watch");
    let mut child = sb
        .formation()
        .args(["ps", "--watch"])
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    // read as it refreshes, until it has twice (however long a busy machine makes that)
    let mut stdout = child.stdout.take().unwrap();
    let reader = std::thread::spawn(move || {
        use std::io::Read;
        let mut out = Vec::new();
        let mut buf = [0u8; 4096];
        while String::from_utf8_lossy(&out)
            .matches("no live runs")
            .count()
            < 2
        {
            match stdout.read(&mut buf) {
                Ok(0) | Err(_) => break,
                Ok(n) => out.extend_from_slice(&buf[..n]),
            }
        }
        String::from_utf8_lossy(&out).into_owned()
    });
    let start = Instant::now();
    while !reader.is_finished() && start.elapsed() < HANG {
        std::thread::sleep(Duration::from_millis(20));
    }
    kill(Pid::from_raw(child.id() as i32), Signal::SIGINT).unwrap();
    let status = wait_timeout(&mut child, HANG).expect("ps --watch stops");
    assert!(status.success(), "{status}");
    let out = reader.join().unwrap();
    assert!(
        out.matches("no live runs").count() >= 2,
        "refreshed at least twice: {out:?}"
    );
}
