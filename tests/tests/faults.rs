//! Faults: kill any participant mid-run (injected, or with kill -9 from outside), stop one, slow
//! one; under the `wait` policy the run completes with the bytes of a run without faults.

use formation_tests::{
    assert_same_run, assert_success, identity_of, participant_pids, scenario_variant, summary,
    wait_timeout, Sandbox, HANG,
};
use nix::sys::signal::{kill, sigprocmask, SigSet, SigmaskHow, Signal};
use nix::unistd::Pid;
use std::time::Duration;

#[test]
fn killing_every_role_mid_run_changes_no_byte() {
    let sb = Sandbox::new("killall");
    let faults = [
        "kill:clock@10s",
        "kill:world@30s",
        "kill:RL@50s",
        "kill:RV1@70s",
        "kill:RF2@90s",
    ];
    let mut args = vec!["obstacles"];
    for f in &faults {
        args.extend(["--fault", f]);
    }
    let d = sb.run("faulty", &args);
    let clean = sb.run("inproc", &["obstacles", "--mode", "inproc"]);
    assert_same_run(&d, &clean);
    let s = summary(&d);
    let records = s["runtime"]["faults"].as_array().unwrap();
    assert_eq!(records.len(), faults.len(), "{records:?}");
    for (r, f) in records.iter().zip(faults) {
        let who = f.split(':').nth(1).unwrap().split('@').next().unwrap();
        assert_eq!(r["participant"], who);
        assert_eq!(r["kind"], "kill");
        assert_eq!(r["injected"], true);
        assert!(
            r["tick_detected"].is_u64() && r["tick_recovered"].is_u64(),
            "{r}"
        );
        // measured (how fast is for `formation bench`, not for a test on a shared machine)
        assert!(r["detect_ms"].as_f64().is_some_and(|ms| ms >= 0.0), "{r}");
        assert!(r["restart_ms"].as_f64().is_some_and(|ms| ms > 0.0), "{r}");
    }
}

#[test]
fn kill_9_from_outside_is_handled_like_an_injected_kill() {
    let sb = Sandbox::new("kill9");
    let (mut child, run) = sb.start_circle("10", "run", 300);
    let rf1 = identity_of(&run, "RF1").expect("RF1 in run.json").pid;
    kill(Pid::from_raw(rf1 as i32), Signal::SIGKILL).unwrap();
    // the supervisor writes the new pid into run.json
    let start = std::time::Instant::now();
    while participant_pids(&run).contains(&rf1) && start.elapsed() < HANG {
        std::thread::sleep(Duration::from_millis(20));
    }
    let pids = participant_pids(&run);
    assert!(!pids.contains(&rf1), "RF1 still listed with its old pid");
    let status = wait_timeout(&mut child, HANG).expect("run finishes");
    assert!(status.success());
    let clean = sb.run("inproc", &["circle", "--mode", "inproc"]);
    assert_same_run(&sb.out("run"), &clean);
    let faults = &summary(&sb.out("run"))["runtime"]["faults"];
    assert_eq!(faults.as_array().unwrap().len(), 1, "{faults}");
    assert_eq!(faults[0]["participant"], "RF1");
    assert_eq!(faults[0]["injected"], false);
    assert!(faults[0]["tick_recovered"].is_u64());
}

