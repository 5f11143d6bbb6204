//! The Python client (`clients/python`, package `formation-client`) against live runs: its
//! layouts against ipc-types' table, `tail` bit-exact against trajectory.csv with nothing
//! missed at real time, misses counted when it polls too slowly, `watch --png`, and the
//! Python follower in RF2's place against the all-Rust run (also killed and replaced).
//! `bash .ci/run` installs the package and its dependencies (iceoryx2 0.10.0, matplotlib);
//! these tests run the working tree's copy (PYTHONPATH), with the installed dependencies.

use formation_tests::{assert_success, bin_dir, repo, Sandbox, Started, HANG};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

fn client_dir() -> PathBuf {
    repo().join("clients/python")
}

fn python() -> Command {
    let probe = Command::new("python3")
        .args(["-c", "import iceoryx2, matplotlib"])
        .output();
    assert!(
        probe.is_ok_and(|o| o.status.success()),
        "python3 with iceoryx2 0.10.0 and matplotlib is needed: \
         `python3 -m pip install './clients/python[watch]'` (bash .ci/run does)"
    );
    let mut c = Command::new("python3");
    c.current_dir(repo()).env("PYTHONPATH", client_dir());
    c
}

/// `python3 -m formation_client <args>` against the sandbox's runtime folder.
fn client(sb: &Sandbox, args: &[&str]) -> Command {
    let mut c = python();
    c.args(["-m", "formation_client"])
        .args(args)
        .arg("--runtime-dir")
        .arg(&sb.runtime)
        .arg("--formation")
        .arg(bin_dir().join("formation"));
    c
}

/// `formation run <scenario> --quiet --out <out/name> <args>`, started.
fn start_run(sb: &Sandbox, scenario: &Path, name: &str, args: &[&str]) -> Started {
    let mut c = sb.formation();
    c.arg("run")
        .arg(scenario)
        .args(args)
        .args(["--quiet", "--out"])
        .arg(sb.out(name));
    sb.spawn(&format!("run-{name}"), c)
}

/// The circle, `seconds` long, written into the sandbox (with `extra` appended to RF2's table).
fn circle(sb: &Sandbox, seconds: f64, rf2_extra: &str) -> PathBuf {
    let text = std::fs::read_to_string(repo().join("configs/circle.toml")).unwrap();
    assert!(text.contains("duration = 126.0"));
    let mut text = text.replacen("duration = 126.0", &format!("duration = {seconds:?}"), 1);
    if !rf2_extra.is_empty() {
        // RF2's table is the file's last
        text = format!("{}\n{rf2_extra}\n", text.trim_end());
    }
    let path = sb.out.join(format!("circle-{seconds}.toml"));
    std::fs::write(&path, text).unwrap();
    path
}

/// x, y, θ, ω_R, ω_L by (tick, robot) of a CSV with trajectory.csv's first columns.
fn states(csv: &str) -> HashMap<(u64, String), [f64; 5]> {
    let mut lines = csv.lines();
    let header = lines.next().unwrap_or_default();
    assert!(
        header.starts_with("tick,t,robot,x,y,theta,omega_r,omega_l"),
        "header {header:?}"
    );
    let mut out = HashMap::new();
    for line in lines {
        let f: Vec<&str> = line.split(',').collect();
        let v = |i: usize| -> f64 {
            f[i].parse()
                .unwrap_or_else(|e| panic!("{line:?}: column {i}: {e}"))
        };
        let key = (f[0].parse().unwrap(), f[2].to_string());
        let row = [v(3), v(4), v(5), v(6), v(7)];
        assert!(out.insert(key, row).is_none(), "row twice: {line}");
    }
    out
}

#[test]
fn python_layouts_match_the_ipc_types_table() {
    let mut c = python();
    c.arg(client_dir().join("tests/test_layout.py"))
        .arg(bin_dir().join("formation"));
    assert_success(&c.output().unwrap(), "test_layout.py");
}

#[test]
fn a_watcher_counts_what_it_lost_against_what_it_was_owed() {
    let mut c = python();
    c.arg(client_dir().join("tests/test_counting.py"));
    assert_success(&c.output().unwrap(), "test_counting.py");
}

