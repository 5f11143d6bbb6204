//! The live Foxglove view (`formation run --foxglove`) against viewers that speak the Foxglove
//! WebSocket protocol as the app does (tests/py/foxglove_live.py: `foxglove.sdk.v1`, messages
//! decoded from the schemas the run advertises): every frame a viewer sees is where
//! trajectory.csv has the robot, at the run's time; a fault asked for from the viewer is
//! injected and logged; a viewer that joins late gets the history; a viewer that hangs or
//! sends garbage costs the run nothing, and the run's bytes are those of a run without any.
//! `bash .ci/run` installs websockets and protobuf.

use formation_tests::{
    assert_same_run, assert_success, repo, scenario_variant, Sandbox, Started, HANG,
};
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

fn python() -> Command {
    let probe = Command::new("python3")
        .args(["-c", "import websockets, google.protobuf"])
        .output();
    assert!(
        probe.is_ok_and(|o| o.status.success()),
        "python3 with websockets and protobuf is needed: `python3 -m pip install websockets \
         protobuf` (bash .ci/run does)"
    );
    let mut c = Command::new("python3");
    c.arg(repo().join("tests/py/foxglove_live.py"));
    c
}

/// `formation run <scenario> --foxglove 127.0.0.1:0 <args>` started, and the address it serves.
fn start_with_view(sb: &Sandbox, scenario: &Path, name: &str, args: &[&str]) -> (Started, String) {
    let mut c = sb.formation();
    c.arg("run")
        .arg(scenario)
        .args(args)
        .args(["--foxglove", "127.0.0.1:0", "--quiet", "--out"])
        .arg(sb.out(name));
    let run = sb.spawn(&format!("run-{name}"), c);
    let end = Instant::now() + HANG;
    loop {
        let err = run.stderr_so_far();
        if let Some(url) = err
            .lines()
            .find_map(|l| l.strip_prefix("foxglove: serving the run at "))
            .and_then(|rest| rest.split_whitespace().next())
        {
            return (run, url.to_string());
        }
        assert!(
            Instant::now() < end,
            "formation run never said where it serves:\n{err}"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
}

fn follow(sb: &Sandbox, name: &str, url: &str, args: &[&str]) -> Started {
    let mut c = python();
    c.args(["follow", url])
        .arg(sb.out(&format!("{name}.json")))
        .args(args);
    sb.spawn(name, c)
}

fn check(sb: &Sandbox, viewer: Started, name: &str, run: &Path, args: &[&str]) {
    let ended = viewer.wait(HANG, name);
    assert_success(&ended.output(), &format!("viewer {name}"));
    let mut c = python();
    c.arg("check")
        .arg(sb.out(&format!("{name}.json")))
        .arg(run)
        .args(args);
    assert_success(
        &c.output().unwrap(),
        &format!("checking what viewer {name} saw"),
    );
}

#[test]
fn viewers_see_the_run_as_it_is_and_a_fault_from_one_changes_no_bit() {
    let sb = Sandbox::new("fox");
    let short = scenario_variant(&sb.out, "circle", "duration = 126.0", "duration = 6.0");
    // in real time: 6 s for four Pythons to start and connect on a busy machine (at ×2, now that
    // the view sends every tick, the last of them sometimes came after the run had ended)
    let (run, url) = start_with_view(&sb, &short, "live", &["--realtime", "1"]);
    let faulting = follow(
        &sb,
        "faulting",
        &url,
        &["--fault", "kill:RF1", "--at", "100"],
    );
    let late = follow(&sb, "late", &url, &["--late", "250"]);
    let stalled = follow(&sb, "stalled", &url, &["--stalled"]);
    let rude = follow(&sb, "rude", &url, &["--garbage"]);
    assert_success(
        &run.wait(HANG, "formation run --foxglove").output(),
        "formation run --foxglove",
    );
    let live = sb.out("live");
    check(
        &sb,
        faulting,
        "faulting",
        &live,
        &["--fault", "kill:RF1", "--last"],
    );
    let early = sb.out("faulting.json");
    let early = early.to_str().unwrap();
    check(
        &sb,
        late,
        "late",
        &live,
        &["--late", "250", "--like", early, "--last"],
    );
    check(&sb, rude, "rude", &live, &["--last"]);
    assert_success(
        &stalled.wait(HANG, "stalled viewer").output(),
        "stalled viewer",
    );
    // the kill the viewer asked for is in the run, which is the run without viewers or faults
    let summary = formation_tests::summary(&live);
    let faults = summary["runtime"]["faults"].as_array().unwrap();
    assert!(
        faults
            .iter()
            .any(|f| f["participant"] == "RF1" && f["kind"] == "kill"),
        "{faults:?}"
    );
    let plain = sb.run("plain", &[short.to_str().unwrap()]);
    assert_same_run(&live, &plain);
}

#[test]
fn a_fast_run_shows_its_last_tick_and_a_view_changes_no_bit_in_process_either() {
    let sb = Sandbox::new("foxfast");
    // the whole circle, fast: long enough (seconds) for a viewer to join before it ends
    let (run, url) = start_with_view(&sb, Path::new("circle"), "fast", &[]);
    let viewer = follow(&sb, "viewer", &url, &[]);
    assert_success(
        &run.wait(HANG, "formation run --foxglove").output(),
        "fast run",
    );
    check(&sb, viewer, "viewer", &sb.out("fast"), &["--last"]);
    let (inproc, _) = start_with_view(&sb, Path::new("circle"), "inproc", &["--mode", "inproc"]);
    assert_success(
        &inproc.wait(HANG, "--mode inproc --foxglove").output(),
        "in process",
    );
    let plain = sb.run("plain", &["circle", "--mode", "inproc"]);
    assert_same_run(&sb.out("fast"), &plain);
    assert_same_run(&sb.out("inproc"), &plain);
}

#[test]
fn an_address_in_use_or_malformed_is_refused_before_the_run() {
    let sb = Sandbox::new("foxbad");
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = taken.local_addr().unwrap().port();
    let cases = [
        (format!("127.0.0.1:{port}"), "cannot listen there"),
        ("127.0.0.1".to_string(), "write HOST:PORT"),
        ("127.0.0.1:99999".to_string(), "write HOST:PORT"),
        ("no.such.host.invalid:0".to_string(), "cannot listen there"),
    ];
    for (address, why) in cases {
        let out = sb.out("refused");
        let o = sb
            .formation()
            .args(["run", "circle", "--quiet", "--foxglove", &address, "--out"])
            .arg(&out)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "--foxglove {address} was taken");
        assert!(
            err.contains(&address) && err.contains(why),
            "--foxglove {address}: {err}"
        );
        assert!(!out.exists(), "a refused run left {}", out.display());
        assert!(sb.runs().is_empty(), "a refused run left a run folder");
    }
}
