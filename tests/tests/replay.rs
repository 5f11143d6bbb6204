//! `formation replay`, `formation diff` and `formation run --from` against recorded runs: every participant of a
//! recorded run (distributed, with a kill) replayed unchanged is identical over every tick;
//! with RF1's gain changed the replay and the diff name where it parts, and `formation report
//! --compare` draws both runs; a recording cut short,
//! foreign or of another run shape is refused with the reason.

use formation_tests::{scenario_variant, Sandbox};
use std::path::Path;

fn replay(sb: &Sandbox, recording: &Path, args: &[&str]) -> (Option<i32>, String) {
    let o = sb
        .formation()
        .arg("replay")
        .arg(recording)
        .args(args)
        .output()
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    (o.status.code(), text)
}

/// `scenario` with RF1's kp 95 (the first follower's), written into the sandbox.
fn with_rf1_kp(sb: &Sandbox, scenario: &Path) -> std::path::PathBuf {
    let text = std::fs::read_to_string(scenario).unwrap();
    let first = text.find("[[followers]]").unwrap();
    let kp = first + text[first..].find("kp = ").unwrap();
    let end = kp + text[kp..].find('\n').unwrap();
    let changed = sb.out("kp.toml");
    std::fs::write(
        &changed,
        format!("{}kp = 95.0{}", &text[..kp], &text[end..]),
    )
    .unwrap();
    changed
}

fn diff(sb: &Sandbox, a: &Path, b: &Path) -> (Option<i32>, String) {
    let o = sb.formation().arg("diff").arg(a).arg(b).output().unwrap();
    (
        o.status.code(),
        String::from_utf8_lossy(&o.stdout).into_owned(),
    )
}

