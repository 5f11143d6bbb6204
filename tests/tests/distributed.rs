//! Distributed runs give the in-process run's bytes: same scenario, same binary, same bits.

use formation_tests::{assert_same_run, scenario_variant, summary, Sandbox};

/// Runs `args` both ways (`extra` only distributed) and compares them.
fn same_as_inproc(
    sandbox: &Sandbox,
    name: &str,
    args: &[&str],
    extra: &[&str],
) -> std::path::PathBuf {
    let mut d = args.to_vec();
    d.extend(["--mode", "distributed"]);
    d.extend(extra);
    let mut i = args.to_vec();
    i.extend(["--mode", "inproc"]);
    let dist = sandbox.run(&format!("{name}-distributed"), &d);
    let inproc = sandbox.run(&format!("{name}-inproc"), &i);
    assert_same_run(&dist, &inproc);
    assert!(sandbox.runs().is_empty(), "the run left its folder behind");
    dist
}

#[test]
fn circle_distributed_is_byte_identical() {
    let sb = Sandbox::new("circle");
    let d = same_as_inproc(&sb, "circle", &["circle"], &[]);
    let s = summary(&d);
    assert_eq!(s["mode"], "distributed");
    assert_eq!(s["runtime"]["clock"]["ticks"], 12600);
    assert_eq!(s["runtime"]["rejected_messages"], 0);
    assert!(
        s["runtime"]["clock"]["tick_latency"]["p50_ns"]
            .as_u64()
            .unwrap()
            > 0
    );
}

#[test]
fn every_hop_over_zenoh_on_one_host_is_byte_identical() {
    let sb = Sandbox::new("zenoh");
    let d = same_as_inproc(&sb, "obstacles", &["obstacles"], &["--transport", "zenoh"]);
    assert_eq!(summary(&d)["runtime"]["clock"]["ticks"], 12600);
}

#[test]
fn obstacles_distributed_is_byte_identical() {
    let sb = Sandbox::new("obstacles");
    same_as_inproc(&sb, "obstacles", &["obstacles"], &[]);
}

#[test]
fn tangent_planner_distributed_is_byte_identical() {
    let sb = Sandbox::new("tangent");
    same_as_inproc(&sb, "tangent", &["obstacles-tangent"], &[]);
}

#[test]
fn eight_followers_distributed_is_byte_identical() {
    let sb = Sandbox::new("eightf");
    let d = same_as_inproc(&sb, "f8", &["circle", "--followers", "8"], &[]);
    let s = summary(&d);
    assert_eq!(s["followers"], 8);
    assert!(s["robots"]["RF8"].is_object());
}

#[test]
fn realtime_run_reports_lateness_and_stays_identical() {
    let sb = Sandbox::new("realtime");
    let short = scenario_variant(&sb.out, "circle", "duration = 126.0", "duration = 1.5");
    let short = short.to_str().unwrap();
    let d = same_as_inproc(&sb, "rt", &[short], &["--realtime"]);
    let s = summary(&d);
    let clock = &s["runtime"]["clock"];
    assert_eq!(clock["pacing"], "realtime");
    assert!(clock["lateness"]["p99_ns"].is_u64(), "{clock}");
    assert!(clock["deadline_misses"].is_u64());
    // 150 ticks of 10 ms take at least 1.49 s of wall time
    assert!(clock["wall_time_s"].as_f64().unwrap() >= 1.49, "{clock}");
}
