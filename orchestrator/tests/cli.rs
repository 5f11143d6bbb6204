//! The `formation` CLI as a user meets it: run folder contents, and clear errors for bad input.

use std::path::PathBuf;
use std::process::Command;

fn formation() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_formation"));
    c.current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/.."));
    c
}

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("formation-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn inproc_run_writes_summary_and_trajectory() {
    let out = temp_dir("run");
    let status = formation()
        .args(["run", "circle", "--mode", "inproc", "--quiet", "--out"])
        .arg(&out)
        .status()
        .unwrap();
    assert!(status.success());
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["scenario"], "circle");
    assert_eq!(summary["mode"], "inproc");
    assert_eq!(summary["dt"], 0.01);
    assert_eq!(summary["ticks"], 12600);
    for robot in ["RL", "RV1", "RV2", "RF1", "RF2"] {
        let r = &summary["robots"][robot];
        for key in [
            "mse_ex",
            "mse_ey",
            "mse_ewr",
            "mse_ewl",
            "max_abs_wheel_speed",
        ] {
            assert!(r[key].is_f64(), "{robot}.{key}: {r}");
        }
        assert!(r["min_obstacle_clearance"].is_null());
    }
    let csv = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
    let mut lines = csv.lines();
    assert!(lines
        .next()
        .unwrap()
        .starts_with("tick,t,robot,x,y,theta,omega_r,omega_l"));
    assert_eq!(lines.count(), 12600 * 5);
    let _ = std::fs::remove_dir_all(&out);
}

fn fails_with(args: &[&str], expect: &[&str]) {
    let out = formation().args(args).output().unwrap();
    assert!(!out.status.success(), "{args:?} succeeded");
    let err = String::from_utf8_lossy(&out.stderr);
    for e in expect {
        assert!(err.contains(e), "{args:?}: stderr lacks {e:?}:\n{err}");
    }
}

#[test]
fn bad_input_is_a_clear_error() {
    let dir = temp_dir("bad");
    fails_with(
        &["run", "circel", "--mode", "inproc"],
        &["unknown scenario 'circel'", "circle"],
    );
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../configs/circle.toml"
    ))
    .unwrap();
    let bad = dir.join("typo.toml");
    std::fs::write(&bad, text.replacen("kp = 30.0", "kpp = 30.0", 1)).unwrap();
    let line = text
        .lines()
        .position(|l| l.starts_with("kp = 30.0"))
        .unwrap()
        + 1;
    fails_with(
        &["run", bad.to_str().unwrap(), "--mode", "inproc"],
        &[&format!("typo.toml:{line}:"), "kpp", "did you mean 'kp'"],
    );
    let nan = dir.join("nan.toml");
    std::fs::write(&nan, text.replacen("radius = 4.0", "radius = inf", 1)).unwrap();
    fails_with(
        &["run", nan.to_str().unwrap(), "--mode", "inproc"],
        &["nan.toml:", "reference.radius", "finite"],
    );
    fails_with(
        &["run", dir.join("missing.toml").to_str().unwrap()],
        &["unknown scenario"],
    );
    let _ = std::fs::remove_dir_all(&dir);
}