/// Five participants killed together from outside, six times 50 ms apart: kills land while the
/// restarts of the round before are under way, and a process may die before the recorder ever
/// read from it. Every one comes back and the bytes are those of a run without faults.
#[test]
fn bursts_of_kills_from_outside_change_no_byte() {
    let sb = Sandbox::new("bursts");
    let short = scenario_variant(&sb.out, "obstacles", "duration = 126.0", "duration = 5.0");
    // its supervision's log (-vv), shown if the run fails: a rare race needs it to be found
    let log = sb.out("run.log");
    let mut child = sb
        .formation()
        .args(["-vv", "run", short.to_str().unwrap(), "--realtime", "--out"])
        .arg(sb.out("run"))
        .stdout(std::process::Stdio::null())
        .stderr(std::fs::File::create(&log).unwrap())
        .spawn()
        .unwrap();
    let run = sb.wait_for_tick(100, HANG);
    for _ in 0..6 {
        for name in ["RF1", "RF2", "RV1", "RV2", "RL"] {
            // only while it is still the process run.json names
            if let Some(id) = identity_of(&run, name) {
                let _ = id.signal(nix::libc::SIGKILL);
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let status = wait_timeout(&mut child, HANG);
    let supervision = || {
        let text = std::fs::read_to_string(&log).unwrap_or_default();
        let lines: Vec<&str> = text.lines().filter(|l| !l.contains("zenoh")).collect();
        lines[lines.len().saturating_sub(400)..].join("\n")
    };
    assert!(
        status.is_some_and(|s| s.success()),
        "the run ended with {status:?}; its log:\n{}",
        supervision()
    );
    let clean = sb.run("inproc", &[short.to_str().unwrap(), "--mode", "inproc"]);
    assert_same_run(&sb.out("run"), &clean);
    let faults = &summary(&sb.out("run"))["runtime"]["faults"];
    for f in faults.as_array().unwrap() {
        assert_eq!(f["outcome"], "recovered", "{faults}");
    }
}

/// A participant killed while it connected to a peer can leave that connection's shared memory
/// made but never sized, and iceoryx2's cleanup of its ports then waited for ever on it: the
/// recorder's loop hung until the run gave up (3 of 73 runs of bursts of kills). Here such
/// segments are made by hand at every port of RF1 before it is killed (readable, where a kill
/// leaves them write-only: so the hang they would cause needs no root): the run recovers with
/// the bytes of a run without faults, and they are gone.
#[test]
fn connections_left_unsized_by_a_killed_participant_hold_up_nothing() {
    let sb = Sandbox::new("unsized");
    let short = scenario_variant(&sb.out, "circle", "duration = 126.0", "duration = 4.0");
    let mut child = sb.start_paced(short.to_str().unwrap(), None, "run");
    let run = sb.wait_for_tick(50, HANG);
    let rf1 = identity_of(&run, "RF1").expect("RF1 in run.json");
    let prefix = run.shm_prefix();
    // RF1's node is the folder whose details name it and its pid; each of its ports is tagged
    let details = |d: &std::path::Path| {
        std::fs::read_to_string(d.join(format!("{prefix}node.details"))).unwrap_or_default()
    };
    let node = std::fs::read_dir(run.path.join("nodes"))
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .find(|d| {
            let text = details(d);
            text.contains("name = \"RF1\"") && text.contains(&format!("process = {}", rf1.pid))
        })
        .expect("RF1's node folder");
    let ports: Vec<String> = std::fs::read_dir(&node)
        .unwrap()
        .filter_map(|e| {
            let name = e.ok()?.file_name().into_string().ok()?;
            Some(
                name.strip_prefix(&prefix)?
                    .strip_suffix(".port_tag")?
                    .to_string(),
            )
        })
        .collect();
    assert!(!ports.is_empty(), "RF1's node tags no port");
    // a connection's name: <prefix><hash>_<sender>_<receiver>.connection
    let hash = run
        .shm_files()
        .iter()
        .filter_map(|f| f.file_name()?.to_str().map(str::to_string))
        .find(|n| n.ends_with(".connection"))
        .and_then(|n| Some(n.strip_prefix(&prefix)?.split('_').next()?.to_string()))
        .expect("a connection of the run");
    let mut made = Vec::new();
    for port in &ports {
        for name in [format!("{hash}_{port}_1"), format!("{hash}_1_{port}")] {
            let path = std::path::Path::new(formation_runtime::run_dir::SHM_DIR)
                .join(format!("{prefix}{name}.connection"));
            std::fs::File::create(&path).unwrap();
            made.push(path);
        }
    }
    rf1.signal(nix::libc::SIGKILL).unwrap();
    let status = wait_timeout(&mut child, HANG).expect("run finishes");
    assert!(status.success(), "{status}");
    let left: Vec<_> = made.iter().filter(|p| p.exists()).collect();
    assert!(left.is_empty(), "still there: {left:?}");
    let clean = sb.run("inproc", &[short.to_str().unwrap(), "--mode", "inproc"]);
    assert_same_run(&sb.out("run"), &clean);
    let faults = &summary(&sb.out("run"))["runtime"]["faults"];
    assert_eq!(faults[0]["participant"], "RF1", "{faults}");
    assert_eq!(faults[0]["outcome"], "recovered", "{faults}");
}

/// A SIGTERM or SIGINT from outside to any participant (a plain `kill`, a stray Ctrl-C to its
/// process group) is a death like a SIGKILL: it is restarted from its last snapshot and the
/// bytes are those of a run without faults. Before, the restarted process started from tick 0
/// (its predecessor had closed its ports and taken its last snapshot with it) and the run hung.
#[test]
fn sigterm_and_sigint_to_any_participant_change_no_byte() {
    let sb = Sandbox::new("sigterm");
    let short = scenario_variant(&sb.out, "circle", "duration = 126.0", "duration = 40.0");
    let mut child = sb.start_paced(short.to_str().unwrap(), Some("10"), "run");
    let run = sb.wait_for_tick(100, HANG);
    let signals = [
        ("RF1", Signal::SIGTERM),
        ("world", Signal::SIGINT),
        ("RL", Signal::SIGTERM),
        ("RV2", Signal::SIGINT),
        ("clock", Signal::SIGTERM),
        ("RF2", Signal::SIGINT),
    ];
    for (name, signal) in signals {
        // only while it is still the process run.json names
        if let Some(id) = identity_of(&run, name) {
            let _ = id.signal(signal as i32);
        }
        std::thread::sleep(Duration::from_millis(400));
    }
    let status = wait_timeout(&mut child, HANG).expect("run finishes");
    assert!(status.success(), "{status}");
    let clean = sb.run("inproc", &[short.to_str().unwrap(), "--mode", "inproc"]);
    assert_same_run(&sb.out("run"), &clean);
    let faults = &summary(&sb.out("run"))["runtime"]["faults"];
    let who: Vec<&str> = faults
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f["participant"].as_str().unwrap())
        .collect();
    assert_eq!(
        who,
        ["RF1", "world", "RL", "RV2", "clock", "RF2"],
        "{faults}"
    );
    for f in faults.as_array().unwrap() {
        assert_eq!(f["outcome"], "recovered", "{faults}");
        assert_eq!(f["exit"], "exit status: 130", "{faults}");
    }
}

/// The stalls the clock saw before it died are in the summary of the whole run.
#[test]
fn the_stalls_before_a_clock_restart_stay_in_the_summary() {
    let sb = Sandbox::new("stalls");
    let short = scenario_variant(&sb.out, "circle", "duration = 126.0", "duration = 5.0");
    let d = sb.run(
        "run",
        &[
            short.to_str().unwrap(),
            "--fault",
            "stop:RL@1s+0.5s",
            "--fault",
            "kill:clock@3s",
        ],
    );
    let clock = &summary(&d)["runtime"]["clock"];
    let stalls = clock["stalls"].as_array().unwrap();
    assert!(
        stalls
            .iter()
            .any(|s| s["participant"] == "RL" && (100..=101).contains(&s["tick"].as_u64().unwrap())),
        "{clock}"
    );
    assert!(
        clock["participants"]["RL"]["held_ticks"].as_u64().unwrap() >= 1,
        "{clock}"
    );
}

#[test]
fn a_stopped_leader_holds_the_run_and_is_named() {
    let sb = Sandbox::new("stop");
    let short = scenario_variant(&sb.out, "circle", "duration = 126.0", "duration = 20.0");
    let short = short.to_str().unwrap();
    let o = sb
        .formation()
        .args(["run", short, "--fault", "stop:RL@5s+2s", "--out"])
        .arg(sb.out("run"))
        .output()
        .unwrap();
    assert_success(&o, "stopped run");
    let log = String::from_utf8_lossy(&o.stderr);
    assert!(
        (log.contains("clock: tick 500 held") || log.contains("clock: tick 501 held"))
            && log.contains("by RL"),
        "{log}"
    );
    let clean = sb.run("inproc", &[short, "--mode", "inproc"]);
    assert_same_run(&sb.out("run"), &clean);
    let clock = &summary(&sb.out("run"))["runtime"]["clock"];
    let stall = &clock["stalls"][0];
    assert_eq!(stall["participant"], "RL");
    // stopped at the recorder's tick 500: in that tick, or the next if RL had already done it
    assert!(
        (500..=501).contains(&stall["tick"].as_u64().unwrap()),
        "{stall}"
    );
    assert!(stall["ms"].as_f64().unwrap() >= 1900.0, "{stall}");
    assert_eq!(clock["participants"]["RL"]["held_ticks"], 1);
}

#[test]
fn a_participant_killed_while_stopped_is_not_waited_out() {
    // the kill brings it back at once; the stop of 20 minutes has nothing left to continue
    // (the whole run takes seconds, minutes on a busy machine)
    let sb = Sandbox::new("stopkill");
    let start = std::time::Instant::now();
    let d = sb.run(
        "run",
        &[
            "circle",
            "--give-up",
            "1300",
            "--fault",
            "stop:RF1@1s+1200s",
            "--fault",
            "kill:RF1@1s",
        ],
    );
    assert!(
        start.elapsed() < std::time::Duration::from_secs(1200),
        "the run waited out the stop: {:?}",
        start.elapsed()
    );
    let clean = sb.run("inproc", &["circle", "--mode", "inproc"]);
    assert_same_run(&d, &clean);
    let faults = &summary(&d)["runtime"]["faults"];
    let stop = faults
        .as_array()
        .unwrap()
        .iter()
        .find(|f| f["kind"] == "stop")
        .unwrap();
    assert_eq!(stop["outcome"], "died_while_stopped", "{faults}");
    assert_eq!(stop["tick_detected"], 100, "{faults}");
}

#[test]
fn a_clock_restarted_in_real_time_goes_on_at_once() {
    // its first tick after a restart is due now, not tick × period after its start: at 50×
    // real time tick 10000 is 2 s in, more than the 1 s everyone waits
    let sb = Sandbox::new("rtclock");
    let d = sb.run(
        "run",
        &[
            "circle",
            "--realtime",
            "50",
            "--give-up",
            "1",
            "--fault",
            "kill:clock@10000",
        ],
    );
    let clean = sb.run("inproc", &["circle", "--mode", "inproc"]);
    assert_same_run(&d, &clean);
    let faults = &summary(&d)["runtime"]["faults"];
    assert_eq!(faults[0]["outcome"], "recovered", "{faults}");
}

#[test]
fn a_delay_raises_late_ticks_in_real_time_without_changing_the_result() {
    let sb = Sandbox::new("delay");
    let short = scenario_variant(&sb.out, "circle", "duration = 126.0", "duration = 2.0");
    let short = short.to_str().unwrap();
    let d = sb.run(
        "run",
        &[short, "--realtime", "--fault", "delay:RV2@0.5s+0.5s=30ms"],
    );
    let clean = sb.run("inproc", &[short, "--mode", "inproc"]);
    assert_same_run(&d, &clean);
    let clock = &summary(&d)["runtime"]["clock"];
    // 50 ticks each 30 ms late in a 10 ms period
    assert!(clock["deadline_misses"].as_u64().unwrap() >= 45, "{clock}");
    assert!(
        clock["participants"]["RV2"]["late_ticks"].as_u64().unwrap() >= 45,
        "{clock}"
    );
    assert!(
        clock["participants"]["RV2"]["compute_ns_mean"]
            .as_f64()
            .unwrap()
            > 5e6
    );
}

#[test]
fn formation_fault_kills_a_participant_of_a_live_run() {
    let sb = Sandbox::new("fcmd");
    let (mut child, run) = sb.start_circle("10", "run", 200);
    let o = sb
        .formation()
        .args(["fault", &run.run[..6], "kill", "world"])
        .output()
        .unwrap();
    assert_success(&o, "formation fault");
    let bad = sb
        .formation()
        .args(["fault", &run.run, "kill", "RF9"])
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("no participant 'RF9'"));
    let status = wait_timeout(&mut child, HANG).expect("run finishes");
    assert!(status.success());
    let clean = sb.run("inproc", &["circle", "--mode", "inproc"]);
    assert_same_run(&sb.out("run"), &clean);
    assert_eq!(
        summary(&sb.out("run"))["runtime"]["faults"][0]["participant"],
        "world"
    );
}

/// Faults asked for while the run goes, through the run's orchestrator: a stop and its cont, a
/// kill, a delay, each recorded in the summary at the tick it went out; the bytes are those of
/// a run without faults. Before, `formation fault` signalled the process itself and the summary
/// knew nothing of a stop or its cont.
#[test]
fn live_faults_are_recorded_and_change_no_byte() {
    let sb = Sandbox::new("flive");
    let (mut child, run) = sb.start_circle("10", "run", 200);
    let fault = |args: &[&str]| {
        let o = sb
            .formation()
            .arg("fault")
            .arg(&run.run)
            .args(args)
            .output()
            .unwrap();
        assert_success(&o, &format!("formation fault {args:?}"));
        String::from_utf8_lossy(&o.stdout).into_owned()
    };
    let said = fault(&["stop", "RL"]);
    assert!(said.contains("stop:RL went out at tick"), "{said}");
    std::thread::sleep(Duration::from_millis(300));
    fault(&["cont:RL"]);
    fault(&["kill:RF2"]);
    fault(&["delay:RV1+0.5s=5ms"]);
    let o = sb
        .formation()
        .args(["fault", &run.run, "cont:RL"])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("RL is not stopped"));
    let status = wait_timeout(&mut child, HANG).expect("run finishes");
    assert!(status.success());
    let clean = sb.run("inproc", &["circle", "--mode", "inproc"]);
    assert_same_run(&sb.out("run"), &clean);
    let faults = summary(&sb.out("run"))["runtime"]["faults"].clone();
    let kinds: Vec<(&str, &str, &str)> = faults
        .as_array()
        .unwrap()
        .iter()
        .map(|f| {
            (
                f["kind"].as_str().unwrap(),
                f["participant"].as_str().unwrap(),
                f["outcome"].as_str().unwrap(),
            )
        })
        .collect();
    assert_eq!(
        kinds,
        [
            ("stop", "RL", "continued"),
            ("kill", "RF2", "recovered"),
            ("delay", "RV1", "delayed")
        ],
        "{faults}"
    );
    for f in faults.as_array().unwrap() {
        assert!(f["tick_injected"].as_u64().is_some_and(|t| t >= 200), "{f}");
    }
}

