//! A fault-injection tool must be the most trustworthy process on the machine: it touches
//! nothing it cannot prove is its own, loses no run, and answers every input clearly. Each
//! test here reproduces a way an earlier build failed (issue #10).

use formation_tests::{
    assert_same_run, assert_success, bin_dir, repo, scenario_variant, summary, wait_timeout,
    Sandbox, HANG,
};
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// A process nobody should signal, killed when the test ends however it ends.
struct Bystander(std::process::Child);

impl Bystander {
    fn new() -> Self {
        Self(Command::new("sleep").arg("600").spawn().unwrap())
    }
    fn pid(&self) -> u32 {
        self.0.id()
    }
    fn alive(&mut self) -> bool {
        self.0.try_wait().unwrap().is_none()
    }
}

impl Drop for Bystander {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// A dead run in the sandbox whose run.json lists `pid` as its world (programs named as the
/// process's own, as an old run.json did): what a planted or stale run folder looks like.
fn plant_dead_run(sb: &Sandbox, pid: u32) -> String {
    let run = "00000000deadbeef";
    let dir = sb.runtime.join(run);
    std::fs::create_dir_all(&dir).unwrap();
    let info = serde_json::json!({
        "run": run, "scenario": "circle", "pid": 1, "started_unix_s": 0,
        "participants": [
            {"name": "world", "program": "sleep", "robot": null, "pid": pid,
             "start_ticks": 0, "exe": "/usr/bin/sleep"}
        ]
    });
    std::fs::write(dir.join("run.json"), info.to_string()).unwrap();
    run.to_string()
}

#[test]
fn clean_and_fault_never_signal_a_process_they_cannot_prove_is_a_participant() {
    let sb = Sandbox::new("hpid");
    let mut bystander = Bystander::new();
    let run = plant_dead_run(&sb, bystander.pid());
    // a fault against a run whose orchestrator is gone (its recorded pid reused by another)
    let o = sb
        .formation()
        .args(["fault", &run, "kill", "world"])
        .output()
        .unwrap();
    assert!(!o.status.success(), "fault on a dead run succeeded");
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("not live"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(
        bystander.alive(),
        "formation fault killed an unrelated process"
    );
    let o = sb.formation().arg("clean").output().unwrap();
    assert_success(&o, "formation clean");
    assert!(
        bystander.alive(),
        "formation clean killed an unrelated process"
    );
    assert!(
        !sb.runtime.join(&run).exists(),
        "the dead run was not removed"
    );
}

/// A run folder planted by the same user to look live (its lock held, run.json naming
/// /usr/bin/sleep as its world): `formation fault` asks the run's orchestrator through its
/// control socket, and signals nothing itself, so the planted process lives.
#[test]
fn fault_never_signals_a_process_a_planted_live_run_names() {
    let sb = Sandbox::new("hplant");
    let mut bystander = Bystander::new();
    let run = plant_dead_run(&sb, bystander.pid());
    let lock = std::fs::File::create(sb.runtime.join(&run).join("lock")).unwrap();
    let _held = nix::fcntl::Flock::lock(lock, nix::fcntl::FlockArg::LockExclusiveNonblock)
        .map_err(|(_, e)| e)
        .unwrap();
    let o = sb
        .formation()
        .args(["fault", &run, "kill", "world"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "fault on a planted run succeeded");
    assert!(err.contains("no control socket"), "{err}");
    assert!(
        bystander.alive(),
        "formation fault killed the planted process"
    );
}

#[test]
fn a_runtime_folder_that_is_not_private_is_refused() {
    let sb = Sandbox::new("hown");
    let short = scenario_variant(&sb.out, "circle", "duration = 126.0", "duration = 0.2");
    let check = |what: &str, says: &str| {
        for args in [
            vec!["run", short.to_str().unwrap(), "--quiet"],
            vec!["ps"],
            vec!["clean"],
        ] {
            let o = sb.formation().args(&args).output().unwrap();
            let err = String::from_utf8_lossy(&o.stderr);
            assert!(!o.status.success(), "{what}: {args:?} succeeded");
            assert!(
                err.contains("runtime folder") && err.contains(says),
                "{what}: {args:?}: {err}"
            );
        }
    };
    std::fs::set_permissions(&sb.runtime, std::fs::Permissions::from_mode(0o777)).unwrap();
    check("world-writable", "lets others write");
    std::fs::set_permissions(&sb.runtime, std::fs::Permissions::from_mode(0o700)).unwrap();
    let me = nix::unistd::geteuid();
    if me.is_root() {
        nix::unistd::chown(&sb.runtime, Some(nix::unistd::Uid::from_raw(65534)), None).unwrap();
        check("another user's", "belongs to user 65534");
        nix::unistd::chown(&sb.runtime, Some(me), None).unwrap();
    }
    // a symbolic link to a folder of ours is refused too: it could point anywhere
    let link = sb.out.join("rt-link");
    std::os::unix::fs::symlink(&sb.runtime, &link).unwrap();
    let o = sb
        .formation()
        .env("FORMATION_RUNTIME_DIR", &link)
        .args(["run", short.to_str().unwrap(), "--quiet"])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("symbolic link"));
    // a path too long for iceoryx2's socket paths is refused before anything starts
    let long = PathBuf::from("/tmp").join("x".repeat(40));
    let o = sb
        .formation()
        .env("FORMATION_RUNTIME_DIR", &long)
        .args(["run", short.to_str().unwrap(), "--quiet"])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("at most 30"));
    assert!(!long.exists(), "the too-long folder was made anyway");
}

/// A short folder in the temporary folder, removed however the test ends.
struct ShortDir(PathBuf);
impl ShortDir {
    fn new(tag: &str) -> Self {
        let d = PathBuf::from(format!("/tmp/f{tag}{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        Self(d)
    }
}
impl Drop for ShortDir {
    fn drop(&mut self) {
        for r in formation_runtime::run_dir::list_runs(&self.0.join("formation")) {
            let _ = r.remove();
        }
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

#[test]
fn the_default_runtime_folder_is_private_to_the_user() {
    let sb = Sandbox::new("hdef");
    let short = scenario_variant(&sb.out, "circle", "duration = 126.0", "duration = 0.2");
    let xdg = ShortDir::new("x");
    let tmp = ShortDir::new("t");
    let run = |envs: &[(&str, &Path)]| {
        let mut c = Command::new(bin_dir().join("formation"));
        c.current_dir(repo())
            .env_remove("FORMATION_RUNTIME_DIR")
            .env_remove("XDG_RUNTIME_DIR")
            .env("FORMATION_BIN_DIR", bin_dir())
            .args(["run", short.to_str().unwrap(), "--quiet", "--out"])
            .arg(sb.out("run"));
        for (k, v) in envs {
            c.env(k, v);
        }
        assert_success(&c.output().unwrap(), "formation run");
    };
    run(&[("XDG_RUNTIME_DIR", &xdg.0)]);
    let mode = |p: &Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
    assert_eq!(mode(&xdg.0.join("formation")), 0o700);
    run(&[("TMPDIR", &tmp.0)]);
    let uid = nix::unistd::geteuid();
    assert_eq!(mode(&tmp.0.join(format!("formation-{uid}"))), 0o700);
    // without $TMPDIR: in /dev/shm, where that is in memory (the folder is removed after only
    // if this test made it and it is empty again)
    let shm = Path::new("/dev/shm");
    let tmpfs = nix::sys::statfs::statfs(shm)
        .is_ok_and(|s| s.filesystem_type() == nix::sys::statfs::TMPFS_MAGIC);
    if tmpfs {
        let own = shm.join(format!("formation-{uid}"));
        let made = !own.exists();
        let mut c = Command::new(bin_dir().join("formation"));
        c.current_dir(repo())
            .env_remove("FORMATION_RUNTIME_DIR")
            .env_remove("XDG_RUNTIME_DIR")
            .env_remove("TMPDIR")
            .env("FORMATION_BIN_DIR", bin_dir())
            .args(["run", short.to_str().unwrap(), "--quiet", "--out"])
            .arg(sb.out("shm"));
        let o = c.output().unwrap();
        let mode = own.exists().then(|| mode(&own));
        if made {
            let _ = std::fs::remove_dir(&own);
        }
        assert_success(&o, "formation run without $TMPDIR");
        assert_eq!(mode, Some(0o700), "no private runtime folder in /dev/shm");
    }
}

#[test]
fn clean_while_runs_start_touches_none_of_them() {
    let sb = Sandbox::new("hrace");
    let short = scenario_variant(&sb.out, "circle", "duration = 126.0", "duration = 1.0");
    let short = short.to_str().unwrap();
    let mut runs: Vec<_> = (0..3)
        .map(|i| {
            sb.formation()
                .args(["run", short, "--quiet", "--out"])
                .arg(sb.out(&format!("r{i}")))
                .stderr(Stdio::piped())
                .spawn()
                .unwrap()
        })
        .collect();
    // clean as fast as it goes while they start, run and end (at least 6 times however busy
    // the machine is, and until every run has ended)
    let start = Instant::now();
    let mut cleans = 0;
    let running = |runs: &mut Vec<std::process::Child>| {
        runs.iter_mut()
            .any(|r| r.try_wait().is_ok_and(|s| s.is_none()))
    };
    while (cleans < 6 || running(&mut runs)) && start.elapsed() < HANG {
        assert_success(&sb.formation().arg("clean").output().unwrap(), "clean");
        cleans += 1;
    }
    assert!(cleans >= 6, "only {cleans} cleans");
    let reference = sb.run("inproc", &[short, "--mode", "inproc"]);
    for (i, r) in runs.into_iter().enumerate() {
        assert_success(
            &r.wait_with_output().unwrap(),
            &format!("run {i} beside clean"),
        );
        assert_same_run(&sb.out(&format!("r{i}")), &reference);
    }
}

/// kill, stop and delay of every role at tick 0, 1, the middle and the last tick: the run's
/// bytes are those of a run without faults, and every fault says what came of it.
#[test]
fn every_fault_of_every_role_at_every_tick_changes_no_byte() {
    let sb = Sandbox::new("hevery");
    let short = scenario_variant(&sb.out, "obstacles", "duration = 126.0", "duration = 2.0");
    let short = short.to_str().unwrap();
    let clean = sb.run("clean", &[short, "--mode", "inproc"]);
    let roles = ["clock", "world", "RL", "RV1", "RV2", "RF1", "RF2"];
    for kind in ["kill", "stop", "delay"] {
        for tick in [0, 1, 100, 199] {
            let faults: Vec<String> = roles
                .iter()
                .map(|r| match kind {
                    "kill" => format!("kill:{r}@{tick}"),
                    "stop" => format!("stop:{r}@{tick}+0.1s"),
                    _ => format!("delay:{r}@{tick}+0.05s=3ms"),
                })
                .collect();
            let mut args = vec![short];
            for f in &faults {
                args.extend(["--fault", f.as_str()]);
            }
            let name = format!("{kind}{tick}");
            let d = sb.run(&name, &args);
            assert_same_run(&d, &clean);
            let records = summary(&d)["runtime"]["faults"].as_array().unwrap().clone();
            assert_eq!(records.len(), roles.len(), "{name}: {records:?}");
            let expect = match kind {
                "kill" => ["recovered", "finished_before_it"].as_slice(),
                "stop" => ["continued", "finished_before_it"].as_slice(),
                _ => ["delayed"].as_slice(),
            };
            for r in &records {
                assert!(
                    expect.contains(&r["outcome"].as_str().unwrap()),
                    "{name}: {r}"
                );
            }
            assert!(sb.runs().is_empty(), "{name} left its run folder");
        }
    }
}

fn fails_before_starting(sb: &Sandbox, args: &[&str], says: &str) {
    let start = Instant::now();
    let mut child = sb
        .formation()
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let status = wait_timeout(&mut child, HANG)
        .unwrap_or_else(|| panic!("{args:?} did not answer within {HANG:?}"));
    let mut err = String::new();
    use std::io::Read;
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut err)
        .unwrap();
    assert!(!status.success(), "{args:?} succeeded");
    assert!(
        err.contains(says) && !err.contains("panicked"),
        "{args:?}: {err}"
    );
    // refused before anything started (how fast is not a test's business on a busy machine)
    let _ = start;
    assert!(sb.runs().is_empty(), "{args:?} started a run");
}

#[test]
fn faults_and_limits_are_checked_before_anything_starts() {
    let sb = Sandbox::new("hlim");
    let short = scenario_variant(&sb.out, "circle", "duration = 126.0", "duration = 2.0");
    let short = short.to_str().unwrap();
    for (args, says) in [
        (vec![short, "--fault", "kill:RF9@1s"], "has no RF9"),
        (vec![short, "--fault", "stop:RL@1s+1e20s"], "at most 3600"),
        (vec![short, "--fault", "kill:RL@5s"], "ticks are 0 to 199"),
        (vec![short, "--policy", "RF9=hold"], "no participant"),
        (vec![short, "--followers", "100000"], "1 to 100 followers"),
        (vec![short, "--followers", "101"], "1 to 100 followers"),
        (vec![short, "--give-up", "0"], "--give-up"),
        (
            vec![short, "--spin-budget-us", "18446744073709551615"],
            "--spin-budget-us",
        ),
    ] {
        let mut a = vec!["run"];
        a.extend(args);
        fails_before_starting(&sb, &a, says);
    }
    // a scenario larger than the limit, one with too many obstacles, one without a tick
    let big = sb.out.join("big.toml");
    let mut text = std::fs::read_to_string(short).unwrap();
    text.push_str(&format!("\n# {}\n", "x".repeat(2 << 20)));
    std::fs::write(&big, text).unwrap();
    fails_before_starting(&sb, &["run", big.to_str().unwrap()], "larger than");
    let many = sb.out.join("many.toml");
    let mut text = std::fs::read_to_string(short).unwrap();
    for i in 0..300 {
        text.push_str(&format!(
            "\n[[obstacles]]\nx = {i}.0\ny = 50.0\nradius = 0.1\n"
        ));
    }
    std::fs::write(&many, text).unwrap();
    fails_before_starting(&sb, &["run", many.to_str().unwrap()], "at most 256");
    let none = scenario_variant(&sb.out, "circle", "duration = 126.0", "duration = 0.004");
    fails_before_starting(&sb, &["run", none.to_str().unwrap()], "no tick");
}

#[test]
fn thirty_two_followers_distributed_match_in_process() {
    let sb = Sandbox::new("h32");
    let short = scenario_variant(&sb.out, "circle", "duration = 126.0", "duration = 3.0");
    let short = short.to_str().unwrap();
    let d = sb.run("d", &[short, "--followers", "32"]);
    let i = sb.run("i", &[short, "--followers", "32", "--mode", "inproc"]);
    assert_same_run(&d, &i);
    assert!(summary(&d)["robots"]["RF32"].is_object());
}

/// The documented maximum, distributed, a few times in a row: `cargo test -p formation-tests
/// --test hardening -- --ignored`.
#[test]
#[ignore]
fn the_maximum_follower_count_completes_distributed() {
    let sb = Sandbox::new("hmax");
    let short = scenario_variant(&sb.out, "circle", "duration = 126.0", "duration = 2.0");
    let short = short.to_str().unwrap();
    let max = formation_tasks::limits::MAX_FOLLOWERS.to_string();
    let i = sb.run("i", &[short, "--followers", &max, "--mode", "inproc"]);
    for n in 0..4 {
        let d = sb.run(&format!("d{n}"), &[short, "--followers", &max]);
        assert_same_run(&d, &i);
    }
}

/// A gain so large it would make the run diverge is refused before anything starts, naming
/// the file, the key and its line, in either mode (a value that stops being finite during a
/// run is refused by the recorder: its unit test, `record::recorder`).
#[test]
fn an_absurd_gain_is_refused_at_load_naming_key_and_line() {
    let sb = Sandbox::new("hnan");
    let huge = scenario_variant(&sb.out, "circle", "kp = 30.0", "kp = 1e300");
    let line = std::fs::read_to_string(&huge)
        .unwrap()
        .lines()
        .position(|l| l.contains("kp = 1e300"))
        .unwrap()
        + 1;
    for mode in ["inproc", "distributed"] {
        let o = sb
            .formation()
            .args([
                "run",
                huge.to_str().unwrap(),
                "--quiet",
                "--mode",
                mode,
                "--out",
            ])
            .arg(sb.out(mode))
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{mode}: an absurd gain ran");
        assert!(
            err.contains(&format!("{}:{line}", huge.display())) && err.contains("kp"),
            "{mode}: {err}"
        );
        assert!(
            !sb.out(mode).exists(),
            "{mode}: a run folder for a refused run"
        );
    }
    assert!(sb.runs().is_empty());
}

/// A run folder of `formation run` whose trajectory holds a NaN.
fn diverged_folder(sb: &Sandbox) -> PathBuf {
    let short = scenario_variant(&sb.out, "circle", "duration = 126.0", "duration = 0.5");
    let run = sb.run("nan", &[short.to_str().unwrap(), "--mode", "inproc"]);
    let csv = std::fs::read_to_string(run.join("trajectory.csv")).unwrap();
    let mut lines: Vec<String> = csv.lines().map(String::from).collect();
    let mut f: Vec<String> = lines[20].split(',').map(String::from).collect();
    f[3] = "NaN".into();
    lines[20] = f.join(",");
    std::fs::write(run.join("trajectory.csv"), lines.join("\n") + "\n").unwrap();
    run
}

#[test]
fn report_refuses_non_finite_data_instead_of_spinning() {
    let sb = Sandbox::new("hrep");
    let run = diverged_folder(&sb);
    let mut child = sb
        .formation()
        .arg("report")
        .arg(&run)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let status = wait_timeout(&mut child, HANG).expect("report answers");
    assert!(!status.success());
    let mut err = String::new();
    use std::io::Read;
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut err)
        .unwrap();
    assert!(
        err.contains("trajectory.csv:21") && err.contains("NaN"),
        "{err}"
    );
}

/// Sends SIGINT `after` the command starts and expects it to stop with 130 within `within`:
/// far less than the work it was given would take, with room for a busy machine.
fn stops_on_ctrl_c(mut c: Command, after: Duration, within: Duration) {
    let mut child = c.stdout(Stdio::null()).spawn().unwrap();
    std::thread::sleep(after);
    kill(Pid::from_raw(child.id() as i32), Signal::SIGINT).unwrap();
    let sent = Instant::now();
    let status = wait_timeout(&mut child, within + HANG).expect("the command ends after Ctrl-C");
    assert_eq!(status.code(), Some(130), "{status}");
    assert!(
        sent.elapsed() < within,
        "stopped {:?} after Ctrl-C",
        sent.elapsed()
    );
}

#[test]
fn results_bench_and_report_stop_promptly_on_ctrl_c() {
    let sb = Sandbox::new("hint");
    // the paper's scenarios a hundred times longer, so the page takes minutes to make
    let configs = sb.out.join("configs");
    std::fs::create_dir_all(&configs).unwrap();
    for e in std::fs::read_dir(repo().join("configs")).unwrap().flatten() {
        let text = std::fs::read_to_string(e.path()).unwrap();
        std::fs::write(
            configs.join(e.file_name()),
            text.replace("duration = 126.0", "duration = 12600.0"),
        )
        .unwrap();
    }
    let page = sb.out("results.md");
    let mut c = sb.formation();
    c.env("FORMATION_CONFIGS", &configs)
        .args(["results", "--out"])
        .arg(&page);
    stops_on_ctrl_c(c, Duration::from_millis(500), Duration::from_secs(60));
    assert!(!page.exists(), "an interrupted results wrote its page");
    let mut c = sb.formation();
    c.args([
        "bench",
        "--ticks",
        "2000000",
        "--followers",
        "1",
        "--wait",
        "block",
    ])
    .args(["--pingpong-rounds", "0"]);
    stops_on_ctrl_c(c, Duration::from_millis(800), Duration::from_secs(60));
    assert!(
        sb.runs().is_empty(),
        "an interrupted bench left a run folder"
    );
    let big = sb.run("big", &["circle", "--followers", "32", "--mode", "inproc"]);
    let mut c = sb.formation();
    c.arg("report").arg(&big);
    stops_on_ctrl_c(c, Duration::from_millis(150), Duration::from_secs(60));
}

#[test]
fn an_interrupted_run_leaves_the_earlier_run_in_its_folder_as_it_was() {
    let sb = Sandbox::new("hlie");
    let out = sb.out("run");
    let short = scenario_variant(&sb.out, "circle", "duration = 126.0", "duration = 1.0");
    let first = sb.run("run", &[short.to_str().unwrap(), "--mode", "inproc"]);
    let before = std::fs::read(first.join("trajectory.csv")).unwrap();
    let before_summary = std::fs::read(first.join("summary.json")).unwrap();
    let (mut child, _) = sb.start_circle("1", "run", 20);
    kill(Pid::from_raw(child.id() as i32), Signal::SIGINT).unwrap();
    let status = wait_timeout(&mut child, HANG).expect("stops");
    assert_eq!(status.code(), Some(130));
    assert_eq!(std::fs::read(out.join("trajectory.csv")).unwrap(), before);
    assert_eq!(
        std::fs::read(out.join("summary.json")).unwrap(),
        before_summary
    );
    let stray: Vec<_> = std::fs::read_dir(&sb.out)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains("partial"))
        .collect();
    assert!(stray.is_empty(), "left {stray:?}");
}

#[test]
fn a_second_run_into_a_folder_being_written_is_refused() {
    let sb = Sandbox::new("htwo");
    let (mut first, _) = sb.start_circle("5", "run", 10);
    let o = sb
        .formation()
        .args(["run", "circle", "--mode", "inproc", "--quiet", "--out"])
        .arg(sb.out("run"))
        .output()
        .unwrap();
    assert!(!o.status.success(), "a second run into the same folder ran");
    assert!(String::from_utf8_lossy(&o.stderr).contains("another `formation run`"));
    kill(Pid::from_raw(first.id() as i32), Signal::SIGINT).unwrap();
    wait_timeout(&mut first, HANG).expect("stops");
}

#[test]
fn a_folder_that_is_not_a_run_folder_is_never_overwritten() {
    let sb = Sandbox::new("hfold");
    let mine = sb.out("thesis");
    std::fs::create_dir_all(&mine).unwrap();
    std::fs::write(mine.join("chapter1.tex"), "precious").unwrap();
    let o = sb
        .formation()
        .args(["run", "circle", "--mode", "inproc", "--quiet", "--out"])
        .arg(&mine)
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("not a run folder"));
    let left: Vec<_> = std::fs::read_dir(&mine).unwrap().flatten().collect();
    assert_eq!(left.len(), 1, "{left:?}");
    assert_eq!(
        std::fs::read_to_string(mine.join("chapter1.tex")).unwrap(),
        "precious"
    );
}

#[test]
fn a_scenario_name_cannot_leave_the_runs_folder() {
    let sb = Sandbox::new("hname");
    for name in ["../..", "/tmp/evil", ".hidden", "a/b"] {
        let text = std::fs::read_to_string(repo().join("configs/circle.toml")).unwrap();
        let path = sb.out.join("named.toml");
        std::fs::write(&path, format!("name = {name:?}\n{text}")).unwrap();
        let o = sb
            .formation()
            .args(["run", path.to_str().unwrap(), "--mode", "inproc", "--quiet"])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "name {name:?} ran");
        assert!(
            err.contains("named.toml:1:") && err.contains("`name`"),
            "{err}"
        );
    }
}