#[test]
fn the_package_installs_with_pip_and_its_copy_checks_out() {
    let sb = Sandbox::new("pypip");
    let target = sb.out("site");
    python(); // says what is missing if python3 lacks the client's dependencies
              // pip builds it as .ci/run does (setuptools from PyPI, in pip's isolated build environment)
    let mut pip = Command::new("python3");
    pip.args([
        "-m",
        "pip",
        "install",
        "--quiet",
        "--disable-pip-version-check",
    ])
    .args(["--no-deps", "--target"])
    .arg(&target)
    .arg(client_dir());
    assert_success(&pip.output().unwrap(), "pip install ./clients/python");
    // the installed copy, not the working tree's
    let mut c = Command::new("python3");
    c.current_dir(&sb.out)
        .env("PYTHONPATH", &target)
        .arg(client_dir().join("tests/test_layout.py"))
        .arg(bin_dir().join("formation"));
    assert_success(
        &c.output().unwrap(),
        "test_layout.py on the installed package",
    );
}

#[test]
fn tail_at_real_time_gets_every_state_bit_exact() {
    let sb = Sandbox::new("pytail");
    let scenario = circle(&sb, 6.0, "");
    // the client waits for the run, and attaches before its first tick
    let tail = sb.spawn("tail", client(&sb, &["tail", "--wait", "300"]));
    std::thread::sleep(Duration::from_millis(300));
    let run = start_run(&sb, &scenario, "run", &["--realtime", "1"]);
    let o = run.wait(HANG, "formation run");
    assert_success(&o.output(), "formation run --realtime 1");
    let t = tail.wait(HANG, "tail");
    assert_success(&t.output(), "formation_client tail");
    let report = &t.stderr;
    eprintln!("{report}");
    assert!(report.contains("missed 0,"), "{report}");
    let got = states(&t.stdout);
    let want = states(&std::fs::read_to_string(sb.out("run").join("trajectory.csv")).unwrap());
    assert_eq!(want.len(), 600 * 5);
    assert_eq!(got.len(), want.len(), "tail has {} rows", got.len());
    for (key, w) in &want {
        let g = got.get(key).unwrap_or_else(|| panic!("tail lacks {key:?}"));
        for (a, b) in g.iter().zip(w) {
            assert_eq!(a.to_bits(), b.to_bits(), "{key:?}: {g:?} vs {w:?}");
        }
    }
}

#[test]
fn tail_attached_while_the_run_goes_gets_it_from_the_services_history() {
    let sb = Sandbox::new("pylate");
    let scenario = circle(&sb, 4.0, "");
    // paced at a quarter of real time: the services keep 2.5 s of ticks (256), 10 s of wall
    // time here, so the client attaches within them even when starting Python takes seconds
    // on a busy machine (at --realtime 1 it once came 2.9 s late)
    let run = start_run(&sb, &scenario, "run", &["--realtime", "0.25"]);
    // half a second into the run, its services still hold every tick
    sb.wait_for_tick(50, HANG);
    let tail = sb.spawn("tail", client(&sb, &["tail", "--wait", "300"]));
    assert_success(&run.wait(HANG, "formation run").output(), "formation run");
    let t = tail.wait(HANG, "tail");
    assert_success(&t.output(), "formation_client tail");
    let got = states(&t.stdout);
    let want = states(&std::fs::read_to_string(sb.out("run").join("trajectory.csv")).unwrap());
    let first = got.keys().map(|(tick, _)| *tick).min();
    assert_eq!(
        first,
        Some(0),
        "tail began at tick {first:?}:\n{}",
        t.stderr
    );
    assert_eq!(
        got.len(),
        want.len(),
        "tail has {} rows:\n{}",
        got.len(),
        t.stderr
    );
    for (key, w) in &want {
        let g = got.get(key).unwrap_or_else(|| panic!("tail lacks {key:?}"));
        for (a, b) in g.iter().zip(w) {
            assert_eq!(a.to_bits(), b.to_bits(), "{key:?}: {g:?} vs {w:?}");
        }
    }
}