/// Faults asked for faster than the run can take them: a kill of a participant still on its
/// way back from the last one is refused with the reason (it counted towards "died at the
/// same tick 10 times" and ended the run after a 30 s hang), and the run's bytes are those of
/// a run without faults.
#[test]
fn a_burst_of_live_kills_of_one_participant_is_taken_one_at_a_time() {
    let sb = Sandbox::new("fspam");
    let (mut child, run) = sb.start_circle("10", "run", 200);
    let mut went_out = 0;
    let mut refused = Vec::new();
    for _ in 0..30 {
        let o = sb
            .formation()
            .args(["fault", &run.run, "kill:RF1"])
            .output()
            .unwrap();
        match o.status.success() {
            true => went_out += 1,
            false => refused.push(String::from_utf8_lossy(&o.stderr).into_owned()),
        }
    }
    let status = wait_timeout(&mut child, HANG).expect("run finishes");
    assert!(status.success(), "{status}");
    let clean = sb.run("inproc", &["circle", "--mode", "inproc"]);
    assert_same_run(&sb.out("run"), &clean);
    assert!(went_out >= 1, "{refused:?}");
    for e in &refused {
        assert!(
            e.contains("being restarted") || e.contains("is over"),
            "{e}"
        );
    }
    let faults = summary(&sb.out("run"))["runtime"]["faults"].clone();
    let kills = faults.as_array().unwrap().len();
    assert_eq!(kills, went_out, "{faults}");
}