#[test]
fn report_replaces_a_planted_link_instead_of_following_it() {
    let sb = Sandbox::new("hlink");
    let short = scenario_variant(&sb.out, "circle", "duration = 126.0", "duration = 1.0");
    let run = sb.run("run", &[short.to_str().unwrap(), "--mode", "inproc"]);
    let victim = sb.out("victim.txt");
    std::fs::write(&victim, "precious").unwrap();
    std::os::unix::fs::symlink(&victim, run.join("paths.png")).unwrap();
    std::os::unix::fs::symlink(&victim, run.join("report.md")).unwrap();
    assert_success(
        &sb.formation().arg("report").arg(&run).output().unwrap(),
        "report",
    );
    assert_eq!(std::fs::read_to_string(&victim).unwrap(), "precious");
    assert!(!std::fs::symlink_metadata(run.join("paths.png"))
        .unwrap()
        .file_type()
        .is_symlink());
    // and a run folder's own files are not read through a link
    std::fs::remove_file(run.join("summary.json")).unwrap();
    std::os::unix::fs::symlink(&victim, run.join("summary.json")).unwrap();
    let o = sb.formation().arg("report").arg(&run).output().unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("symbolic link"));
}

#[test]
fn ps_into_a_closed_pipe_ends_quietly() {
    let sb = Sandbox::new("hpipe");
    // enough dead runs that ps --all has more to say than the reader takes
    for i in 0..50 {
        std::fs::create_dir_all(sb.runtime.join(format!("{i:016x}"))).unwrap();
    }
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let o = sb
        .formation()
        .args(["ps", "--all"])
        .stdout(writer)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!err.contains("panicked"), "{err}");
    assert!(o.status.success(), "{}: {err}", o.status);
}

