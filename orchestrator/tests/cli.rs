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

/// A run whose bodies touch an obstacle or each other says so on stderr at the end, and the
/// printed table shows the body clearance; a tangent follower inside its margin gets a note.
#[test]
fn collisions_are_warned_and_the_table_shows_body_clearance() {
    let sb = Sandbox::new("clicollide");
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../configs/obstacles-tangent.toml"
    ))
    .unwrap()
    .replacen("duration = 126.0", "duration = 8.0", 1);
    // one more obstacle on the leader's path (it does not avoid), 1 m ahead of its start
    let on_path = sb.out.join("leadov.toml");
    std::fs::write(
        &on_path,
        text.clone() + "\n[[obstacles]]\nx = 4.0\ny = 1.0\nradius = 0.15\n",
    )
    .unwrap();
    let run = |file: &std::path::Path, out: &str| {
        let out = sb
            .formation()
            .args(["run", file.to_str().unwrap(), "--mode", "inproc", "--out"])
            .arg(sb.out.join(out))
            .output()
            .unwrap();
        assert!(out.status.success(), "{out:?}");
        (
            String::from_utf8_lossy(&out.stdout).into_owned(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    };
    let (stdout, stderr) = run(&on_path, "leadov");
    assert!(
        stderr.contains("warning: collision: RL's body")
            && stderr.contains("obstacles[8] (x = 4, y = 1, radius = 0.15)")
            && stderr.contains("at tick"),
        "{stderr}"
    );
    assert!(
        stdout.contains("body_clr") && stdout.contains("body_gap"),
        "{stdout}"
    );
    let rl = stdout.lines().find(|l| l.starts_with("RL ")).unwrap();
    let body: f64 = rl.split_whitespace().nth(6).unwrap().parse().unwrap();
    assert!(body < 0.0, "{rl}");
    // two followers driven into each other: a 0.7 m obstacle between their paths
    let apart = sb.out.join("squeeze.toml");
    std::fs::write(
        &apart,
        text.replacen("duration = 8.0", "duration = 12.0", 1)
            .replace("radius = 0.15", "radius = 0.7"),
    )
    .unwrap();
    let (_, stderr) = run(&apart, "squeeze");
    assert!(
        stderr.contains("warning: collision: RF1's body overlapped RF2's")
            && stderr.contains("warning: collision: RF2's body overlapped RF1's"),
        "{stderr}"
    );
    // the shipped scenario collides with nothing
    let (_, stderr) = run(
        std::path::Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../configs/obstacles-tangent.toml"
        )),
        "tangent",
    );
    assert!(!stderr.contains("warning"), "{stderr}");
    // but its bodies come 3 mm inside the margin (the planner keeps it for the point it lifts)
    assert!(
        stderr.contains("note: RF2's body came 0.097 m from obstacles[4]")
            && stderr.contains("0.003 m inside planner.margin = 0.1 m"),
        "{stderr}"
    );
}

/// `formation run --help` names every scenario in configs/ (and the README's table does).
#[test]
fn run_help_and_readme_list_every_config() {
    let sb = Sandbox::new("clihelp");
    let out = sb.formation().args(["run", "--help"]).output().unwrap();
    let help = String::from_utf8_lossy(&out.stdout).replace(['\n', ' '], "");
    let readme =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../README.md")).unwrap();
    for e in std::fs::read_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/../configs")).unwrap() {
        let path = e.unwrap().path();
        if path.extension().is_none_or(|x| x != "toml") {
            continue;
        }
        let name = path.file_stem().unwrap().to_string_lossy().into_owned();
        assert!(
            help.contains(&format!("{name},")) || help.contains(&format!("{name})")),
            "run --help lacks {name}"
        );
        assert!(
            readme.contains(&format!("| `{name}` |")),
            "README lacks {name}"
        );
    }
}
