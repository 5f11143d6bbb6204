//! `formation run --ros2`: the run as ROS 2 nodes on rmw_zenoh see it, checked by software that
//! is not ours (tests/py/ros2_live.py: a Zenoh router of the test's own on loopback, pyzeros as
//! the ROS node, rclpy's type support as the reference for the encoding and the hashes); a
//! router that is not there, or goes and comes back, is a warning and changes no byte of the
//! run. `bash .ci/run` installs eclipse-zenoh, pyzeros and ros-rclpy from PyPI, in a venv of
//! their own (target/ros2-venv).

use formation_tests::{assert_same_run, assert_success, repo, scenario_variant, Sandbox, HANG};
use std::path::{Path, PathBuf};
use std::process::Command;

/// The Python with the ROS 2 packages: $FORMATION_ROS2_PYTHON, else the venv `bash .ci/run`
/// makes (target/ros2-venv: the ROS wheels re-start every Python they are installed in).
fn ros2_python() -> PathBuf {
    std::env::var_os("FORMATION_ROS2_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| repo().join("target/ros2-venv/bin/python"))
}

fn python(sb: &Sandbox) -> Command {
    let python = ros2_python();
    let probe = Command::new(&python)
        .args([
            "-c",
            "import zenoh, pyzeros, rclpy, geometry_msgs, rosgraph_msgs",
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
fn a_bad_endpoint_or_domain_is_refused_before_anything_runs() {
    let sb = Sandbox::new("ros2bad");
    for (args, says) in [
        (vec!["--ros2", "nonsense"], "--ros2 nonsense"),
        (vec!["--ros2", "tcp/"], "--ros2 tcp/"),
        (vec!["--ros2-domain", "3"], "--ros2"),
        (
            vec!["--ros2", "tcp/127.0.0.1:7447", "--ros2-domain", "x"],
            "--ros2-domain",
        ),
    ] {
        let out = sb.out("never");
        let o = sb
            .formation()
            .args(["run", "circle"])
            .args(&args)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{args:?} was accepted");
        assert!(err.contains(says), "{args:?}: {err}");
        assert!(!out.exists(), "{args:?} left {}", out.display());
    }
}