#[test]
fn every_participant_replays_identically_and_a_changed_gain_is_found() {
    let sb = Sandbox::new("replay");
    let short = scenario_variant(&sb.out, "obstacles", "duration = 126.0", "duration = 20.0");
    let rec = sb.out("run.mcap");
    let run = sb.run(
        "recorded",
        &[
            short.to_str().unwrap(),
            "--record",
            rec.to_str().unwrap(),
            "--fault",
            "kill:RF1@5s",
        ],
    );
    for p in ["world", "RL", "RV1", "RV2", "RF1", "RF2"] {
        let (code, text) = replay(&sb, &rec, &["--participant", p]);
        assert_eq!(code, Some(0), "{p}: {text}");
        assert!(text.contains("identical over 2000 ticks"), "{p}: {text}");
    }
    // RF1 with another kp: the replay names the tick, stream and field, and RF2 is unchanged
    let changed = with_rf1_kp(&sb, &short);
    let changed = changed.to_str().unwrap();
    let (code, out) = replay(&sb, &rec, &["--participant", "RF1", "--scenario", changed]);
    assert_eq!(code, Some(1), "{out}");
    assert!(
        out.contains("RF1 parts from the recording at tick") && out.contains("on command/RF1"),
        "{out}"
    );
    let (code, out) = replay(&sb, &rec, &["--participant", "RF2", "--scenario", changed]);
    assert_eq!(code, Some(0), "{out}");
    // the whole run with that gain: diff names RF1 first and from which tick
    let other = sb.run("changed", &[changed]);
    let (code, out) = diff(&sb, &run, &other);
    assert_eq!(code, Some(1), "{out}");
    assert!(out.contains("robot RF1"), "{out}");
    // and both on one figure
    let figures = sb.out("figures");
    let o = sb
        .formation()
        .args(["report"])
        .arg(&run)
        .arg("--compare")
        .arg(&other)
        .arg("--out")
        .arg(&figures)
        .output()
        .unwrap();
    formation_tests::assert_success(&o, "formation report --compare");
    let png = std::fs::read(figures.join("compare.png")).unwrap();
    assert_eq!(&png[1..4], b"PNG");
    let md = std::fs::read_to_string(figures.join("report.md")).unwrap();
    assert!(md.contains("Compared with"), "{md}");
    let (code, out) = diff(&sb, &run, &sb.run("again", &[short.to_str().unwrap()]));
    assert_eq!(
        code,
        Some(0),
        "a run with a kill against one without: {out}"
    );
    assert!(out.contains("identical"), "{out}");
    // a fork at 10 s of the distributed run with a kill, unchanged: its rows from tick 1000 on
    // are the original's byte for byte; from its recording the same; with RF1's gain changed,
    // diff names RF1 at tick 1000 or after
    let from = format!("{}@10s", run.display());
    let fork = sb.run(
        "fork",
        &[short.to_str().unwrap(), "--mode", "inproc", "--from", &from],
    );
    let original = std::fs::read_to_string(run.join("trajectory.csv")).unwrap();
    let forked = std::fs::read_to_string(fork.join("trajectory.csv")).unwrap();
    let tail: Vec<&str> = original
        .lines()
        .skip(1)
        .filter(|l| l.split(',').next().unwrap().parse::<u64>().unwrap() >= 1000)
        .collect();
    let rows: Vec<&str> = forked.lines().skip(1).collect();
    assert_eq!(rows.len(), 1000 * 5, "the fork has {} rows", rows.len());
    assert!(
        rows == tail,
        "the fork's rows from tick 1000 are not the original's"
    );
    let (code, out) = diff(&sb, &run, &fork);
    assert_eq!(code, Some(0), "{out}");
    assert!(out.contains("compared from tick 1000"), "{out}");
    let from_rec = format!("{}@tick:1000", rec.display());
    let fork_rec = sb.run(
        "forkrec",
        &[
            short.to_str().unwrap(),
            "--mode",
            "inproc",
            "--from",
            &from_rec,
        ],
    );
    assert_eq!(
        std::fs::read(fork_rec.join("trajectory.csv")).unwrap(),
        forked.as_bytes(),
        "a fork from the recording is the fork from the folder"
    );
    let what_if = sb.run("forkkp", &[changed, "--mode", "inproc", "--from", &from]);
    let (code, out) = diff(&sb, &fork, &what_if);
    assert_eq!(code, Some(1), "{out}");
    let first: u64 = out
        .split("first difference: tick ")
        .nth(1)
        .and_then(|r| r.split_whitespace().next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no first tick in {out}"));
    assert!(first >= 1000 && out.contains("robot RF1"), "{out}");
    // a fork is drawn against its original from where it begins
    let o = sb
        .formation()
        .arg("report")
        .arg(&run)
        .arg("--compare")
        .arg(&fork)
        .arg("--out")
        .arg(sb.out("forkfig"))
        .output()
        .unwrap();
    formation_tests::assert_success(&o, "formation report --compare a fork");
    let of_fork = format!("{}@15s", fork.display());
    for (args, why) in [
        (
            vec!["--from", &from, "--fault", "kill:RF1@5s"],
            "before the fork's first tick (1000)",
        ),
        (
            vec!["--from", &from, "--external", "RF2"],
            "a fork has only our tasks' states",
        ),
        (
            vec!["--mode", "inproc", "--from", &of_fork],
            "itself a fork",
        ),
        (vec!["--mode", "inproc", "--from", "nowhere@1s"], "nowhere"),
        (
            vec![
                "--mode",
                "inproc",
                "--from",
                &format!("{}@10.005s", run.display()),
            ],
            "not a tick",
        ),
        (
            vec!["--mode", "inproc", "--followers", "3", "--from", &from],
            "follower count",
        ),
    ] {
        let o = sb
            .formation()
            .args(["run", short.to_str().unwrap(), "--quiet", "--out"])
            .arg(sb.out("refused"))
            .args(&args)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && err.contains(why), "{args:?}: {err}");
    }
    // refusals: cut short, not a recording, another follower count, no such participant
    let bytes = std::fs::read(&rec).unwrap();
    let cut = sb.out("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    for (file, args, why) in [
        (cut.as_path(), vec!["--participant", "RF1"], "cut short"),
        (
            &run.join("trajectory.csv"),
            vec!["--participant", "RF1"],
            "not an MCAP file",
        ),
        (&rec, vec!["--participant", "RF7"], "--participant RF7"),
        (&rec, vec!["--participant", "clock"], "replay world, RL"),
    ] {
        let (code, text) = replay(&sb, file, &args);
        assert_ne!(code, Some(0), "{args:?}: {text}");
        assert!(text.contains(why), "{args:?}: {text}");
    }
    let three = scenario_variant(&sb.out, "circle", "[[followers]]", "[[followers]]");
    let t = std::fs::read_to_string(&three).unwrap();
    let second = t.rfind("[[followers]]").unwrap();
    let third = t[second..].replace("phi = 2.356", "phi = 1.2");
    std::fs::write(&three, format!("{t}\n{third}")).unwrap();
    let (code, text) = replay(
        &sb,
        &rec,
        &[
            "--participant",
            "RF1",
            "--scenario",
            three.to_str().unwrap(),
        ],
    );
    assert_eq!(code, Some(2), "{text}");
    assert!(text.contains("3 followers"), "{text}");
}