#[test]
fn every_summary_is_strict_json() {
    let sb = Sandbox::new("hjson");
    let short = scenario_variant(&sb.out, "obstacles", "duration = 126.0", "duration = 1.0");
    let short = short.to_str().unwrap();
    for (name, args) in [
        ("inproc", vec![short, "--mode", "inproc"]),
        ("distributed", vec![short, "--fault", "kill:RF1@50"]),
    ] {
        let d = sb.run(name, &args);
        // summary() refuses a key given twice in one object
        let s = summary(&d);
        assert_eq!(s["ticks"], 100, "{name}");
    }
    // and every JSON the project ships
    for e in std::fs::read_dir(repo().join("docs")).unwrap().flatten() {
        if e.path().extension().is_some_and(|x| x == "json") {
            let text = std::fs::read_to_string(e.path()).unwrap();
            formation_tests::strict_json(&text)
                .unwrap_or_else(|err| panic!("{}: {err}", e.path().display()));
        }
    }
}

/// The pids of `parent`'s children running `program`.
fn children_named(parent: u32, program: &str) -> Vec<u32> {
    std::fs::read_dir("/proc")
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| e.file_name().to_string_lossy().parse::<u32>().ok())
        .filter(|pid| {
            let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
            let Some(close) = stat.rfind(')') else {
                return false;
            };
            let name = stat[..close].split_once('(').map_or("", |(_, n)| n);
            let ppid = stat[close + 1..].split_whitespace().nth(1);
            name == program && ppid == Some(parent.to_string().as_str())
        })
        .collect()
}