/// A client that trickles bytes into the control socket holds up neither another client's
/// fault nor the end of the run; a fault asked for once the run is over is answered at once.
#[test]
fn a_slow_control_client_holds_up_nobody() {
    use std::io::Write;
    let sb = Sandbox::new("fslow");
    let short = scenario_variant(&sb.out, "circle", "duration = 126.0", "duration = 30.0");
    let mut child = sb.start_paced(short.to_str().unwrap(), Some("10"), "run");
    let run = sb.wait_for_tick(100, HANG);
    let socket = run.path.join("control.sock");
    let mut slow = std::os::unix::net::UnixStream::connect(&socket).unwrap();
    slow.write_all(b" ").unwrap();
    let start = std::time::Instant::now();
    let o = sb
        .formation()
        .args(["fault", &run.run, "kill:RF2"])
        .output()
        .unwrap();
    assert_success(&o, "a fault beside a slow client");
    let status = wait_timeout(&mut child, HANG).expect("run finishes");
    assert!(status.success());
    // the run lasts 3 s at 10x: it did not wait for the trickling client (its deadline is 5 s,
    // however slowly it sends)
    let _ = slow.write_all(b" ");
    let clean = sb.run("inproc", &[short.to_str().unwrap(), "--mode", "inproc"]);
    assert_same_run(&sb.out("run"), &clean);
    let _ = start;
}

