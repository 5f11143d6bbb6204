//! `formation run --ros2`: the run as ROS 2 nodes on rmw_zenoh see it, checked by software that
//! is not ours (tests/py/ros2_live.py: a Zenoh router of the test's own on loopback, pyzeros as
//! the ROS node, rclpy's type support as the reference for the encoding and the hashes); a
//! router that is not there, or goes and comes back, is a warning and changes no byte of the
//! run. `bash .ci/run` installs eclipse-zenoh, pyzeros and ros-rclpy from PyPI, in a venv of
//! their own (target/ros2-venv).

use formation_tests::{assert_same_run, assert_success, repo, scenario_variant, Sandbox, HANG};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

/// The Python with the ROS 2 packages: $FORMATION_ROS2_PYTHON, else the venv `bash .ci/run`
/// makes (target/ros2-venv: the ROS wheels re-start every Python they are installed in).
fn ros2_python() -> PathBuf {
    std::env::var_os("FORMATION_ROS2_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| repo().join("target/ros2-venv/bin/python"))
}

fn python(sb: &Sandbox) -> Command {
    let python = ros2_python();
    // found, not imported: rclpy's tracing would leave its files in /dev/shm
    let probe = Command::new(&python)
        .args([
            "-c",
            "import importlib.util as u, sys; sys.exit(any(u.find_spec(m) is None for m in \
             ['zenoh', 'pyzeros', 'rclpy', 'geometry_msgs', 'rosgraph_msgs']))",
        ])
        .output();
    assert!(
        probe.is_ok_and(|o| o.status.success()),
        "{} with eclipse-zenoh, pyzeros and rclpy is needed: `python3 -m venv target/ros2-venv \
         && target/ros2-venv/bin/python -m pip install eclipse-zenoh==1.10.2 pyzeros==0.1.0 \
         'ros-rclpy[fastrtps]==9.1.2' ros-geometry-msgs==5.5.1 ros-rosgraph-msgs==2.3.0` \
         (bash .ci/run does), or FORMATION_ROS2_PYTHON naming a Python that has them",
        python.display()
    );
    let mut c = Command::new(python);
    c.current_dir(repo())
        .env("FORMATION_RUNTIME_DIR", &sb.runtime)
        .env("FORMATION_BIN_DIR", formation_tests::bin_dir())
        .arg(repo().join("tests/py/ros2_live.py"));
    c
}

/// The circle, `seconds` long.
fn circle(sb: &Sandbox, seconds: u32) -> PathBuf {
    scenario_variant(
        &sb.out,
        "circle",
        "duration = 126.0",
        &format!("duration = {seconds}.0"),
    )
}

fn live(sb: &Sandbox, mode: &str, scenario: &Path) {
    let mut c = python(sb);
    c.arg(mode)
        .arg(formation_tests::bin_dir().join("formation"))
        .arg(scenario)
        .arg(&sb.out);
    let check = sb
        .spawn(&format!("ros2-{mode}"), c)
        .wait(HANG, "ros2_live.py");
    assert_success(&check.output(), &format!("ros2_live.py {mode}"));
}

#[test]
fn ros_nodes_see_every_robot_where_trajectory_csv_has_it() {
    let sb = Sandbox::new("ros2live");
    let scenario = circle(&sb, 4);
    live(&sb, "live", &scenario);
    let plain = sb.run("plain", &[scenario.to_str().unwrap(), "--mode", "inproc"]);
    assert_same_run(&sb.out("ros2-live"), &plain);
}

#[test]
fn a_router_that_goes_and_comes_back_is_a_warning_and_changes_no_byte() {
    let sb = Sandbox::new("ros2flap");
    let scenario = circle(&sb, 6);
    live(&sb, "flap", &scenario);
    let plain = sb.run("plain", &[scenario.to_str().unwrap(), "--mode", "inproc"]);
    assert_same_run(&sb.out("ros2-flap"), &plain);
}

#[test]
fn no_router_is_a_warning_and_the_run_goes_on_unchanged() {
    let sb = Sandbox::new("ros2none");
    let scenario = circle(&sb, 2);
    // a port nobody listens on: bound, then let go
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .unwrap();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let plain = sb.run("plain", &[scenario.to_str().unwrap(), "--mode", "inproc"]);
    for mode in ["inproc", "distributed"] {
        let out = sb.out(mode);
        let o = sb
            .formation()
            .arg("run")
            .arg(&scenario)
            .args(["--mode", mode, "--ros2", &endpoint, "--ros2-domain", "7"])
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        assert_success(&o, &format!("--ros2 with no router, {mode}"));
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            err.contains(&format!("ros2: no Zenoh router answered at {endpoint}"))
                || err.contains(&format!("ros2: no Zenoh router answers at {endpoint}")),
            "{mode}: no warning of the missing router:\n{err}"
        );
        assert_same_run(&out, &plain);
    }
}