#[test]
fn a_clock_killed_while_it_starts_is_started_again() {
    let sb = Sandbox::new("hclk");
    // long enough that the run is not over before the sixth clock appears, should a clock be
    // ready within its 10 ms (its kill is then one of the run's, and it is restarted)
    let short = scenario_variant(&sb.out, "circle", "duration = 126.0", "duration = 10.0");
    let short = short.to_str().unwrap();
    let mut child = sb
        .formation()
        .args(["run", short, "--quiet", "--out"])
        .arg(sb.out("run"))
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // kill the first six clocks before they can be ready: the first two as soon as they
    // appear, the others once they have had 10 ms to open their ports (each left a listener
    // of its wake-up event and publishers on its streams behind: the fifth could not listen,
    // and with room for the listeners, a later one could not publish its snapshots)
    let mut killed = Vec::new();
    let start = Instant::now();
    while killed.len() < 6 && start.elapsed() < HANG {
        for pid in children_named(child.id(), "clock") {
            if !killed.contains(&pid) {
                if killed.len() >= 2 {
                    std::thread::sleep(Duration::from_millis(10));
                }
                let _ = kill(Pid::from_raw(pid as i32), Signal::SIGKILL);
                killed.push(pid);
            }
        }
    }
    assert_eq!(killed.len(), 6, "no clock to kill");
    let status = wait_timeout(&mut child, HANG).expect("the run ends");
    assert!(status.success(), "{status}");
    let clean = sb.run("inproc", &[short, "--mode", "inproc"]);
    assert_same_run(&sb.out("run"), &clean);
    let faults = &summary(&sb.out("run"))["runtime"]["faults"];
    assert!(
        faults
            .as_array()
            .unwrap()
            .iter()
            .filter(|f| f["participant"] == "clock" && f["outcome"] == "recovered")
            .count()
            >= 1,
        "{faults}"
    );
}

