//! A participant refuses to join a run it does not belong to, and messages of another run or an
//! old tick are rejected and counted.

use formation_runtime::iceoryx::{open_pubsub, ServiceLimits};
use formation_runtime::run_dir::RunDir;
use formation_tasks::scenario::Scenario;
use formation_tasks::{Graph, Roster};
use formation_tests::{assert_same_run, bin_dir, repo, wait_timeout, Sandbox};
use iceoryx2::prelude::*;
use ipc_types::{names, Header, RobotId, RobotState};
use std::process::{Command, Stdio};

/// A run folder holding the circle scenario, as the orchestrator would write it.
fn fake_run(sb: &Sandbox) -> (RunDir, Scenario) {
    let s = Scenario::load(&repo().join("configs/circle.toml")).unwrap();
    let dir = RunDir::new(&sb.runtime, 0x1234_5678_9abc_def0);
    std::fs::create_dir_all(&dir.path).unwrap();
    std::fs::write(dir.scenario_file(), s.to_bytes()).unwrap();
    (dir, s)
}

fn world(dir: &RunDir, hash: &str) -> std::process::Output {
    world_with(dir, hash, &[])
}

fn world_with(dir: &RunDir, hash: &str, extra: &[&str]) -> std::process::Output {
    let mut child = Command::new(bin_dir().join("world"))
        .args(extra)
        .args([
            "--run",
            &dir.run,
            "--scenario-hash",
            hash,
            "--give-up-s",
            "2",
        ])
        .arg("--runtime-dir")
        .arg(dir.path.parent().unwrap())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    wait_timeout(&mut child, formation_tests::HANG).expect("world exits");
    child.wait_with_output().unwrap()
}

#[test]
fn the_socket_baseline_refuses_a_run_with_a_recorder() {
    let sb = Sandbox::new("udsrec");
    let (dir, s) = fake_run(&sb);
    let o = world_with(&dir, &s.hash(), &["--transport", "uds"]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("--no-recorder"), "{err}");
}

#[test]
fn a_different_scenario_hash_refuses_to_join() {
    let sb = Sandbox::new("hash");
    let (dir, s) = fake_run(&sb);
    let mut other = s.clone();
    other.followers[0].gains.kp += 1.0;
    let o = world(&dir, &other.hash());
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("scenario hash mismatch") && err.contains("refusing to join"),
        "{err}"
    );
}

#[test]
fn a_mismatched_message_type_refuses_to_join() {
    let sb = Sandbox::new("type");
    let (dir, s) = fake_run(&sb);
    // someone holds the run's tick service with another payload type
    let node = NodeBuilder::new()
        .config(&formation_runtime::iceoryx::config(&dir, 128).unwrap())
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .unwrap();
    let limits = ServiceLimits::of(&Graph::new(Roster::new(2)));
    let _service = open_pubsub::<u64>(&node, &names::tick(&dir.run), limits, 8);
    let o = world(&dir, &s.hash());
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("another message type")
            && err.contains(&format!("formation.v{}.Tick", ipc_types::PROTOCOL_VERSION)),
        "{err}"
    );
}

#[test]
fn foreign_and_stale_messages_are_rejected_and_counted() {
    // our node outlives the run's folder, which the orchestrator removes: that is expected
    set_log_level(LogLevel::Fatal);
    let sb = Sandbox::new("foreign");
    let (mut child, run) = sb.start_circle("20", "run", 50);
    let node = NodeBuilder::new()
        .config(&formation_runtime::iceoryx::config(&run, 128).unwrap())
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .unwrap();
    // the limits the run made the service with (a stream's own, not the run's)
    let graph = Graph::new(Roster::new(2));
    let state_rl = graph
        .find(ipc_types::Payload::RobotState, Some(RobotId::leader()))
        .unwrap();
    let limits = ServiceLimits::of(&graph).for_stream(graph.stream(state_rl));
    let service = open_pubsub::<RobotState>(
        &node,
        &names::state(&run.run, "RL"),
        limits,
        limits.buffer(ipc_types::Payload::RobotState),
    )
    .unwrap();
    let publisher = service.publisher_builder().create().unwrap();
    let fake = |run_id, tick| RobotState {
        header: Header::new(run_id, tick),
        robot: RobotId::leader(),
        x: 1e9,
        y: 1e9,
        theta: 0.0,
        omega_r: 0.0,
        omega_l: 0.0,
    };
    publisher.send_copy(fake(run.run_id ^ 1, 60)).unwrap(); // another run
    publisher.send_copy(fake(run.run_id, 3)).unwrap(); // a tick long past
                                                       // the publisher stays until the run ends: samples of a dropped publisher are withdrawn
    let status = wait_timeout(&mut child, formation_tests::HANG).expect("run finishes");
    drop(publisher);
    assert!(status.success());
    let s = formation_tests::summary(&sb.out("run"));
    // RL's state goes to the leader, both virtual robots and the recorder: 2 × 4 rejections
    assert_eq!(s["runtime"]["rejected_messages"], 8, "{}", s["runtime"]);
    assert_eq!(s["runtime"]["clock"]["participants"]["RL"]["rejected"], 2);
    // and the run is unharmed
    let inproc = sb.run("inproc", &["circle", "--mode", "inproc"]);
    assert_same_run(&sb.out("run"), &inproc);
}
