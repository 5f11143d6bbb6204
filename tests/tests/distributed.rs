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
    let wall = clock["wall_time_s"].as_f64().unwrap();
    assert!(wall >= 1.49, "{clock}");
    // the recorder, which acks only every few ticks, waits most of them for the next tick to
    // come: its acks carry the time of the ticks it did not ack, so its means cover the run
    let recorder = &clock["participants"]["recorder"];
    let per_tick =
        recorder["wait_ns_mean"].as_f64().unwrap() + recorder["compute_ns_mean"].as_f64().unwrap();
    let busy = per_tick * 150.0 / 1e9;
    assert!(
        (0.7 * wall..=1.3 * wall).contains(&busy),
        "recorder {busy} s of {wall} s: {clock}"
    );
}

/// The CPUs in a `Cpus_allowed_list` of /proc/<pid>/status ("0-1", "0,2-3").
fn cpu_list(pid: &str) -> Vec<usize> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    let list = status
        .lines()
        .find_map(|l| l.strip_prefix("Cpus_allowed_list:"))
        .unwrap_or_default()
        .trim()
        .to_string();
    list.split(',')
        .filter(|r| !r.is_empty())
        .flat_map(|r| {
            let (a, b) = r.split_once('-').unwrap_or((r, r));
            a.parse::<usize>().unwrap()..=b.parse::<usize>().unwrap()
        })
        .collect()
}

/// Each participant's name, pid and the CPUs it may run on, from `formation ps --json` (the
/// orchestrator as the recorder).
fn pinned_now(sb: &Sandbox) -> Vec<(String, String, Vec<usize>)> {
    let ps = sb.formation().args(["ps", "--json"]).output().unwrap();
    formation_tests::assert_success(&ps, "formation ps --json");
    let rows: serde_json::Value = serde_json::from_slice(&ps.stdout).unwrap();
    let mut seen: Vec<(String, String, Vec<usize>)> = rows[0]["participants"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| {
            (
                p["name"].as_str().unwrap().to_string(),
                p["pid"].to_string(),
            )
        })
        .chain([("recorder".to_string(), rows[0]["pid"].to_string())])
        .map(|(name, pid)| {
            let cpus = cpu_list(&pid);
            (name, pid, cpus)
        })
        .collect();
    seen.sort();
    seen
}

#[test]
fn a_pinned_run_puts_each_process_on_its_cpu_also_after_a_restart_and_keeps_the_bits() {
    let sb = Sandbox::new("pin");
    let short = scenario_variant(&sb.out, "circle", "duration = 126.0", "duration = 2.5");
    let short = short.to_str().unwrap();
    let mut child = sb
        .formation()
        .args(["run", short, "--realtime", "--pin", "--quiet"])
        .args(["--fault", "kill:RF1@0.8s", "--out"])
        .arg(sb.out("pinned"))
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // dealt round-robin over this process's CPUs in the order of the tick
    let cpus = cpu_list("self");
    let order = [
        "clock", "world", "RL", "RF1", "RV1", "RF2", "RV2", "recorder",
    ];
    let mut want: Vec<(String, Vec<usize>)> = order
        .iter()
        .enumerate()
        .map(|(i, r)| (r.to_string(), vec![cpus[i % cpus.len()]]))
        .collect();
    want.sort();
    let cpus_of = |seen: &[(String, String, Vec<usize>)]| -> Vec<(String, Vec<usize>)> {
        seen.iter()
            .map(|(n, _, c)| (n.clone(), c.clone()))
            .collect()
    };
    let pid_of = |seen: &[(String, String, Vec<usize>)], who: &str| {
        seen.iter()
            .find(|(n, _, _)| n == who)
            .map(|(_, p, _)| p.clone())
    };
    sb.wait_for_tick(20, formation_tests::HANG);
    let before = pinned_now(&sb);
    assert_eq!(cpus_of(&before), want, "CPUs {cpus:?}");
    // RF1 is killed at tick 80 and started again: on the same CPU
    sb.wait_for_tick(150, formation_tests::HANG);
    let after = pinned_now(&sb);
    assert_ne!(
        pid_of(&before, "RF1"),
        pid_of(&after, "RF1"),
        "RF1 was not restarted"
    );
    assert_eq!(cpus_of(&after), want, "after the restart");
    let status = formation_tests::wait_timeout(&mut child, formation_tests::HANG);
    assert!(status.is_some_and(|s| s.success()), "{status:?}");
    let d = sb.out("pinned");
    let faults = &summary(&d)["runtime"]["faults"];
    assert_eq!(faults[0]["outcome"], "recovered", "{faults}");
    let inproc = sb.run("inproc", &[short, "--mode", "inproc"]);
    assert_same_run(&d, &inproc);
}