#[test]
fn a_kill_at_tick_0_under_a_policy_goes_on_without_the_robot() {
    let sb = Sandbox::new("hpol0");
    let short = scenario_variant(&sb.out, "circle", "duration = 126.0", "duration = 2.0");
    let short = short.to_str().unwrap();
    for (who, policy) in [("RF2", "drop"), ("RL", "hold"), ("RV1", "brake")] {
        let d = sb.run(
            &format!("{who}{policy}"),
            &[
                short,
                "--give-up",
                "5",
                "--policy",
                &format!("{who}={policy}"),
                "--fault",
                &format!("kill:{who}@0"),
            ],
        );
        let f = &summary(&d)["runtime"]["faults"][0];
        assert_eq!(f["outcome"], "went_on_without_it", "{who}: {f}");
    }
}

#[test]
fn a_recording_cannot_take_another_runs_folder() {
    let sb = Sandbox::new("hrec");
    let (mut a, _) = sb.start_circle("2", "a", 10);
    let short = scenario_variant(&sb.out, "circle", "duration = 126.0", "duration = 0.5");
    let o = sb
        .formation()
        .args(["run", short.to_str().unwrap(), "--quiet", "--out"])
        .arg(sb.out("b"))
        .arg("--record")
        .arg(sb.out("a"))
        .output()
        .unwrap();
    assert!(!o.status.success(), "b recorded into a's folder");
    assert!(String::from_utf8_lossy(&o.stderr).contains("another `formation run`"));
    kill(Pid::from_raw(a.id() as i32), Signal::SIGINT).unwrap();
    let status = wait_timeout(&mut a, HANG).expect("a stops");
    assert_eq!(status.code(), Some(130), "a was harmed: {status}");
}

