//! `formation bench` in a short form, so it cannot rot; the figures come from full runs.

use formation_tests::{assert_success, Sandbox};

#[test]
fn bench_measures_every_transport_wait_and_the_baseline() {
    let sb = Sandbox::new("bench");
    let doc = sb.out("docs").join("benchmarks.md");
    let o = sb
        .formation()
        .args([
            "bench",
            "--ticks",
            "300",
            "--followers",
            "1,2",
            "--pingpong-rounds",
            "200",
            "--pin",
        ])
        .args(["--realtime-s", "0.3", "--startup-followers", "3"])
        .args(["--json", "--doc"])
        .arg(&doc)
        .output()
        .unwrap();
    assert_success(&o, "formation bench");
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let configs = r["configs"].as_array().unwrap();
    assert_eq!(
        configs.len(),
        2 * (1 + 3 * 3 + 3 * 2 + 3),
        "in-process, then iceoryx2, UDS and iceoryx2 with the recorder for each of 3 waits, \
         iceoryx2 pinned without and with the recorder, and iceoryx2 with the recorder and a \
         Foxglove viewer, for 1 and 2 followers"
    );
    for c in configs {
        for key in ["p50_ns", "p99_ns", "max_ns"] {
            assert!(c[key].as_u64().unwrap() > 0, "{key} in {c}");
        }
        assert!(c["p50_ns"].as_u64() <= c["p99_ns"].as_u64());
        assert!(c["ticks_per_s"].as_f64().unwrap() > 0.0);
        assert!(c["cpu_ns_per_tick"].as_f64().unwrap() > 0.0);
        assert_eq!(c["ticks"], 300);
        // the recorder's own CPU, a part of every process's, only where it took part
        match c["recorder_cpu_ns_per_tick"].as_f64() {
            Some(own) => {
                assert_eq!(c["recorder"], true, "{c}");
                assert!(
                    own > 0.0 && own < c["cpu_ns_per_tick"].as_f64().unwrap(),
                    "{c}"
                );
            }
            None => assert_eq!(c["recorder"], false, "{c}"),
        }
        // each process's CPU a tick, which make up every process's
        let by = c["cpu_ns_per_tick_by"].as_object();
        if c["transport"] == "inproc" {
            assert!(by.is_none(), "{c}");
        } else {
            let by = by.unwrap();
            let n = c["followers"].as_u64().unwrap() as usize;
            let recorder = usize::from(c["recorder"] == true);
            assert_eq!(
                by.len(),
                3 + 2 * n + recorder,
                "clock, world, RL, RV, RF: {c}"
            );
            let sum: f64 = by.values().map(|v| v.as_f64().unwrap()).sum();
            let all = c["cpu_ns_per_tick"].as_f64().unwrap();
            // each figure is whole nanoseconds, rounded down on its own
            assert!((sum - all).abs() <= by.len() as f64, "{sum} vs {all}: {c}");
        }
    }
    // the in-process command as a user times it, and a team's start-up
    let whole = &r["whole_run"];
    assert_eq!(whole["whole_command"], true);
    assert_eq!(whole["wall_s"].as_array().unwrap().len(), 5);
    let startup = &r["startup"];
    assert_eq!(startup["followers"], 3);
    let (first, end) = (
        startup["startup_s"].as_array().unwrap(),
        startup["whole_s"].as_array().unwrap(),
    );
    assert_eq!((first.len(), end.len()), (3, 3));
    for (a, b) in first.iter().zip(end) {
        let (a, b) = (a.as_f64().unwrap(), b.as_f64().unwrap());
        assert!(0.0 < a && a < b, "first tick at {a} s of a {b} s command");
    }
    for (transport, wait) in [
        ("iceoryx2", "block"),
        ("iceoryx2", "spin"),
        ("iceoryx2", "hybrid"),
        ("iceoryx2 pinned", "block"),
        ("iceoryx2 pinned", "spin"),
        ("iceoryx2 pinned", "hybrid"),
        ("iceoryx2 + Foxglove viewer", "block"),
        ("iceoryx2 + Foxglove viewer", "spin"),
        ("iceoryx2 + Foxglove viewer", "hybrid"),
        ("uds", "block"),
        ("uds", "spin"),
        ("uds", "hybrid"),
        ("inproc", "none"),
    ] {
        assert!(
            configs
                .iter()
                .any(|c| c["transport"] == transport && c["wait"] == wait),
            "{transport} {wait} missing"
        );
    }
    let participants = |recorder: bool| {
        configs
            .iter()
            .find(|c| {
                c["transport"] == "iceoryx2" && c["followers"] == 1 && c["recorder"] == recorder
            })
            .unwrap()["participants"]
            .as_object()
            .unwrap()
            .len()
    };
    // one follower: world, RL, RV1, RF1, and the recorder where it takes part
    assert_eq!(participants(true), 5);
    assert_eq!(participants(false), 4);
    let ratios = r["ratios"].as_array().unwrap();
    assert_eq!(ratios.len(), 6, "3 waits × 2 follower counts");
    for x in ratios {
        for key in [
            "iceoryx2_over_uds_p50",
            "iceoryx2_over_uds_block_p50",
            "iceoryx2_over_inproc_p50",
            "recorder_over_bare_p50",
            "viewer_over_recorder_p50",
        ] {
            assert!(x[key].as_f64().unwrap() > 0.0, "{key} in {x}");
        }
    }
    let pingpong = r["pingpong"].as_array().unwrap();
    assert_eq!(pingpong.len(), 6, "2 transports × 3 waits");
    for p in pingpong {
        assert!(p["p50_ns"].as_u64().unwrap() > 0, "{p}");
        assert_eq!(p["rounds"], 200);
    }
    let realtime = r["realtime"].as_array().unwrap();
    assert_eq!(realtime.len(), 3);
    for x in realtime {
        assert_eq!(x["ticks"], 30, "{x}");
        assert!(x["cpu_pct_of_core"].as_f64().unwrap() > 0.0, "{x}");
        assert!(x["seconds"].as_f64().unwrap() >= 0.29, "{x}");
    }
    // the machine's own floors: its caches after a paced tick's pause, its cheapest wake-up
    let cold = &r["cold_cache"];
    assert_eq!(
        (cold["rounds"].as_u64(), cold["sleep_us"].as_u64()),
        (Some(200), Some(10_000))
    );
    assert!(cold["hot_p50_ns"].as_u64().unwrap() > 0, "{cold}");
    assert!(cold["after_sleep_p50_ns"].as_u64().unwrap() > 0, "{cold}");
    let floor = &r["wake_floor"];
    // at least a thousand, whatever the ping-pongs' count
    assert_eq!(floor["round_trips"], 1000);
    assert_eq!(
        floor["batches_cpu_ns_per_wake"].as_array().unwrap().len(),
        5
    );
    assert!(floor["cpu_ns_per_wake"].as_f64().unwrap() > 0.0, "{floor}");
    assert!(r["growth"].as_array().unwrap().len() >= 7);
    assert!(r["machine"]["cores"].as_u64().unwrap() >= 1);
    let md = std::fs::read_to_string(&doc).unwrap();
    for heading in [
        "## Targets",
        "### Ping-pong",
        "### Real time",
        "bench-latency-vs-followers.png",
        "`formation run --pin` as it runs",
        "best iceoryx2 pinned tick",
        "## Behind the missed targets",
        "### The recorder's core time",
        "with a Foxglove viewer ÷ recorder only",
        "every process's CPU per tick ≤ 10 × the in-process tick's",
        "the whole run ≤ 2 % of one core",
        "### CPU per tick of each process",
        "`formation run --followers 3` of 1 s simulated: from the command to the first tick",
        "### Start-up",
        "### The caches after a pause of one tick",
        "### The cheapest blocking wake-up",
    ] {
        assert!(md.contains(heading), "{heading} missing from benchmarks.md");
    }
    let png = std::fs::read(
        doc.parent()
            .unwrap()
            .join("figures/bench-latency-vs-followers.png"),
    )
    .unwrap();
    // the page can be written again from the JSON beside it, to the letter
    let again = sb.out("again").join("benchmarks.md");
    let o = sb
        .formation()
        .args(["bench", "--from-json"])
        .arg(doc.with_extension("json"))
        .arg("--doc")
        .arg(&again)
        .output()
        .unwrap();
    assert_success(&o, "formation bench --from-json");
    assert_eq!(std::fs::read_to_string(&again).unwrap(), md);
    assert_eq!(&png[1..4], b"PNG");
    assert!(sb.runs().is_empty(), "bench left a run folder behind");
}