#[test]
fn tail_polling_too_slowly_says_what_it_missed() {
    let sb = Sandbox::new("pymiss");
    let scenario = circle(&sb, 6.0, "");
    // a poll every 1.5 s at 4× real time: 600 ticks go by, the buffer holds 250
    let tail = sb.spawn(
        "tail",
        client(&sb, &["tail", "--wait", "300", "--poll", "1.5"]),
    );
    std::thread::sleep(Duration::from_millis(300));
    let run = start_run(&sb, &scenario, "run", &["--realtime", "4"]);
    assert_success(&run.wait(HANG, "formation run").output(), "formation run");
    let t = tail.wait(HANG, "tail");
    let report = &t.stderr;
    eprintln!("{report}");
    assert_eq!(
        t.status.code(),
        Some(2),
        "tail should fail on a loss: {report}"
    );
    let rows = states(&t.stdout).len();
    let missed: usize = report
        .split("missed ")
        .nth(1)
        .and_then(|s| s.split(',').next())
        .and_then(|n| n.trim().parse().ok())
        .unwrap_or_else(|| panic!("no count of misses in {report}"));
    assert!(missed > 0 && rows < 3000, "{rows} rows, {missed} missed");
    // on a busy machine Python may attach after the run began (it then says from which tick
    // every service owed it): what came before that is neither printed nor a loss
    let owed_from: usize = report
        .split("(first tick ")
        .nth(1)
        .and_then(|s| s.split(')').next())
        .map(|n| n.parse().unwrap_or_else(|e| panic!("{n:?}: {e}")))
        .unwrap_or(0);
    assert!(owed_from < 600, "{report}");
    assert_eq!(
        rows + missed,
        5 * (600 - owed_from),
        "every state is either printed or counted as missed"
    );
}

#[test]
fn watch_writes_png_frames() {
    let sb = Sandbox::new("pywatch");
    let scenario = circle(&sb, 3.0, "");
    let frames = sb.out("frames");
    let watch = sb.spawn(
        "watch",
        client(
            &sb,
            &[
                "watch",
                "--wait",
                "300",
                "--every",
                "0.2",
                "--png",
                frames.to_str().unwrap(),
            ],
        ),
    );
    std::thread::sleep(Duration::from_millis(300));
    // 3 s of real time: matplotlib's import alone can take a second of a busy machine (at ×2
    // the watch once attached with time for one frame)
    let run = start_run(&sb, &scenario, "run", &["--realtime", "1"]);
    assert_success(&run.wait(HANG, "formation run").output(), "formation run");
    let w = watch.wait(HANG, "watch");
    assert_success(&w.output(), "formation_client watch --png");
    let pngs: Vec<PathBuf> = std::fs::read_dir(&frames)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "png"))
        .collect();
    assert!(pngs.len() >= 2, "{} frames", pngs.len());
    for p in &pngs {
        let b = std::fs::read(p).unwrap();
        assert_eq!(&b[..8], b"\x89PNG\r\n\x1a\n", "{} is no PNG", p.display());
    }
}

/// `watch` where matplotlib is missing (the `[watch]` extra not installed) says what to
/// install, not a traceback.
#[test]
fn watch_without_matplotlib_says_what_to_install() {
    let sb = Sandbox::new("pynompl");
    // a matplotlib that cannot be imported, ahead of the real one
    let shadow = sb.out("shadow");
    std::fs::create_dir_all(shadow.join("matplotlib")).unwrap();
    std::fs::write(
        shadow.join("matplotlib/__init__.py"),
        "raise ImportError('no matplotlib here')\n",
    )
    .unwrap();
    let mut c = client(&sb, &["watch", "--png", sb.out("frames").to_str().unwrap()]);
    c.env(
        "PYTHONPATH",
        format!("{}:{}", shadow.display(), client_dir().display()),
    );
    let o = c.output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("matplotlib") && err.contains("[watch]") && !err.contains("Traceback"),
        "{err}"
    );
}

/// `tail` into a reader that goes away (`| head`) ends quietly, and `watch --png` at a path
/// that cannot be a folder says so: no tracebacks.
#[test]
fn the_client_ends_quietly_when_its_reader_goes_and_refuses_a_bad_png_folder() {
    let sb = Sandbox::new("pypipe");
    let scenario = circle(&sb, 3.0, "");
    let run = start_run(&sb, &scenario, "run", &["--realtime", "2"]);
    let mut c = client(&sb, &["tail", "--wait", "300"]);
    c.stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped());
    let mut tail = c.spawn().unwrap();
    {
        use std::io::{BufRead, BufReader};
        let mut lines = BufReader::new(tail.stdout.take().unwrap()).lines();
        for _ in 0..3 {
            lines.next();
        }
        // the reader goes
    }
    let o = tail.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!err.contains("Traceback"), "{err}");
    assert_success(&run.wait(HANG, "formation run").output(), "formation run");
    let file = sb.out("not-a-folder");
    std::fs::write(&file, "x").unwrap();
    let o = client(&sb, &["watch", "--png", file.to_str().unwrap()])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("--png") && !err.contains("Traceback"), "{err}");
}