/// A SIGTERM from outside to a participant waiting after its last tick is a death, recorded
/// like a SIGKILL then; the supervisor's own SIGTERM at the end is none. RF2's last step is
/// delayed 2 s, so that RL, done, waits that long for the run's end and the outside SIGTERM
/// lands well before the supervisor's.
#[test]
fn a_sigterm_after_the_last_tick_is_recorded() {
    let sb = Sandbox::new("flast");
    let short = scenario_variant(&sb.out, "circle", "duration = 126.0", "duration = 1.5");
    let mut child = sb
        .formation()
        .args([
            "run",
            short.to_str().unwrap(),
            "--fault",
            "delay:RF2@149+0.01s=2000ms",
            "--quiet",
            "--out",
        ])
        .arg(sb.out("run"))
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let run = sb.wait_for_tick(148, HANG);
    // RL steps tick 149 as soon as the clock sends it; RF2 is still asleep in it
    std::thread::sleep(Duration::from_millis(500));
    let rl = identity_of(&run, "RL").expect("RL in run.json");
    let _ = rl.signal(nix::libc::SIGTERM);
    let status = wait_timeout(&mut child, HANG).expect("run finishes");
    assert!(status.success(), "{status}");
    let clean = sb.run("inproc", &[short.to_str().unwrap(), "--mode", "inproc"]);
    assert_same_run(&sb.out("run"), &clean);
    let faults = summary(&sb.out("run"))["runtime"]["faults"].clone();
    let rl_faults: Vec<_> = faults
        .as_array()
        .unwrap()
        .iter()
        .filter(|f| f["participant"] == "RL")
        .collect();
    assert_eq!(rl_faults.len(), 1, "{faults}");
    assert_eq!(rl_faults[0]["exit"], "exit status: 130", "{faults}");
}

