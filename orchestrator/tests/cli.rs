//! The `formation` CLI as a user meets it: run folder contents, and clear errors for bad input.

use formation_tests::{summary, Sandbox};

#[test]
fn inproc_run_writes_summary_and_trajectory() {
    let sb = Sandbox::new("clirun");
    let out = sb.run("run", &["circle", "--mode", "inproc"]);
    let summary = summary(&out);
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
        assert!(
            r["clearance"].is_null(),
            "{robot}: no obstacles, no clearance"
        );
        assert!(r["mse_first_second"]["ticks"] == 100, "{robot}: {r}");
        let slot_robot = robot != "RL";
        assert_eq!(
            r["formation"]["all"]["ticks"].is_u64(),
            slot_robot,
            "{robot}"
        );
        assert_eq!(
            r["against_virtual"].is_object(),
            robot.starts_with("RF"),
            "{robot}"
        );
    }
    assert!(
        summary["closest"]["body_gap"]["value"].is_f64(),
        "{summary}"
    );
    let csv = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
    let mut lines = csv.lines();
    assert!(lines
        .next()
        .unwrap()
        .starts_with("tick,t,robot,x,y,theta,omega_r,omega_l"));
    assert_eq!(lines.count(), 12600 * 5);
}

fn fails_with(sb: &Sandbox, args: &[&str], expect: &[&str]) {
    let out = sb.formation().args(args).output().unwrap();
    assert!(!out.status.success(), "{args:?} succeeded");
    let err = String::from_utf8_lossy(&out.stderr);
    for e in expect {
        assert!(err.contains(e), "{args:?}: stderr lacks {e:?}:\n{err}");
    }
}

#[test]
fn bad_input_is_a_clear_error() {
    let sb = Sandbox::new("clibad");
    let dir = &sb.out;
    fails_with(
        &sb,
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
        &sb,
        &["run", bad.to_str().unwrap(), "--mode", "inproc"],
        &[&format!("typo.toml:{line}:"), "kpp", "did you mean 'kp'"],
    );
    let nan = dir.join("nan.toml");
    std::fs::write(&nan, text.replacen("radius = 4.0", "radius = inf", 1)).unwrap();
    fails_with(
        &sb,
        &["run", nan.to_str().unwrap(), "--mode", "inproc"],
        &["nan.toml:", "reference.radius", "finite"],
    );
    fails_with(
        &sb,
        &["run", dir.join("missing.toml").to_str().unwrap()],
        &["unknown scenario"],
    );
}