/// `tail` against a runtime folder `formation` refuses passes on formation's reason.
#[test]
fn tail_says_why_formation_refused_the_runtime_folder() {
    use std::os::unix::fs::PermissionsExt;
    let sb = Sandbox::new("pyrefuse");
    let open = sb.out("open-rt");
    std::fs::create_dir_all(&open).unwrap();
    std::fs::set_permissions(&open, std::fs::Permissions::from_mode(0o777)).unwrap();
    let mut c = python();
    c.args(["-m", "formation_client", "tail", "--runtime-dir"])
        .arg(&open)
        .arg("--formation")
        .arg(bin_dir().join("formation"));
    let o = c.output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("ps --json` failed") && err.contains("runtime folder"),
        "{err}"
    );
}

/// The largest |Δx|, |Δy| between the robots of two trajectories with the same rows.
fn max_deviation(a: &Path, b: &Path) -> f64 {
    let ta = states(&std::fs::read_to_string(a.join("trajectory.csv")).unwrap());
    let tb = states(&std::fs::read_to_string(b.join("trajectory.csv")).unwrap());
    assert_eq!(ta.len(), tb.len());
    ta.iter()
        .map(|(k, x)| {
            let y = tb.get(k).unwrap_or_else(|| panic!("{k:?} missing"));
            (x[0] - y[0]).abs().max((x[1] - y[1]).abs())
        })
        .fold(0.0, f64::max)
}

