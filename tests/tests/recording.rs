//! Recordings readable by the Python `mcap` reader, and the figures of `formation report`.

use formation_tests::{assert_success, repo, scenario_variant, Sandbox};
use std::process::Command;

fn python_check(
    recording: &std::path::Path,
    run: &std::path::Path,
    ticks: u64,
    acks: bool,
    faults: bool,
) {
    let probe = Command::new("python3")
        .args(["-c", "import mcap, google.protobuf"])
        .output();
    assert!(
        probe.is_ok_and(|o| o.status.success()),
        "the Python mcap and protobuf packages are missing: `python3 -m pip install mcap \
         protobuf` (bash .ci/run does)"
    );
    let mut c = Command::new("python3");
    c.arg(repo().join("tests/py/check_mcap.py"))
        .arg(recording)
        .arg(run.join("trajectory.csv"))
        .arg("2")
        .arg(ticks.to_string());
    if acks {
        c.arg("--acks");
    }
    if faults {
        c.arg("--faults");
    }
    assert_success(&c.output().unwrap(), "check_mcap.py");
}

#[test]
fn recordings_match_the_trajectory_in_both_modes() {
    let sb = Sandbox::new("mcap");
    let short = scenario_variant(&sb.out, "obstacles", "duration = 126.0", "duration = 20.0");
    let short = short.to_str().unwrap();
    for mode in ["distributed", "inproc"] {
        let rec = sb.out(&format!("{mode}.mcap"));
        let run = sb.run(
            mode,
            &[short, "--mode", mode, "--record", rec.to_str().unwrap()],
        );
        python_check(&rec, &run, 2000, mode == "distributed", false);
    }
}

#[test]
fn a_recording_holds_the_faults_of_its_run() {
    let sb = Sandbox::new("mcapf");
    let short = scenario_variant(&sb.out, "obstacles", "duration = 126.0", "duration = 3.0");
    let rec = sb.out("faults.mcap");
    let run = sb.run(
        "faults",
        &[
            short.to_str().unwrap(),
            "--record",
            rec.to_str().unwrap(),
            "--fault",
            "kill:RF1@1s",
            "--fault",
            "stop:RL@2s+0.05s",
        ],
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("summary.json")).unwrap()).unwrap();
    assert_eq!(
        summary["runtime"]["faults"].as_array().unwrap().len(),
        2,
        "{summary}"
    );
    // each of them on /faults, as the summary has it, at the tick it was injected
    python_check(&rec, &run, 300, true, true);
}

/// Width and height from a PNG's IHDR, after checking its signature.
fn png_size(path: &std::path::Path) -> (u32, u32) {
    let b = std::fs::read(path).unwrap();
    assert_eq!(
        &b[..8],
        b"\x89PNG\r\n\x1a\n",
        "{} is not a PNG",
        path.display()
    );
    assert_eq!(&b[12..16], b"IHDR");
    let be = |i: usize| u32::from_be_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]]);
    (be(16), be(20))
}

#[test]
fn report_draws_every_figure() {
    let sb = Sandbox::new("report");
    let run = sb.run("run", &["obstacles", "--mode", "inproc"]);
    let o = sb.formation().arg("report").arg(&run).output().unwrap();
    assert_success(&o, "formation report");
    for fig in [
        "paths",
        "kinematic_errors",
        "wheel_errors",
        "formation",
        "against_virtual",
    ] {
        let path = run.join(format!("{fig}.png"));
        let (w, h) = png_size(&path);
        // at least two 260-pixel panels, 1200 wide
        assert!(w >= 1200 && h >= 520, "{fig}.png is {w}×{h}");
        let bytes = std::fs::metadata(&path).unwrap().len();
        assert!(
            bytes > 20_000,
            "{fig}.png has only {bytes} bytes: nothing drawn?"
        );
    }
    let md = std::fs::read_to_string(run.join("report.md")).unwrap();
    assert!(
        md.contains("| RF2 |")
            && md.contains("![paths](paths.png)")
            && md.contains("slot error max / RMS avoiding"),
        "{md}"
    );
    // a folder that is not a run is a clear error
    let o = sb.formation().arg("report").arg(&sb.out).output().unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("scenario.toml"));
}