#[test]
fn bench_rounds_give_the_median_round_of_each_configuration() {
    let sb = Sandbox::new("benchr");
    // what a killed bench left, which this one removes, saying so on stderr: stdout is JSON
    let tmp = sb.out("tmp");
    let dead = tmp.join("formation-bench-4-0");
    std::fs::create_dir_all(&dead).unwrap();
    std::fs::write(dead.join(".formation-bench.lock"), "").unwrap();
    let o = sb
        .formation()
        .env("TMPDIR", &tmp)
        .args([
            "bench",
            "--ticks",
            "200",
            "--followers",
            "1",
            "--wait",
            "hybrid",
        ])
        .args([
            "--transport",
            "iceoryx2",
            "--no-recorder",
            "--pingpong-rounds",
            "0",
        ])
        .args(["--rounds", "3", "--json"])
        .output()
        .unwrap();
    assert_success(&o, "formation bench --rounds 3");
    assert!(!dead.exists());
    assert!(String::from_utf8_lossy(&o.stderr).contains("left by a killed benchmark"));
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(r["rounds"], 3);
    let configs = r["configs"].as_array().unwrap();
    assert_eq!(
        configs.len(),
        2,
        "in process and iceoryx2 hybrid: {configs:?}"
    );
    for c in configs {
        let mut p50s: Vec<u64> = c["rounds_p50_ns"]
            .as_array()
            .unwrap_or_else(|| panic!("no rounds in {c}"))
            .iter()
            .map(|v| v.as_u64().unwrap())
            .collect();
        assert_eq!(p50s.len(), 3, "{c}");
        p50s.sort();
        assert_eq!(c["p50_ns"].as_u64(), Some(p50s[1]), "{c}");
    }
    assert!(sb.runs().is_empty(), "bench left a run folder behind");
}