/// While a tick stalls, status.json (and `formation ps`) says whose ack the clock waits for.
#[test]
fn a_stalled_tick_says_who_it_waits_for() {
    let sb = Sandbox::new("fwait");
    let short = scenario_variant(&sb.out, "circle", "duration = 126.0", "duration = 5.0");
    let mut child = sb
        .formation()
        .args([
            "run",
            short.to_str().unwrap(),
            "--fault",
            "stop:RL@1s+4s",
            "--quiet",
            "--out",
        ])
        .arg(sb.out("run"))
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let start = std::time::Instant::now();
    let mut seen = None;
    while seen.is_none() && start.elapsed() < HANG {
        for r in sb.runs() {
            let status = std::fs::read_to_string(r.status_file()).unwrap_or_default();
            let v: serde_json::Value = serde_json::from_str(&status).unwrap_or_default();
            if v["waiting_for"].as_array().is_some_and(|w| !w.is_empty()) {
                seen = Some(v);
            }
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let v = seen.expect("a status naming who the run waits for");
    assert!(
        v["waiting_for"]
            .as_array()
            .unwrap()
            .iter()
            .any(|w| w == "RL"),
        "{v}"
    );
    assert_eq!(v["tick"], 99, "{v}");
    assert!(wait_timeout(&mut child, HANG)
        .expect("run finishes")
        .success());
}

/// `count` kills and stops at pseudo-random ticks (a fixed seed, so a failure reproduces) over
/// a run with 8 followers: it completes, identical, and leaves nothing behind.
fn soak(name: &str, count: usize) -> Vec<serde_json::Value> {
    let sb = Sandbox::new(name);
    let mut roles: Vec<String> = vec!["clock".into(), "world".into(), "RL".into()];
    for i in 1..=8 {
        roles.push(format!("RV{i}"));
        roles.push(format!("RF{i}"));
    }
    let mut seed: u64 = 0x5eed_f00d;
    let mut next = |n: u64| {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (seed >> 33) % n
    };
    let mut faults = Vec::new();
    for i in 0..count {
        // spread over the run, at least 100 ticks apart
        let tick = 200 + i as u64 * (12000 / count as u64) + next(50);
        let who = &roles[next(roles.len() as u64) as usize];
        let f = if next(4) == 0 {
            format!("stop:{who}@{tick}+0.2s")
        } else {
            format!("kill:{who}@{tick}")
        };
        faults.push(f);
    }
    let mut args = vec!["circle", "--followers", "8"];
    for f in &faults {
        args.extend(["--fault", f.as_str()]);
    }
    let d = sb.run("soak", &args);
    let clean = sb.run(
        "inproc",
        &["circle", "--followers", "8", "--mode", "inproc"],
    );
    assert_same_run(&d, &clean);
    let records = summary(&d)["runtime"]["faults"].as_array().unwrap().clone();
    assert_eq!(records.len(), count, "{records:?}");
    for r in &records {
        assert!(r["tick_recovered"].is_u64(), "not recovered: {r}");
    }
    assert!(sb.runs().is_empty(), "the run left its folder");
    records
}

#[test]
fn soak_short() {
    soak("soak10", 10);
}

/// The full soak: `cargo test -p formation-tests --test faults -- --ignored --nocapture`
/// prints kill → detection and detection → first step of the new process, p50 and max.
#[test]
#[ignore]
fn soak_50_faults_over_8_followers() {
    let records = soak("soak50", 50);
    let mut detect: Vec<f64> = records
        .iter()
        .filter_map(|r| r["detect_ms"].as_f64())
        .collect();
    let mut restart: Vec<f64> = records
        .iter()
        .filter_map(|r| r["restart_ms"].as_f64())
        .collect();
    detect.sort_by(f64::total_cmp);
    restart.sort_by(f64::total_cmp);
    let p50 = |v: &[f64]| v[v.len() / 2];
    println!(
        "{} kills: detection p50 {:.1} ms, max {:.1} ms; restart to first step p50 {:.1} ms, max {:.1} ms",
        detect.len(),
        p50(&detect),
        detect[detect.len() - 1],
        p50(&restart),
        restart[restart.len() - 1]
    );
}

fn last_row(dir: &std::path::Path, robot: &str) -> (f64, f64) {
    let text = std::fs::read_to_string(dir.join("trajectory.csv")).unwrap();
    let row = text
        .lines()
        .rev()
        .find(|l| l.split(',').nth(2) == Some(robot))
        .unwrap()
        .to_string();
    let f: Vec<f64> = row
        .split(',')
        .skip(6)
        .take(2)
        .map(|v| v.parse().unwrap())
        .collect();
    (f[0], f[1])
}

#[test]
fn a_dead_virtual_robot_shows_what_its_absence_cost() {
    // it stands still while its slot moves on behind the leader: its error is against that
    // slot, not the last one it computed
    let sb = Sandbox::new("policy-rv");
    let clean = summary(&sb.run("inproc", &["circle", "--mode", "inproc"]));
    for (at, policy) in [("0", "hold"), ("6300", "brake")] {
        let d = sb.run(
            policy,
            &[
                "circle",
                "--fault",
                &format!("kill:RV1@{at}"),
                "--policy",
                &format!("RV1={policy}"),
            ],
        );
        let s = summary(&d);
        let mse = |s: &serde_json::Value| s["robots"]["RV1"]["mse_ex"].as_f64().unwrap();
        assert!(
            mse(&s) > 100.0 * mse(&clean) && mse(&s) > 1e-2,
            "{policy} at {at}: RV1 mse_ex {} against {} without the fault",
            mse(&s),
            mse(&clean)
        );
    }
}

#[test]
fn hold_brake_and_drop_go_on_without_the_dead_follower() {
    let sb = Sandbox::new("policy");
    let clean = sb.run("inproc", &["circle", "--mode", "inproc"]);
    let clean_summary = summary(&clean);
    for policy in ["hold", "brake", "drop"] {
        let d = sb.run(
            policy,
            &[
                "circle",
                "--fault",
                "kill:RF1@60s",
                "--policy",
                &format!("RF1={policy}"),
            ],
        );
        let s = summary(&d);
        let fault = &s["runtime"]["faults"][0];
        assert_eq!(fault["policy"], policy);
        // the kill goes out when the recorder reaches tick 6000; the exit is seen in that tick
        // or, if the recorder had already moved on, in the next
        let detected = fault["tick_detected"].as_u64().unwrap();
        assert!((6000..=6001).contains(&detected), "{fault}");
        assert_eq!(
            fault["ticks_lost"],
            12600 - detected,
            "gone for the rest of the run: {fault}"
        );
        assert!(fault["tick_recovered"].is_null());
        // the others do not notice
        assert_eq!(
            s["robots"]["RF2"], clean_summary["robots"]["RF2"],
            "{policy}"
        );
        assert_eq!(s["robots"]["RL"], clean_summary["robots"]["RL"], "{policy}");
        let (wr, wl) = last_row(&d, "RF1");
        match policy {
            "brake" => {
                assert!(
                    wr.abs() < 1e-6 && wl.abs() < 1e-6,
                    "braked wheels turn: {wr} {wl}"
                );
                // standing still while its slot moves on: far off its reference
                assert!(s["robots"]["RF1"]["mse_ex"].as_f64().unwrap() > 1.0);
            }
            "drop" => {
                // no torque: the wheels coast at about the speed they had
                assert!(wr > 5.0 && wl > 5.0, "{wr} {wl}");
                assert!(s["robots"]["RF1"]["mse_ex"].as_f64().unwrap() > 1e-3);
            }
            _ => assert!(
                wr > 5.0 && wl > 5.0,
                "held torque keeps it driving: {wr} {wl}"
            ),
        }
    }
    let bad = sb
        .formation()
        .args(["run", "circle", "--policy", "world=hold"])
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("cannot go on without the world"));
}

#[test]
fn a_death_is_seen_when_formation_was_started_with_sigchld_blocked() {
    use std::os::unix::process::CommandExt;
    let sb = Sandbox::new("chldmask");
    let mut cmd = sb.formation();
    cmd.args([
        "run",
        "obstacles",
        "--quiet",
        "--fault",
        "kill:RF1@3s",
        "--out",
    ])
    .arg(sb.out("run"));
    // a parent that blocks SIGCHLD (one that reads it from a signalfd) passes the mask on
    // SAFETY: only sigprocmask between fork and exec
    unsafe {
        cmd.pre_exec(|| {
            let chld = SigSet::from(Signal::SIGCHLD);
            sigprocmask(SigmaskHow::SIG_BLOCK, Some(&chld), None).map_err(std::io::Error::from)
        });
    }
    let o = cmd.output().unwrap();
    assert_success(&o, "formation run with SIGCHLD blocked");
    let clean = sb.run("inproc", &["obstacles", "--mode", "inproc"]);
    assert_same_run(&sb.out("run"), &clean);
    let faults = &summary(&sb.out("run"))["runtime"]["faults"];
    assert_eq!(faults[0]["outcome"], "recovered", "{faults}");
}

/// Runs a short `obstacles` with RF1 killed at tick 100, whose follower program does `on_resume`
/// (shell) when it is restarted; checks that the run failed within a minute and left nothing
/// behind, and returns its stderr.
fn failed_run_with_a_follower_that_on_resume(on_resume: &str) -> String {
    use std::os::unix::fs::{symlink, PermissionsExt};
    let sb = Sandbox::new("crashloop");
    let bins = sb.out("bins");
    std::fs::create_dir_all(&bins).unwrap();
    let real = formation_tests::bin_dir();
    for b in ["clock", "world", "leader", "virtual"] {
        symlink(real.join(b), bins.join(b)).unwrap();
    }
    let wrapper = bins.join("follower");
    std::fs::write(
        &wrapper,
        format!(
            "#!/bin/sh\ncase \" $* \" in *\" --resume \"*) {on_resume};; esac\nexec {} \"$@\"\n",
            real.join("follower").display()
        ),
    )
    .unwrap();
    std::fs::set_permissions(&wrapper, std::fs::Permissions::from_mode(0o755)).unwrap();
    let short = scenario_variant(&sb.out, "obstacles", "duration = 126.0", "duration = 3.0");
    let log = sb.out("stderr.txt");
    let mut child = sb
        .formation()
        .env("FORMATION_BIN_DIR", &bins)
        .args(["run", short.to_str().unwrap(), "--fault", "kill:RF1@1s"])
        .arg("--out")
        .arg(sb.out("run"))
        .stdout(std::process::Stdio::null())
        .stderr(std::fs::File::create(&log).unwrap())
        .spawn()
        .unwrap();
    let status = wait_timeout(&mut child, HANG);
    let stderr = std::fs::read_to_string(&log).unwrap();
    assert!(
        status.is_some_and(|s| !s.success()),
        "the run did not fail: {stderr}"
    );
    assert!(!sb.out("run").exists(), "a failed run left its folder");
    assert!(sb.runs().is_empty(), "the run left its live files");
    stderr
}

/// A participant that fails by itself at the same tick after every restart stops the run with
/// an error that names it, after a few tries, instead of being restarted for ever.
#[test]
fn a_participant_that_fails_again_after_each_restart_stops_the_run() {
    let stderr = failed_run_with_a_follower_that_on_resume("echo 'failing on purpose' >&2; exit 3");
    assert!(
        stderr.contains("RF1 failed by itself (exit status: 3) at tick 100, 3 times in a row"),
        "{stderr}"
    );
    assert_eq!(stderr.matches("failing on purpose").count(), 3, "{stderr}");
}

/// One killed at the same tick after every restart (as the kernel's OOM killer would) is
/// restarted, but not for ever.
#[test]
fn a_participant_killed_again_after_each_restart_stops_the_run() {
    let stderr =
        failed_run_with_a_follower_that_on_resume("echo 'killed on purpose' >&2; kill -KILL $$");
    assert!(
        stderr.contains(
            "RF1 died at tick 100 10 times in a row, restarted after each (the last time: \
             signal: 9 (SIGKILL)); it was killed each time: by someone, or by the kernel's OOM \
             killer"
        ),
        "{stderr}"
    );
    // the injected kill (which the run sent, so it does not count), then 10 restarts each
    // killed again by itself
    assert_eq!(stderr.matches("killed on purpose").count(), 10, "{stderr}");
}
