//! Every shipped scenario, run in process: the paper's criteria (DESIGN §1) hold.

use services::control::sbc;
use services::control::wrap_angle;
use services::inproc::Runner;
use services::participants::team::slot;
use services::record::{Metrics, Recorder};
use services::scenario::Scenario;
use std::path::PathBuf;

fn load(name: &str) -> Scenario {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../configs")
        .join(format!("{name}.toml"));
    Scenario::load(&path).unwrap_or_else(|e| panic!("{e}"))
}

fn metrics(s: &Scenario) -> Metrics {
    let mut rec = Recorder::new(s, None).unwrap();
    services::inproc::run(
        s,
        0,
        &mut rec,
        &std::sync::atomic::AtomicBool::new(false),
        0,
        &mut |_, _| {},
    )
    .unwrap();
    rec.finish().unwrap()
}

/// Largest |l − l^r| and |φ − φ^r| of each follower, measured from positions with eqs 5–6 over
/// the last `window` seconds.
fn slot_error_at_end(s: &Scenario, window: f64) -> Vec<(f64, f64)> {
    let mut runner = Runner::new(s, 0);
    let ticks = s.ticks();
    let from = ticks - (window / s.dt) as u64;
    let mut worst = vec![(0.0f64, 0.0f64); s.followers.len()];
    while let Some(k) = runner.step() {
        if k < from {
            continue;
        }
        let frame = runner.frame(k);
        let states: Vec<_> = frame.states().collect();
        let leader = services::participants::body_of(states[0]).pose;
        for (i, w) in worst.iter_mut().enumerate() {
            let f = services::participants::body_of(states[i + 1]).pose;
            let m = sbc::measure(&leader, &f, s.robot.d);
            let target = slot(s, i);
            w.0 = w.0.max((m.l - target.l).abs());
            w.1 = w.1.max(wrap_angle(m.phi - target.phi).abs());
        }
    }
    worst
}

fn check_paper_criteria(name: &str) -> Metrics {
    let s = load(name);
    let m = metrics(&s);
    assert_eq!(m.ticks, s.ticks());
    for (robot, r) in &m.robots {
        if robot.starts_with("RV") {
            continue; // virtual: no obstacles, no physical limit on where it goes
        }
        assert!(
            r.mse_ex < 1e-4 && r.mse_ey < 1e-4,
            "{name}: {robot} MSE e_x {} e_y {} ≥ 1e-4",
            r.mse_ex,
            r.mse_ey
        );
        assert!(
            r.max_abs_wheel_speed <= s.wheel_limit,
            "{name}: {robot} wheel speed {} over the limit {}",
            r.max_abs_wheel_speed,
            s.wheel_limit
        );
        if robot.starts_with("RF") && !s.obstacles.is_empty() {
            let c = r.min_obstacle_clearance.expect("clearance with obstacles");
            assert!(c > 0.0, "{name}: {robot} hit an obstacle (clearance {c})");
        }
    }
    assert!(
        m.min_robot_distance.unwrap() > 0.3,
        "{name}: robots came within {:?} m",
        m.min_robot_distance
    );
    for (i, (dl, dphi)) in slot_error_at_end(&s, 5.0).into_iter().enumerate() {
        assert!(
            dl < 1e-3 && dphi < 1e-2,
            "{name}: RF{} off its slot at the end by Δl = {dl}, Δφ = {dphi}",
            i + 1
        );
    }
    m
}

#[test]
fn eight_meets_paper_criteria() {
    check_paper_criteria("eight");
}

#[test]
fn circle_meets_paper_criteria() {
    check_paper_criteria("circle");
}

#[test]
fn obstacles_semicircle_avoids_and_returns() {
    let m = check_paper_criteria("obstacles");
    // the followers really did pass close to obstacles: without avoidance the paths cross them
    for robot in ["RF1", "RF2"] {
        assert!(m.robots[robot].min_obstacle_clearance.unwrap() < 0.9);
    }
}

#[test]
fn obstacles_halfsquare_avoids_and_returns() {
    check_paper_criteria("obstacles-halfsquare");
}

#[test]
fn without_a_planner_followers_hit_the_obstacles() {
    let mut s = load("obstacles");
    for f in &mut s.followers {
        f.planner = services::avoid::PlannerKind::None;
    }
    let m = metrics(&s);
    for robot in ["RF1", "RF2"] {
        let c = m.robots[robot].min_obstacle_clearance.unwrap();
        assert!(
            c < 0.0,
            "{robot} clearance {c}: the obstacles are not on its path"
        );
    }
}

#[test]
fn disturbance_with_observer_stays_near_undisturbed() {
    check_paper_criteria("disturbance");
    let s = load("disturbance");
    let with_dob = metrics(&s);
    let mut clean = s.clone();
    clean.disturbance = None;
    let undisturbed = metrics(&clean);
    let without_dob = metrics(&load("disturbance-nodob"));
    for robot in ["RL", "RF1", "RF2"] {
        let (d, u, n) = (
            &with_dob.robots[robot],
            &undisturbed.robots[robot],
            &without_dob.robots[robot],
        );
        for (a, b) in [(d.mse_ex, u.mse_ex), (d.mse_ey, u.mse_ey)] {
            assert!((a - b).abs() < 1e-3, "{robot}: DOB {a} vs undisturbed {b}");
        }
        // the disturbance hurts without the observer, and the observer takes most of it away
        let harm = |r: &services::record::RobotSummary| r.mse_ex + r.mse_ey;
        assert!(
            harm(n) > 1.2 * harm(d),
            "{robot}: without DOB {} is not worse than with {}",
            harm(n),
            harm(d)
        );
    }
    let harm = |m: &Metrics| m.robots["RL"].mse_ex + m.robots["RL"].mse_ey;
    assert!(harm(&without_dob) > 10.0 * harm(&with_dob));
    assert!(harm(&without_dob) > 100.0 * harm(&undisturbed));
}

#[test]
fn disturbance_nodob_still_tracks() {
    check_paper_criteria("disturbance-nodob");
}

#[test]
fn more_followers_hold_their_slots() {
    let s = load("circle").with_followers(8).unwrap();
    let m = metrics(&s);
    assert_eq!(m.robots.len(), 1 + 8 + 8);
    for (i, (dl, dphi)) in slot_error_at_end(&s, 5.0).into_iter().enumerate() {
        assert!(dl < 1e-3 && dphi < 1e-2, "RF{}: Δl {dl} Δφ {dphi}", i + 1);
    }
}

#[test]
fn same_scenario_same_bits() {
    let s = load("obstacles");
    /// The CSV's bytes, shared with the recorder's writer thread.
    #[derive(Clone, Default)]
    struct Shared(std::sync::Arc<std::sync::Mutex<Vec<u8>>>);
    impl std::io::Write for Shared {
        fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
            self.0.lock().unwrap().extend_from_slice(b);
            Ok(b.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }
    let run = || {
        let buf = Shared::default();
        {
            let mut rec = Recorder::new(&s, Some(Box::new(buf.clone()))).unwrap();
            services::inproc::run(
                &s,
                0,
                &mut rec,
                &std::sync::atomic::AtomicBool::new(false),
                0,
                &mut |_, _| {},
            )
            .unwrap();
            rec.finish().unwrap();
        }
        let bytes = buf.0.lock().unwrap().clone();
        bytes
    };
    let a = run();
    assert!(a.len() > 1_000_000);
    assert!(a == run());
}