/// Waits until a run of the sandbox asks for a program to play `name`.
fn wait_for_call(sb: &Sandbox, name: &str) {
    let end = std::time::Instant::now() + HANG;
    while std::time::Instant::now() < end {
        if sb
            .runs()
            .iter()
            .any(|r| r.path.join(format!("external-{name}.wanted")).exists())
        {
            return;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    panic!("no run asked for {name} within 30 s");
}

fn follower_py(sb: &Sandbox) -> Command {
    let mut c = python();
    c.arg(client_dir().join("examples/follower.py"))
        .arg("RF2")
        .arg("--runtime-dir")
        .arg(&sb.runtime)
        .arg("--formation")
        .arg(bin_dir().join("formation"));
    c
}

#[test]
fn python_rf2_agrees_with_the_rust_run() {
    let sb = Sandbox::new("pyrf2");
    let scenario = circle(&sb, 20.0, "");
    let rust = sb.run("rust", &[scenario.to_str().unwrap()]);
    let run = start_run(&sb, &scenario, "python", &["--external", "RF2"]);
    // while the run waits for RF2: the client's view from ps --json and from the folder agree
    wait_for_call(&sb, "RF2");
    let mut check = python();
    check
        .arg(client_dir().join("tests/test_runs.py"))
        .arg(&sb.runtime)
        .arg(bin_dir().join("formation"));
    assert_success(&check.output().unwrap(), "test_runs.py");
    let rf2 = sb.spawn("rf2", follower_py(&sb));
    let f = rf2.wait(HANG, "follower.py");
    assert_success(&f.output(), "follower.py RF2");
    assert_success(
        &run.wait(HANG, "formation run --external RF2").output(),
        "formation run --external RF2",
    );
    let dev = max_deviation(&rust, &sb.out("python"));
    eprintln!("Python RF2 vs Rust: max |Δx|, |Δy| over 2000 ticks of every robot = {dev:e} m");
    assert!(
        dev <= 1e-9,
        "the Python follower is {dev:e} m off the Rust one"
    );
}

#[test]
fn a_dead_python_rf2_is_waited_for_and_replaced() {
    let sb = Sandbox::new("pyrf2k");
    // the observer on, so its state goes through the snapshot too
    let scenario = circle(&sb, 6.0, "dob = true");
    let rust = sb.run("rust", &[scenario.to_str().unwrap()]);
    let run = start_run(
        &sb,
        &scenario,
        "python",
        &["--external", "RF2", "--realtime", "2"],
    );
    let first = sb.spawn("rf2-first", follower_py(&sb));
    sb.wait_for_tick(150, HANG);
    drop(first); // SIGKILL
    std::thread::sleep(Duration::from_millis(300));
    let second = sb.spawn("rf2-second", follower_py(&sb));
    let f = second.wait(HANG, "the second follower.py");
    assert_success(&f.output(), "follower.py RF2 (the second)");
    let said = &f.stderr;
    let from: u64 = said
        .split("from tick ")
        .nth(1)
        .and_then(|s| s.split_whitespace().next())
        .and_then(|t| t.parse().ok())
        .unwrap_or_else(|| panic!("{said}"));
    assert!(from > 100, "the successor resumed at tick {from}");
    assert_success(
        &run.wait(HANG, "formation run --external RF2").output(),
        "formation run --external RF2",
    );
    let dev = max_deviation(&rust, &sb.out("python"));
    eprintln!("Python RF2 killed and replaced at tick {from}: max deviation {dev:e} m");
    assert!(dev <= 1e-9, "{dev:e} m off the Rust run");
    let summary = formation_tests::summary(&sb.out("python"));
    let faults = summary["runtime"]["faults"].as_array().unwrap();
    assert_eq!(faults.len(), 1, "{faults:?}");
    assert_eq!(faults[0]["participant"], "RF2");
    assert_eq!(faults[0]["outcome"], "recovered");
}

/// `formation replay <recording> --participant RF2 --external`, started.
fn start_replay(sb: &Sandbox, recording: &Path, name: &str) -> Started {
    let mut c = sb.formation();
    c.arg("replay")
        .arg(recording)
        .args(["--participant", "RF2", "--external", "--give-up", "60"]);
    sb.spawn(&format!("replay-{name}"), c)
}

/// tests/py/changed_follower.py RF2 with `args` (`--kp-times 1.5`, `--die-at 50`).
fn changed_follower_py(sb: &Sandbox, args: &[&str]) -> Command {
    let mut c = python();
    c.arg(repo().join("tests/py/changed_follower.py"))
        .arg("RF2")
        .args(args)
        .arg("--runtime-dir")
        .arg(&sb.runtime)
        .arg("--formation")
        .arg(bin_dir().join("formation"));
    c
}

#[test]
fn the_python_rf2_replays_against_a_recording_in_place_of_the_rust_one() {
    let sb = Sandbox::new("pyreplay");
    let scenario = circle(&sb, 10.0, "dob = true");
    let rec = sb.out("run.mcap");
    sb.run(
        "recorded",
        &[
            scenario.to_str().unwrap(),
            "--record",
            rec.to_str().unwrap(),
        ],
    );
    // the Python follower, unchanged: every command it sends is the recorded one to the bit
    let replay = start_replay(&sb, &rec, "same");
    wait_for_call(&sb, "RF2");
    let rf2 = sb.spawn("rf2-same", follower_py(&sb));
    let ended = replay.wait(HANG, "formation replay --external");
    assert_success(&ended.output(), "formation replay --external");
    assert!(
        ended
            .stdout
            .contains("identical over 1000 ticks: RF2 published 1000 messages"),
        "{}",
        ended.stdout
    );
    assert_success(&rf2.wait(HANG, "follower.py").output(), "follower.py RF2");
    // with another kp it parts, and the replay says where
    let replay = start_replay(&sb, &rec, "kp");
    wait_for_call(&sb, "RF2");
    let rf2 = sb.spawn("rf2-kp", changed_follower_py(&sb, &["--kp-times", "1.5"]));
    let ended = replay.wait(HANG, "formation replay --external (kp)");
    assert_eq!(
        ended.status.code(),
        Some(1),
        "{}{}",
        ended.stdout,
        ended.stderr
    );
    assert!(
        ended
            .stdout
            .contains("RF2 parts from the recording at tick")
            && ended.stdout.contains("on command/RF2"),
        "{}",
        ended.stdout
    );
    drop(rf2);
    // a program that dies: the replay says so at once, not after --give-up
    let replay = start_replay(&sb, &rec, "dead");
    wait_for_call(&sb, "RF2");
    let started = std::time::Instant::now();
    let rf2 = sb.spawn("rf2-dead", changed_follower_py(&sb, &["--die-at", "50"]));
    let ended = replay.wait(HANG, "formation replay --external (dead)");
    assert_eq!(ended.status.code(), Some(2), "{}", ended.stderr);
    assert!(
        ended
            .stderr
            .contains("RF2's program died before it acked tick 50"),
        "{}",
        ended.stderr
    );
    assert!(started.elapsed() < Duration::from_secs(30));
    drop(rf2);
    // each replay's run is gone with it
    assert!(sb.runs().is_empty(), "{:?}", sb.runs().len());
}
