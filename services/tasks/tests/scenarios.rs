//! Every shipped scenario, run in process: the paper's criteria (`docs/design.md` §1) hold.

use formation_maths::control::sbc;
use formation_maths::control::wrap_angle;
use formation_tasks::inproc::Runner;
use formation_tasks::participants::team::slot;
use formation_tasks::record::{Metrics, Recorder};
use formation_tasks::scenario::Scenario;
use std::path::PathBuf;

fn load(name: &str) -> Scenario {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../configs")
        .join(format!("{name}.toml"));
    Scenario::load(&path).unwrap_or_else(|e| panic!("{e}"))
}

fn metrics(s: &Scenario) -> Metrics {
    let mut rec = Recorder::new(s, None).unwrap();
    formation_tasks::inproc::run(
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
        let leader = formation_tasks::participants::body_of(states[0]).pose;
        for (i, w) in worst.iter_mut().enumerate() {
            let f = formation_tasks::participants::body_of(states[i + 1]).pose;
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
        // the world clamps η as a motor would: this guards the clamp, not the controller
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
        f.planner = formation_maths::avoid::PlannerKind::None;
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

/// The observer judged per robot and per axis on the excess MSE the disturbance adds over the
/// undisturbed run: it cuts that excess at least tenfold (`docs/design.md` §1's aim).
#[test]
fn disturbance_observer_cuts_the_excess_tenfold_per_robot_and_axis() {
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
        for (axis, on, off, clean) in [
            ("e_x", d.mse_ex, n.mse_ex, u.mse_ex),
            ("e_y", d.mse_ey, n.mse_ey, u.mse_ey),
        ] {
            let (excess_on, excess_off) = (on - clean, off - clean);
            assert!(
                excess_off >= 10.0 * excess_on,
                "{robot} {axis}: the observer cuts the excess {excess_off} only to {excess_on}"
            );
            // the disturbance visibly hurts without the observer
            assert!(excess_off > 10.0 * clean.max(1e-12), "{robot} {axis}");
        }
    }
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

/// Runs `s` in process: its metrics and the bytes of its trajectory.csv.
fn run_with_csv(s: &Scenario) -> (Metrics, Vec<u8>) {
    let buf = Shared::default();
    let metrics = {
        let mut rec = Recorder::new(s, Some(Box::new(buf.clone()))).unwrap();
        formation_tasks::inproc::run(
            s,
            0,
            &mut rec,
            &std::sync::atomic::AtomicBool::new(false),
            0,
            &mut |_, _| {},
        )
        .unwrap();
        rec.finish().unwrap()
    };
    let bytes = buf.0.lock().unwrap().clone();
    (metrics, bytes)
}

#[test]
fn same_scenario_same_bits() {
    let s = load("obstacles");
    let (_, a) = run_with_csv(&s);
    assert!(a.len() > 1_000_000);
    assert!(a == run_with_csv(&s).1);
}

/// The goals of the tangent planner (issue 14) on scenario `name`: the slot error while
/// avoiding at most 0.45 m, no collision (body clearance > 0, two bodies never touch), the
/// wheels within their limit while avoiding, and the kinematic MSE against the detour < 1e-4.
/// Returns the metrics.
fn check_tangent_goals(name: &str) -> Metrics {
    let s = load(name);
    assert!(s
        .followers
        .iter()
        .all(|f| f.planner == formation_maths::avoid::PlannerKind::Tangent));
    let m = check_paper_criteria(name);
    for robot in ["RF1", "RF2"] {
        let r = &m.robots[robot];
        let f = r.formation.expect("a follower's formation error");
        assert!(
            f.avoiding.ticks > 500,
            "{name}: {robot} avoided on {} ticks only",
            f.avoiding.ticks
        );
        assert!(
            f.avoiding.distance.max <= 0.45,
            "{name}: {robot} left its slot by {} m while avoiding (tick {:?})",
            f.avoiding.distance.max,
            f.avoiding.distance.max_tick
        );
        let c = r.clearance.expect("clearance with obstacles");
        assert!(
            c.body.value > 0.0,
            "{name}: {robot} body touched an obstacle at tick {} ({} m)",
            c.body.tick,
            c.body.value
        );
        let wheel = f.max_abs_wheel_speed_avoiding.expect("ticks avoiding");
        assert!(
            wheel < s.wheel_limit,
            "{name}: {robot} saturated its wheels while avoiding: {wheel} rad/s"
        );
        assert!(r.mse_ex < 1e-4 && r.mse_ey < 1e-4, "{name}: {robot}");
    }
    let closest = m.closest.clone().expect("robot distances");
    assert!(
        closest.body_gap.value > 0.0,
        "{name}: {:?} came within two footprints at tick {} (gap {} m)",
        closest.body_gap_robots,
        closest.body_gap.tick,
        closest.body_gap.value
    );
    m
}

#[test]
fn tangent_planner_keeps_the_formation_on_obstacles_tangent() {
    let m = check_tangent_goals("obstacles-tangent");
    // and does so where the semicircle leaves the slot by more than twice as much
    let semicircle = metrics(&load("obstacles"));
    for robot in ["RF1", "RF2"] {
        let tangent = m.robots[robot].formation.unwrap().avoiding.distance.max;
        let arc = semicircle.robots[robot]
            .formation
            .unwrap()
            .avoiding
            .distance
            .max;
        assert!(
            2.0 * tangent <= arc,
            "{robot}: tangent {tangent}, semicircle {arc}"
        );
    }
}

#[test]
fn tangent_planner_keeps_the_formation_between_close_obstacles() {
    let s = load("obstacles-tangent-pair");
    // two obstacles of a pair stand closer along the path than one detour is long:
    // 2 (ρ √2 + blend) with ρ = radius + footprint + margin, 45° tangents and a 0.1 m blend
    let rho = s.obstacles[0].radius + s.robot.footprint + s.planner.margin;
    let detour = 2.0 * (rho * 2f64.sqrt() + 0.1);
    let gap = |a: usize, b: usize| {
        (s.obstacles[a].x - s.obstacles[b].x).hypot(s.obstacles[a].y - s.obstacles[b].y)
    };
    for pair in [0, 2, 4, 6] {
        assert!(
            gap(pair, pair + 1) < detour / 2.0,
            "pair {pair}: {}",
            gap(pair, pair + 1)
        );
    }
    check_tangent_goals("obstacles-tangent-pair");
}

/// One row of trajectory.csv, the columns the summary is made from.
struct Row {
    tick: u64,
    t: f64,
    robot: String,
    x: f64,
    y: f64,
    theta: f64,
    omega: [f64; 2],
    e: [f64; 2],
    eta_ref: [f64; 2],
    offset: [f64; 2],
}

fn parse_csv(bytes: &[u8]) -> Vec<Row> {
    let text = std::str::from_utf8(bytes).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (tick, t, robot) = (col("tick"), col("t"), col("robot"));
    let [x, y, theta, wr, wl, ex, ey, er, el, ox, oy] = [
        "x",
        "y",
        "theta",
        "omega_r",
        "omega_l",
        "e_x",
        "e_y",
        "eta_ref_r",
        "eta_ref_l",
        "offset_x",
        "offset_y",
    ]
    .map(col);
    lines
        .map(|line| {
            let v: Vec<&str> = line.split(',').collect();
            let f = |i: usize| v[i].parse::<f64>().unwrap();
            Row {
                tick: v[tick].parse().unwrap(),
                t: f(t),
                robot: v[robot].to_string(),
                x: f(x),
                y: f(y),
                theta: f(theta),
                omega: [f(wr), f(wl)],
                e: [f(ex), f(ey)],
                eta_ref: [f(er), f(el)],
                offset: [f(ox), f(oy)],
            }
        })
        .collect()
}

/// Maximum (first tick reaching it) and RMS of (tick, value) pairs.
fn max_rms(values: &[(u64, f64)]) -> (f64, Option<u64>, f64) {
    let mut best: Option<(u64, f64)> = None;
    for &(k, v) in values {
        if best.is_none_or(|(_, b)| v > b) {
            best = Some((k, v));
        }
    }
    let rms = (values.iter().map(|(_, v)| v * v).sum::<f64>() / values.len().max(1) as f64).sqrt();
    (best.map_or(0.0, |b| b.1), best.map(|b| b.0), rms)
}

fn assert_close(what: &str, ours: f64, summary: f64) {
    assert!(
        (ours - summary).abs() <= 1e-9 * summary.abs() + 1e-15,
        "{what}: recomputed {ours}, summary {summary}"
    );
}

/// Every new figure of the summary, recomputed from trajectory.csv alone (and the scenario's
/// obstacles, slots, d and footprint) with formulas written out here.
#[test]
fn summary_figures_recomputed_from_trajectory_csv() {
    let s = load("obstacles-tangent");
    let (m, csv) = run_with_csv(&s);
    let rows = parse_csv(&csv);
    let (d, foot) = (s.robot.d, s.robot.footprint);
    let p_of = |r: &Row| (r.x + d * r.theta.cos(), r.y + d * r.theta.sin());
    let by_robot = |name: &str| -> Vec<&Row> { rows.iter().filter(|r| r.robot == name).collect() };
    let leader = by_robot("RL");
    assert_eq!(leader.len() as u64, m.ticks);
    let edge = |px: f64, py: f64| {
        s.obstacles
            .iter()
            .map(|o| (px - o.x).hypot(py - o.y) - o.radius)
            .fold(f64::INFINITY, f64::min)
    };
    for name in ["RL", "RV1", "RV2", "RF1", "RF2"] {
        let rs = by_robot(name);
        let r = &m.robots[name];
        // MSE over the first second and the rest
        for (part, summary) in [(true, r.mse_first_second), (false, r.mse_rest)] {
            let sel: Vec<&&Row> = rs.iter().filter(|x| (x.t < 1.0) == part).collect();
            let mse = |f: &dyn Fn(&Row) -> f64| {
                sel.iter().map(|x| f(x).powi(2)).sum::<f64>() / sel.len() as f64
            };
            assert_eq!(summary.ticks, sel.len() as u64);
            assert_close(&format!("{name} mse e_x"), mse(&|x| x.e[0]), summary.ex);
            assert_close(&format!("{name} mse e_y"), mse(&|x| x.e[1]), summary.ey);
            assert_close(
                &format!("{name} mse e_ωR"),
                mse(&|x| x.eta_ref[0] - x.omega[0]),
                summary.ewr,
            );
            assert_close(
                &format!("{name} mse e_ωL"),
                mse(&|x| x.eta_ref[1] - x.omega[1]),
                summary.ewl,
            );
        }
        // clearances from the body and from P, with the tick
        let clear = r.clearance.unwrap();
        let body: Vec<(u64, f64)> = rs
            .iter()
            .map(|x| (x.tick, -(edge(x.x, x.y) - foot)))
            .collect();
        let point: Vec<(u64, f64)> = rs
            .iter()
            .map(|x| {
                let (px, py) = p_of(x);
                (x.tick, -edge(px, py))
            })
            .collect();
        let (b, bt, _) = max_rms(&body);
        let (p, pt, _) = max_rms(&point);
        assert_close(&format!("{name} body clearance"), -b, clear.body.value);
        assert_close(&format!("{name} P clearance"), -p, clear.point_p.value);
        assert_eq!(
            (bt, pt),
            (Some(clear.body.tick), Some(clear.point_p.tick)),
            "{name}"
        );
        // the obstacle nearest the body at that tick
        let x = rs.iter().find(|x| x.tick == clear.body.tick).unwrap();
        let nearest = (0..s.obstacles.len())
            .min_by(|&a, &b| {
                let at = |i: usize| {
                    let o = &s.obstacles[i];
                    (x.x - o.x).hypot(x.y - o.y) - o.radius
                };
                at(a).total_cmp(&at(b))
            })
            .unwrap();
        assert_eq!(nearest, clear.body_obstacle, "{name}");
        if name == "RL" {
            continue;
        }
        // the slot error, whole run, avoiding (offset not zero) and otherwise
        let i: usize = name[2..].parse::<usize>().unwrap() - 1;
        let (l_r, phi_r) = (s.followers[i].l, s.followers[i].phi);
        let mut sets: [Vec<[(u64, f64); 3]>; 3] = Default::default();
        for (x, lead) in rs.iter().zip(&leader) {
            assert_eq!(x.tick, lead.tick);
            let (px, py) = p_of(x);
            let (dx, dy) = (px - lead.x, py - lead.y);
            let a = lead.theta + phi_r;
            let dist = (px - lead.x - l_r * a.cos()).hypot(py - lead.y - l_r * a.sin());
            let dl = (dx.hypot(dy) - l_r).abs();
            let dphi = wrap_angle(dy.atan2(dx) - lead.theta - phi_r).abs();
            let sample = [(x.tick, dist), (x.tick, dl), (x.tick, dphi)];
            let avoiding = x.offset != [0.0, 0.0];
            sets[0].push(sample);
            sets[if avoiding { 1 } else { 2 }].push(sample);
        }
        let f = r.formation.unwrap();
        if name.starts_with("RF") {
            assert!(!sets[1].is_empty(), "{name} never avoided");
        }
        for (set, summary) in sets.iter().zip([f.all, f.avoiding, f.otherwise]) {
            assert_eq!(summary.ticks, set.len() as u64, "{name}");
            for (j, stats) in [summary.distance, summary.l, summary.phi]
                .into_iter()
                .enumerate()
            {
                let column: Vec<(u64, f64)> = set.iter().map(|e| e[j]).collect();
                let (max, tick, rms) = max_rms(&column);
                assert_close(&format!("{name} slot error {j} max"), max, stats.max);
                // the maximum may be reached at two ticks within rounding: compare the value there
                if tick != stats.max_tick {
                    let at = column
                        .iter()
                        .find(|(k, _)| Some(*k) == stats.max_tick)
                        .unwrap();
                    assert_close(&format!("{name} slot error {j} at its tick"), at.1, max);
                }
                assert_close(&format!("{name} slot error {j} rms"), rms, stats.rms);
            }
        }
        if name.starts_with("RF") {
            let v = r.against_virtual.unwrap();
            let n = rs.len() as f64;
            let ev = |k: usize| {
                rs.iter()
                    .map(|x| (x.e[k] - x.offset[k]).powi(2))
                    .sum::<f64>()
                    / n
            };
            assert_close(&format!("{name} MSE against RV e_x"), ev(0), v.mse_ex);
            assert_close(&format!("{name} MSE against RV e_y"), ev(1), v.mse_ey);
            let wheel = rs
                .iter()
                .filter(|x| x.offset != [0.0, 0.0])
                .map(|x| x.omega[0].abs().max(x.omega[1].abs()))
                .fold(0.0, f64::max);
            assert_close(
                &format!("{name} wheel speed while avoiding"),
                wheel,
                f.max_abs_wheel_speed_avoiding.unwrap(),
            );
        } else {
            assert!(r.against_virtual.is_none());
        }
    }
    // the closest two physical robots came, body and P
    let physical = ["RL", "RF1", "RF2"].map(by_robot);
    let mut gap: Option<(f64, u64, [&str; 2])> = None;
    let mut pdist: Option<(f64, u64, [&str; 2])> = None;
    // each robot's own closest: gap, tick, the other robot
    let mut own: [Option<(f64, u64, &str)>; 3] = [None; 3];
    for tick in 0..leader.len() {
        let at: Vec<&Row> = physical.iter().map(|rows| rows[tick]).collect();
        for a in 0..3 {
            for b in a + 1..3 {
                let (ra, rb) = (at[a], at[b]);
                let names = [ra.robot.as_str(), rb.robot.as_str()];
                let g = (ra.x - rb.x).hypot(ra.y - rb.y) - 2.0 * foot;
                let (pa, pb) = (p_of(ra), p_of(rb));
                let pd = (pa.0 - pb.0).hypot(pa.1 - pb.1);
                if gap.is_none_or(|(v, _, _)| g < v) {
                    gap = Some((g, ra.tick, names));
                }
                for (me, other) in [(a, names[1]), (b, names[0])] {
                    if own[me].is_none_or(|(v, _, _)| g < v) {
                        own[me] = Some((g, ra.tick, other));
                    }
                }
                if pdist.is_none_or(|(v, _, _)| pd < v) {
                    pdist = Some((pd, ra.tick, names));
                }
            }
        }
    }
    for (name, own) in ["RL", "RF1", "RF2"].into_iter().zip(own) {
        let (g, tick, other) = own.unwrap();
        let summary = m.robots[name].closest_robot.clone().unwrap();
        assert_close(&format!("{name} own body gap"), g, summary.body_gap.value);
        assert_eq!(
            (tick, other),
            (summary.body_gap.tick, summary.robot.as_str())
        );
    }
    for name in ["RV1", "RV2"] {
        assert!(m.robots[name].closest_robot.is_none(), "{name}: virtual");
    }
    let closest = m.closest.unwrap();
    let (g, gt, gn) = gap.unwrap();
    let (pd, pt, pn) = pdist.unwrap();
    assert_close("body gap", g, closest.body_gap.value);
    assert_close("P distance", pd, closest.point_p.value);
    assert_eq!(
        (gt, gn.map(String::from)),
        (closest.body_gap.tick, closest.body_gap_robots)
    );
    assert_eq!(
        (pt, pn.map(String::from)),
        (closest.point_p.tick, closest.point_p_robots)
    );
}