#[test]
fn a_listener_that_never_answers_holds_neither_the_end_nor_a_stop() {
    let sb = Sandbox::new("ros2hole");
    let scenario = circle(&sb, 4);
    // it accepts connections and says nothing: a Zenoh session tries it until its handshake
    // gives up, which held the run's end for 10 s and a Ctrl-C for 8
    let hole = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let endpoint = format!("tcp/{}", hole.local_addr().unwrap());
    let plain = sb.run("plain", &[scenario.to_str().unwrap(), "--mode", "inproc"]);
    for mode in ["inproc", "distributed"] {
        let out = sb.out(mode);
        let t = std::time::Instant::now();
        let o = sb
            .formation()
            .arg("run")
            .arg(&scenario)
            .args(["--mode", mode, "--ros2", &endpoint, "--out"])
            .arg(&out)
            .output()
            .unwrap();
        let took = t.elapsed();
        assert_success(&o, &format!("--ros2 to a silent listener, {mode}"));
        let stdout = String::from_utf8_lossy(&o.stdout);
        assert!(
            stdout.contains("ros2: published 0 of 400 ticks to the router"),
            "{mode}: {stdout}"
        );
        assert_same_run(&out, &plain);
        // not a speed target: the end used to wait 10 s for the listener
        assert!(took < Duration::from_secs(8), "{mode}: {took:?}");
        let wall = formation_tests::summary(&out)["wall_time_s"]
            .as_f64()
            .unwrap();
        assert!(
            wall < 3.0,
            "{mode}: wall_time_s {wall} counts the bridge's goodbye"
        );
    }
    // a stop while the session tries the listener
    let mut c = sb.formation();
    c.arg("run")
        .arg(&scenario)
        .args(["--realtime", "1", "--quiet", "--ros2", &endpoint, "--out"])
        .arg(sb.out("stopped"));
    let run = sb.spawn("stopped", c);
    std::thread::sleep(Duration::from_millis(1500));
    let t = std::time::Instant::now();
    let pid = nix::unistd::Pid::from_raw(run.pid() as i32);
    nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGTERM).unwrap();
    let ended = run.wait(HANG, "the stopped run");
    assert_eq!(ended.output().status.code(), Some(130));
    assert!(t.elapsed() < Duration::from_secs(5), "{:?}", t.elapsed());
    assert!(!sb.out("stopped").exists());
    drop(hole);
}

#[test]
fn a_bad_endpoint_or_domain_is_refused_before_anything_runs() {
    let sb = Sandbox::new("ros2bad");
    let mut cases = vec![
        (vec!["--ros2", "nonsense"], "--ros2 nonsense".to_string()),
        (vec!["--ros2", "tcp/"], "--ros2 tcp/".into()),
        (vec!["--ros2-domain", "3"], "--ros2".into()),
        (
            vec!["--ros2", "tcp/127.0.0.1:7447", "--ros2-domain", "x"],
            "--ros2-domain".into(),
        ),
        // ROS 2's domains are 0 to 232
        (
            vec!["--ros2", "tcp/127.0.0.1:7447", "--ros2-domain", "233"],
            "--ros2-domain".into(),
        ),
        // the scenario taken for the endpoint: said so
        (vec!["--ros2", "circle"], "if circle is the scenario".into()),
        // a file that is not a socket
        (
            vec!["--ros2", "unixsock-stream//etc/passwd"],
            "--ros2 unixsock-stream//etc/passwd".into(),
        ),
        // with a live view asked for too, nothing is served before the refusal
        (
            vec!["--foxglove", "127.0.0.1:0", "--ros2", "tcp/h:0"],
            "--ros2 tcp/h:0".into(),
        ),
    ];
    let long = format!("tcp/{}:7447", "a".repeat(300));
    for bad in [
        "tcp/a b:7447",
        "tcp/[::1:7447",
        "tcp/127.0.0.1:7447:7448",
        "tcp/,127.0.0.1:7447",
        "tcp/127.0.0.1?x=1:7447",
        "tcp/-x:1",
        "tcp/\u{fc}:7447",
        "tcp/localhost:0",
        "tcp/localhost:+7447",
        "udp/127.0.0.1:7447",
        long.as_str(),
    ] {
        cases.push((vec!["--ros2", bad], format!("--ros2 {bad}")));
    }
    for (args, says) in cases {
        let out = sb.out("never");
        let o = sb
            .formation()
            .arg("run")
            .args(&args)
            .arg("circle")
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{args:?} was accepted");
        assert!(err.contains(&says), "{args:?}: {err}");
        assert!(!err.contains("foxglove: serving"), "{args:?}: {err}");
        assert!(!out.exists(), "{args:?} left {}", out.display());
    }
}