/// `formation bench` of one follower, 100 ticks, iceoryx2 and the hybrid wait only.
fn short_bench(sb: &Sandbox) -> std::process::Command {
    let mut c = sb.formation();
    c.args(["bench", "--ticks", "100", "--followers", "1"])
        .args(["--wait", "hybrid", "--transport", "iceoryx2"])
        .args(["--no-recorder", "--pingpong-rounds", "0"]);
    c
}

#[test]
fn bench_says_what_it_measures_one_follower_in_the_singular() {
    let sb = Sandbox::new("benchs");
    let o = short_bench(&sb).output().unwrap();
    assert_success(&o, "formation bench");
    let said = String::from_utf8_lossy(&o.stderr);
    assert!(
        said.contains("1 follower: ") && !said.contains("1 followers"),
        "one follower, in the singular:\n{said}"
    );
    assert!(sb.runs().is_empty(), "bench left a run folder behind");
}

#[test]
fn bench_from_json_refuses_what_only_a_measurement_would_use() {
    let sb = Sandbox::new("benchj");
    for flag in [
        &["--followers", "1"][..],
        &["--rounds", "3"],
        &["--pin"],
        &["circle"],
        &["--plain-tcp"],
        &["--token-file", "token"],
    ] {
        let o = sb
            .formation()
            .args(["bench", "--from-json", "earlier.json"])
            .args(flag)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{flag:?}: {err}");
        assert!(
            err.contains("--from-json") && err.contains("cannot be used with"),
            "{flag:?}: {err}"
        );
    }
    // the link flags are for --split-host's host, and are refused without one
    let o = sb
        .formation()
        .args(["bench", "--plain-tcp", "--followers", "1"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("--split-host, and there is none"), "{err}");
}

/// Whether a process's command line names `path`.
fn any_process_names(path: &std::path::Path) -> bool {
    let needle = path.to_string_lossy().into_owned();
    std::fs::read_dir("/proc").is_ok_and(|d| {
        d.flatten().any(|e| {
            std::fs::read(e.path().join("cmdline"))
                .is_ok_and(|c| String::from_utf8_lossy(&c).contains(&needle))
        })
    })
}

#[test]
fn a_killed_benchs_scratch_folder_goes_with_the_next_clean_and_nothing_else_does() {
    use std::time::{Duration, Instant};
    let sb = Sandbox::new("benchk");
    let tmp = sb.out("tmp");
    std::fs::create_dir_all(&tmp).unwrap();
    // named like scratch folders, but not provably a benchmark's: one without a lock file (an
    // older version's, or anybody's), and a link
    let foreign = tmp.join("formation-bench-1-0");
    std::fs::create_dir(&foreign).unwrap();
    std::fs::write(foreign.join("keep"), "not the bench's").unwrap();
    let link = tmp.join("formation-bench-2-0");
    std::os::unix::fs::symlink(&foreign, &link).unwrap();
    // a lock file that is a FIFO: opening it to read would wait for a writer for ever
    let fifo = tmp.join("formation-bench-3-0");
    std::fs::create_dir(&fifo).unwrap();
    nix::unistd::mkfifo(
        &fifo.join(".formation-bench.lock"),
        nix::sys::stat::Mode::S_IRWXU,
    )
    .unwrap();
    let mut bench = short_bench(&sb);
    bench.env("TMPDIR", &tmp).arg("--json");
    let bench = sb.spawn("bench", bench);
    let scratch = tmp.join(format!("formation-bench-{}-0", bench.pid()));
    let end = Instant::now() + Duration::from_secs(60);
    while !scratch.exists() {
        assert!(
            Instant::now() < end,
            "no scratch folder {}",
            scratch.display()
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    let clean = |dry: bool| {
        let mut c = sb.formation();
        c.env("TMPDIR", &tmp).arg("clean");
        if dry {
            c.arg("--dry-run");
        }
        let o = sb
            .spawn(if dry { "clean-dry" } else { "clean" }, c)
            .wait(Duration::from_secs(60), "formation clean")
            .output();
        assert_success(&o, "formation clean");
        String::from_utf8_lossy(&o.stdout).into_owned() + &String::from_utf8_lossy(&o.stderr)
    };
    // a live bench's folder stays
    let said = clean(false);
    assert!(
        scratch.exists() && !said.contains("formation-bench"),
        "{said}"
    );
    let pid = nix::unistd::Pid::from_raw(bench.pid() as i32);
    nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGKILL).unwrap();
    let ended = bench.wait(Duration::from_secs(10), "the killed bench");
    assert!(!ended.status.success());
    // its `formation run` of the moment dies with it
    let gone = Instant::now() + Duration::from_secs(5);
    while any_process_names(&scratch) {
        assert!(
            Instant::now() < gone,
            "a run in {} outlived its bench",
            scratch.display()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(scratch.exists(), "a killed bench leaves its scratch folder");
    let said = clean(true);
    assert!(
        said.contains(&format!("would remove {}", scratch.display())) && scratch.exists(),
        "{said}"
    );
    let said = clean(false);
    assert!(
        said.contains(&format!(
            "removed {}, left by a killed benchmark",
            scratch.display()
        )),
        "{said}"
    );
    assert!(!scratch.exists(), "{said}");
    assert!(
        foreign.join("keep").exists() && link.symlink_metadata().is_ok(),
        "{said}"
    );
    assert!(fifo.join(".formation-bench.lock").exists(), "{said}");
    for other in [
        "formation-bench-1-0",
        "formation-bench-2-0",
        "formation-bench-3-0",
    ] {
        assert!(!said.contains(other), "{said}");
    }
}

#[test]
fn every_wait_strategy_gives_the_same_bits() {
    let sb = Sandbox::new("waits");
    let inproc = sb.run("inproc", &["obstacles", "--mode", "inproc"]);
    for wait in ["block", "spin", "hybrid"] {
        let d = sb.run(wait, &["obstacles", "--wait", wait]);
        formation_tests::assert_same_run(&d, &inproc);
    }
}