/// The rows of `run` from tick `k` on, as trajectory.csv has them.
fn rows_from(run: &Path, k: u64) -> Vec<String> {
    std::fs::read_to_string(run.join("trajectory.csv"))
        .unwrap()
        .lines()
        .skip(1)
        .filter(|l| l.split(',').next().unwrap().parse::<u64>().unwrap() >= k)
        .map(str::to_string)
        .collect()
}

#[test]
fn a_fork_of_a_run_that_went_on_without_a_participant_goes_on_without_it() {
    let sb = Sandbox::new("forkstand");
    let short = scenario_variant(&sb.out, "obstacles", "duration = 126.0", "duration = 15.0");
    let short = short.to_str().unwrap();
    let rec = sb.out("braked.mcap");
    // RF2 killed at 5 s and braked from there on; RV1 held where it stood from tick 733
    let run = sb.run(
        "braked",
        &[
            short,
            "--record",
            rec.to_str().unwrap(),
            "--fault",
            "kill:RF2@5s",
            "--policy",
            "RF2=brake",
            "--fault",
            "kill:RV1@tick:733",
            "--policy",
            "RV1=hold",
        ],
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("summary.json")).unwrap()).unwrap();
    let faults = summary["runtime"]["faults"].as_array().unwrap();
    for (who, from) in [("RF2", 500), ("RV1", 733)] {
        assert!(
            faults.iter().any(|f| f["participant"] == who
                && f["outcome"] == "went_on_without_it"
                && f["tick_stood_in"] == from),
            "{who} from {from}: {faults:?}"
        );
    }
    // unchanged, from the folder and from the recording, in process and as processes (the
    // stand-ins stood in by the orchestrator again): the original's rows from 10 s on
    for (name, source, mode) in [
        ("fromdir", run.clone(), "inproc"),
        ("fromrec", rec.clone(), "inproc"),
        ("distributed", run.clone(), "distributed"),
    ] {
        let from = format!("{}@10s", source.display());
        let o = sb
            .formation()
            .args([
                "run", short, "--quiet", "--mode", mode, "--from", &from, "--out",
            ])
            .arg(sb.out(name))
            .output()
            .unwrap();
        formation_tests::assert_success(&o, name);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            err.contains("went on without RF2 (brake) from tick 500: so does the fork")
                && err.contains("went on without RV1 (hold) from tick 733"),
            "{err}"
        );
        let rows = rows_from(&sb.out(name), 0);
        assert_eq!(rows.len(), 500 * 5, "{name}");
        assert!(
            rows == rows_from(&run, 1000),
            "{name}: not the original's rows"
        );
    }
    // RF2's replay compares what RF2 itself published: the ticks before its stand-in's
    let (code, text) = replay(&sb, &rec, &["--participant", "RF2"]);
    assert_eq!(code, Some(0), "{text}");
    assert!(
        text.contains("identical over 500 ticks")
            && text.contains("went on without RF2 from tick 500"),
        "{text}"
    );
    // a fault record taken out: the state the run's rows have at 10 s is not reached, and the
    // fork is refused rather than started from a state the run never had
    let tampered = sb.out("tampered");
    std::fs::create_dir_all(&tampered).unwrap();
    for f in ["scenario.toml", "trajectory.csv"] {
        std::fs::copy(run.join(f), tampered.join(f)).unwrap();
    }
    let mut s = summary.clone();
    let kept: Vec<serde_json::Value> = faults
        .iter()
        .filter(|f| f["participant"] != "RF2")
        .cloned()
        .collect();
    s["runtime"]["faults"] = serde_json::Value::Array(kept);
    std::fs::write(tampered.join("summary.json"), s.to_string()).unwrap();
    let o = sb
        .formation()
        .args(["run", short, "--quiet", "--mode", "inproc", "--out"])
        .arg(sb.out("fromtampered"))
        .arg("--from")
        .arg(format!("{}@10s", tampered.display()))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("does not give the state it recorded: RF2"),
        "{err}"
    );
    // a recording damaged inside a chunk is refused, not read
    let mut bytes = std::fs::read(&rec).unwrap();
    let chunk = first_chunk(&bytes);
    for b in &mut bytes[chunk.clone()] {
        *b ^= 0x5a;
    }
    let damaged = sb.out("damaged.mcap");
    std::fs::write(&damaged, &bytes).unwrap();
    let (code, text) = replay(&sb, &damaged, &["--participant", "RF1"]);
    assert_eq!(code, Some(2), "{text}");
    assert!(text.contains("damaged"), "{text}");
    // from a tick before the kills the fork has no fault: it parts from the original at
    // tick 500, with RF2, the robot that was braked
    let early = sb.run(
        "early",
        &[
            short,
            "--mode",
            "inproc",
            "--from",
            &format!("{}@4s", run.display()),
        ],
    );
    let (code, out) = diff(&sb, &run, &early);
    assert_eq!(code, Some(1), "{out}");
    assert!(
        out.contains("first difference: tick 500") && out.contains("robot RF2"),
        "{out}"
    );
}