#[test]
fn report_refuses_a_fifo_instead_of_blocking() {
    let sb = Sandbox::new("hfifo");
    let short = scenario_variant(&sb.out, "circle", "duration = 126.0", "duration = 0.5");
    let run = sb.run("run", &[short.to_str().unwrap(), "--mode", "inproc"]);
    std::fs::remove_file(run.join("trajectory.csv")).unwrap();
    nix::unistd::mkfifo(
        &run.join("trajectory.csv"),
        nix::sys::stat::Mode::from_bits_truncate(0o600),
    )
    .unwrap();
    let mut child = sb
        .formation()
        .arg("report")
        .arg(&run)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let status = wait_timeout(&mut child, HANG).expect("report answers");
    assert!(!status.success());
    let mut err = String::new();
    use std::io::Read;
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut err)
        .unwrap();
    assert!(err.contains("not a plain file"), "{err}");
}

#[test]
fn an_output_folder_written_with_a_trailing_dot_is_that_folder() {
    let sb = Sandbox::new("hdot");
    let short = scenario_variant(&sb.out, "circle", "duration = 126.0", "duration = 0.5");
    let d = sb.out("d");
    std::fs::create_dir_all(&d).unwrap();
    let o = sb
        .formation()
        .args([
            "run",
            short.to_str().unwrap(),
            "--mode",
            "inproc",
            "--quiet",
            "--out",
        ])
        .arg(d.join("."))
        .output()
        .unwrap();
    assert_success(&o, "run into d/.");
    assert!(d.join("summary.json").is_file());
    // and a bench flag that would overflow is refused
    let o = sb
        .formation()
        .args(["bench", "--pingpong-rounds", "18446744073709551615"])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(!String::from_utf8_lossy(&o.stderr).contains("panicked"));
}

/// An `--external` participant that no program plays: the run ends naming it and what to
/// start, not a clock that "died" and a stream "among them".
#[test]
fn an_external_participant_nobody_plays_is_named_with_what_to_start() {
    let sb = Sandbox::new("noext");
    let o = sb
        .formation()
        .args([
            "run",
            "circle",
            "--external",
            "RF2",
            "--give-up",
            "2",
            "--out",
        ])
        .arg(sb.out("run"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    let last = err.lines().last().unwrap_or_default();
    assert!(
        last.contains("RF2 is --external") && last.contains("follower.py RF2"),
        "{err}"
    );
    assert!(!err.contains("restarting"), "{err}");
}

/// A run that would not fit the address space the user allows (`ulimit -v`) is refused before
/// anything starts, naming the limit, and leaves nothing behind; one that fits runs. Before,
/// `formation` died of a segmentation fault inside iceoryx2 (600 MB) or a subscriber went deaf
/// and the run gave up after 30 s naming no cause (1.5 GB), leaving its shared memory.
#[test]
fn a_run_the_address_space_limit_cannot_hold_is_refused_and_leaves_nothing() {
    use std::os::unix::process::CommandExt;
    let sb = Sandbox::new("ulimit");
    let short = scenario_variant(&sb.out, "circle", "duration = 126.0", "duration = 1.0");
    let limited = |followers: &str, out: &str| {
        let mut c = sb.formation();
        c.args([
            "run",
            short.to_str().unwrap(),
            "--quiet",
            "--followers",
            followers,
            "--out",
        ])
        .arg(sb.out(out));
        // SAFETY: setrlimit is a system call, async-signal-safe
        unsafe {
            c.pre_exec(|| {
                let bytes = 600_000 * 1024;
                nix::sys::resource::setrlimit(nix::sys::resource::Resource::RLIMIT_AS, bytes, bytes)
                    .map_err(std::io::Error::from)
            });
        }
        c.output().unwrap()
    };
    let o = limited("100", "big");
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("ulimit -v") && err.contains("614 MB") && err.contains("100 followers"),
        "{err}"
    );
    assert_eq!(o.status.code(), Some(1), "{err}");
    // refused before the run had a folder or an id: nothing of it can be left anywhere
    let left: Vec<_> = std::fs::read_dir(&sb.runtime).unwrap().collect();
    assert!(left.is_empty(), "left in the runtime folder: {left:?}");
    assert!(!sb.out("big").exists());
    let o = limited("2", "small");
    assert_success(&o, "a run that fits under the limit");
}

/// The open files a run needs: a hard limit (`ulimit -n`) too low for the run is refused before
/// anything starts; a low soft limit under a high hard one is raised, and the run goes.
#[test]
fn the_open_files_limit_is_raised_to_its_hard_limit_or_the_run_refused() {
    use std::os::unix::process::CommandExt;
    let sb = Sandbox::new("nofile");
    let short = scenario_variant(&sb.out, "circle", "duration = 126.0", "duration = 0.5");
    let limited = |soft: u64, hard: u64, followers: &str, out: &str| {
        let mut c = sb.formation();
        c.args([
            "run",
            short.to_str().unwrap(),
            "--quiet",
            "--followers",
            followers,
            "--out",
        ])
        .arg(sb.out(out));
        // SAFETY: setrlimit is a system call, async-signal-safe
        unsafe {
            c.pre_exec(move || {
                nix::sys::resource::setrlimit(
                    nix::sys::resource::Resource::RLIMIT_NOFILE,
                    soft,
                    hard,
                )
                .map_err(std::io::Error::from)
            });
        }
        c.output().unwrap()
    };
    let o = limited(179, 179, "2", "low");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("ulimit -n"), "{err}");
    assert!(sb.runs().is_empty());
    let o = limited(256, 8192, "10", "raised");
    assert_success(
        &o,
        "a run whose soft limit of open files is raised to the hard one",
    );
}

#[test]
fn a_zenoh_runtime_setting_zenoh_cannot_read_is_refused_before_anything_is_made() {
    let sb = Sandbox::new("zrt");
    for value in ["", "garbage((", "(tx: (threads: 1))"] {
        let o = sb
            .formation()
            .args(["run", "circle", "--quiet", "--out"])
            .arg(sb.out.join("never"))
            .env("ZENOH_RUNTIME", value)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{value:?}: {err}");
        assert!(
            err.contains("ZENOH_RUNTIME=") && err.contains("Zenoh cannot read it"),
            "{value:?}: {err}"
        );
        assert!(!err.contains("panicked"), "{value:?}: {err}");
        assert!(!sb.out.join("never").exists());
        let left: Vec<_> = std::fs::read_dir(&sb.runtime).unwrap().collect();
        assert!(left.is_empty(), "{value:?} left {left:?}");
    }
}