#[test]
fn a_distributed_fork_is_the_in_process_fork_with_a_changed_gain_and_through_kills() {
    let sb = Sandbox::new("forkdist");
    let short = scenario_variant(&sb.out, "circle", "duration = 126.0", "duration = 12.0");
    let run = sb.run("original", &[short.to_str().unwrap()]);
    let changed = with_rf1_kp(&sb, &short);
    let from = format!("{}@6s", run.display());
    let changed = changed.to_str().unwrap();
    // with RF1's gain changed: the processes give the in-process fork's rows, and diff says
    // the original and the fork part at RF1, at the fork's first tick or after
    let inproc = sb.run("inproc", &[changed, "--mode", "inproc", "--from", &from]);
    let distributed = sb.run("distributed", &[changed, "--from", &from]);
    assert!(
        rows_from(&inproc, 0) == rows_from(&distributed, 0),
        "the distributed fork is not the in-process one"
    );
    let (code, out) = diff(&sb, &run, &distributed);
    assert_eq!(code, Some(1), "{out}");
    assert!(out.contains("robot RF1"), "{out}");
    // unchanged, with the world, RF1 and the clock killed in it: the original's rows
    let killed = sb.run(
        "killed",
        &[
            short.to_str().unwrap(),
            "--from",
            &from,
            "--fault",
            "kill:RF1@8s",
            "--fault",
            "kill:world@tick:777",
            "--fault",
            "kill:clock@10s",
        ],
    );
    assert!(
        rows_from(&killed, 0) == rows_from(&run, 600),
        "a fork with kills"
    );
    let summary = formation_tests::summary(&killed);
    let faults = summary["runtime"]["faults"].as_array().unwrap();
    assert_eq!(faults.len(), 3, "{faults:?}");
    assert!(
        faults.iter().all(|f| f["outcome"] == "recovered"),
        "{faults:?}"
    );
    // it says where it began, and its start (every process at once) is no stall of its first
    // tick: the clock waited for everyone's READY, as a fresh one does
    assert_eq!(summary["fork"]["tick"], 600, "{}", summary["fork"]);
    let stalls = summary["runtime"]["clock"]["stalls"].as_array().unwrap();
    assert!(
        stalls.iter().all(|s| s["tick"] != 600),
        "the fork's start taken for a stall: {stalls:?}"
    );
    // a fork written over the run it starts from is refused, and the run is intact
    let rows = rows_from(&run, 0);
    let o = sb
        .formation()
        .args([
            "run",
            short.to_str().unwrap(),
            "--quiet",
            "--from",
            &from,
            "--out",
        ])
        .arg(&run)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("written over the run"),
        "{err}"
    );
    assert!(rows == rows_from(&run, 0));
}

#[test]
fn a_distributed_fork_of_twenty_followers_recovers_its_clock_and_world_killed_at_once() {
    // the clock and the world killed at the tick after the fork's first, while the fork's 43
    // processes are still starting: a READY handed again to the fork's clock was once read back
    // as the restarted world's own, its inputs replayed before it could take them
    let sb = Sandbox::new("fork20");
    let short = scenario_variant(&sb.out, "obstacles", "duration = 126.0", "duration = 3.0");
    let short = short.to_str().unwrap();
    let run = sb.run("original", &[short, "--followers", "20"]);
    let fork = sb.run(
        "fork",
        &[
            short,
            "--followers",
            "20",
            "--from",
            &format!("{}@tick:150", run.display()),
            "--fault",
            "kill:world@tick:151",
            "--fault",
            "kill:clock@tick:151",
        ],
    );
    assert!(
        rows_from(&fork, 0) == rows_from(&run, 150),
        "the fork's rows"
    );
}

/// 64 bytes in the middle of the first chunk record of an MCAP file (opcode 0x06).
fn first_chunk(bytes: &[u8]) -> std::ops::Range<usize> {
    let mut at = 8;
    while at + 9 <= bytes.len() {
        let len = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().unwrap()) as usize;
        if bytes[at] == 0x06 {
            let middle = at + 9 + len / 2;
            return middle..middle + 64;
        }
        at += 9 + len;
    }
    panic!("no chunk in the recording");
}
