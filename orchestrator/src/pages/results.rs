//! `formation results`: runs every paper scenario in process and writes `docs/results.md`:
//! what matches the paper's set-up and what does not, our MSE beside the paper's (from rest and
//! moving, whole run, first second and rest), the observer per robot and axis, the three
//! planners side by side (table and `figures/planners.png`), the stability check of the literal
//! eq 2, and the choices made where the paper is silent. Nothing in it is typed by hand.

use crate::commands::run::{load, run_inproc, run_inproc_recorded};
use crate::pages::paper;
use anyhow::{Context, Result};
use clap::Args;
use formation_maths::control::ctc::DerivativeForm;
use formation_maths::reference::Reference;
use formation_tasks::record::{Frame, FrameSink, Metrics, Mse, RobotSummary};
use formation_tasks::scenario::{Scenario, StartError};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Mutex};

#[derive(Args, Debug)]
pub struct ResultsArgs {
    /// Where to write the page.
    #[arg(long, default_value = "docs/results.md")]
    pub out: PathBuf,
}

fn sci(v: f64) -> String {
    format!("{v:.3e}")
}

fn physical(m: &Metrics) -> impl Iterator<Item = (&String, &RobotSummary)> {
    let mut v: Vec<_> = m.robots.iter().collect();
    v.sort_by_key(|(name, _)| robot_order(name));
    v.into_iter()
}

/// RL, RV1, RV2 …, RF1, RF2 … in numeric order.
fn robot_order(name: &str) -> (u8, u32) {
    let role = match &name[..2.min(name.len())] {
        "RL" => 0,
        "RV" => 1,
        _ => 2,
    };
    (
        role,
        name.get(2..).and_then(|n| n.parse().ok()).unwrap_or(0),
    )
}

/// The reference as a formula.
fn reference_text(r: &Reference) -> String {
    match r {
        Reference::Circle { radius, rate, .. } => {
            format!("x = {radius} cos({rate} t), y = {radius} sin({rate} t)")
        }
        Reference::Eight { ax, ay, wx, wy, .. } => {
            format!("x = {ax} sin({wx} t), y = {ay} sin({wy} t)")
        }
        Reference::Waypoints { points, speed } => {
            format!("{} waypoints at {speed} m/s", points.len())
        }
    }
}

/// A start error as text, or None when it is zero.
fn start_text(e: &StartError) -> Option<String> {
    let mut parts = Vec::new();
    for (axis, v) in [("x", e.x), ("y", e.y)] {
        if v != 0.0 {
            parts.push(format!("{axis} {v} m"));
        }
    }
    if e.theta != 0.0 {
        parts.push(format!("θ {:.0}°", e.theta.to_degrees()));
    }
    (!parts.is_empty()).then(|| parts.join(", "))
}

/// Our set-up of `s`, in the terms of the paper's.
fn our_setup(s: &Scenario) -> String {
    let mut errors = Vec::new();
    if let Some(e) = start_text(&s.leader.initial_error) {
        errors.push(format!("RL {e}"));
    }
    for (i, f) in s.followers.iter().enumerate() {
        if let Some(e) = start_text(&f.virtual_initial_error) {
            errors.push(format!("RV{} {e}", i + 1));
        }
        if let Some(e) = start_text(&f.initial_error) {
            errors.push(format!("RF{} {e} from its RV", i + 1));
        }
    }
    let planners: Vec<String> = s
        .followers
        .iter()
        .map(|f| format!("{:?}", f.planner).to_lowercase())
        .collect();
    format!(
        "{}; {} s; {}; initial errors: {}; ±{} rad/s; {}; {}",
        reference_text(&s.reference),
        s.duration,
        if s.at_rest {
            "from rest"
        } else {
            "moving with the reference"
        },
        if errors.is_empty() {
            "none".to_string()
        } else {
            errors.join("; ")
        },
        s.wheel_limit,
        if s.obstacles.is_empty() {
            "no obstacles".to_string()
        } else {
            format!(
                "{} obstacles, planner {}",
                s.obstacles.len(),
                planners.join("/")
            )
        },
        match &s.disturbance {
            Some(d) => format!("disturbance on {}", d.robots.join(", ")),
            None => "no disturbance".to_string(),
        }
    )
}

fn setup_table(out: &mut String, runs: &[Run]) {
    out.push_str(
        "\n## Set-up against the paper's\n\n\
         What the paper states of each test beside what we run. The paper gives no run length \
         and no start state; every run below is shown started from rest (the shipped \
         `at_rest = true`) and started with the wheels turning at the speeds that keep the \
         error-free start on its reference (`at_rest = false`).\n\n\
         | scenario | the paper | ours | matches | differs |\n|---|---|---|---|---|\n",
    );
    for r in runs {
        let setup = paper::setup(r.name);
        let _ = writeln!(
            out,
            "| {} | {} | {} | {} | {} |",
            r.name,
            setup
                .as_ref()
                .map_or("not a test of the paper", |p| p.paper),
            our_setup(&r.scenario),
            setup.as_ref().map_or("–", |p| p.matches),
            setup.as_ref().map_or("–", |p| p.differs),
        );
    }
}

/// The four MSE of a robot over the whole run.
fn whole(r: &RobotSummary) -> [f64; 4] {
    [r.mse_ex, r.mse_ey, r.mse_ewr, r.mse_ewl]
}

fn parts(m: &Mse) -> [f64; 4] {
    [m.ex, m.ey, m.ewr, m.ewl]
}

/// Both starts of a scenario.
struct Run {
    name: &'static str,
    scenario: Scenario,
    at_rest: Metrics,
    moving: Metrics,
}

fn tracking_table(out: &mut String, r: &Run) {
    let s = &r.scenario;
    let _ = writeln!(
        out,
        "\n### {}\n\n{}. {} ticks of {} s, wheel limit ±{} rad/s.\n",
        r.name,
        s.description.trim_end_matches('.'),
        r.at_rest.ticks,
        s.dt,
        s.wheel_limit
    );
    out.push_str(
        "| robot | MSE of | paper | from rest: run | 0–1 s | 1 s–end | moving: run | 0–1 s | 1 s–end |\n\
         |---|---|---|---|---|---|---|---|---|\n",
    );
    for (robot, rest) in physical(&r.at_rest) {
        let moving = &r.moving.robots[robot];
        let p = paper::values(r.name, robot);
        let columns = [
            whole(rest),
            parts(&rest.mse_first_second),
            parts(&rest.mse_rest),
            whole(moving),
            parts(&moving.mse_first_second),
            parts(&moving.mse_rest),
        ];
        for (q, label) in ["e_x", "e_y", "e_ωR", "e_ωL"].iter().enumerate() {
            let _ = write!(
                out,
                "| {robot} | {label} | {} |",
                p[q].map_or("–".to_string(), sci)
            );
            for c in &columns {
                let _ = write!(out, " {} |", sci(c[q]));
            }
            out.push('\n');
        }
    }
    out.push_str(
        "\n| robot | max abs wheel speed from rest / moving (rad/s) | min clearance of the body from rest (m, at t) | of P (m) | MSE e_x, e_y < 1e-4 from rest / moving |\n\
         |---|---|---|---|---|\n",
    );
    for (robot, rest) in physical(&r.at_rest) {
        let moving = &r.moving.robots[robot];
        let ok = |m: &RobotSummary| {
            if robot.starts_with("RV") {
                "(virtual)"
            } else if m.mse_ex < 1e-4 && m.mse_ey < 1e-4 {
                "yes"
            } else {
                "**no**"
            }
        };
        let (body, point) = rest
            .clearance
            .map_or(("–".to_string(), "–".to_string()), |c| {
                (
                    format!("{:.3} ({:.2} s)", c.body.value, c.body.tick as f64 * s.dt),
                    format!("{:.3}", c.point_p.value),
                )
            });
        let _ = writeln!(
            out,
            "| {robot} | {:.2} / {:.2} | {body} | {point} | {} / {} |",
            rest.max_abs_wheel_speed,
            moving.max_abs_wheel_speed,
            ok(rest),
            ok(moving)
        );
    }
}

/// Runs `s` from rest and moving.
fn both_starts(name: &'static str, stop: &AtomicBool) -> Result<Run> {
    let (s, _) = load(name, None)?;
    eprintln!("running {name} …");
    let mut rest = s.clone();
    rest.at_rest = true;
    let mut moving = s.clone();
    moving.at_rest = false;
    Ok(Run {
        name,
        at_rest: run_inproc(&rest, None, stop)?.0,
        moving: run_inproc(&moving, None, stop)?.0,
        scenario: s,
    })
}

fn find<'a>(runs: &'a [Run], name: &str) -> Result<&'a Run> {
    runs.iter()
        .find(|r| r.name == name)
        .with_context(|| format!("{name} scenario missing"))
}

/// The observer judged per robot and per axis on the excess over an undisturbed run.
fn observer_section(out: &mut String, runs: &[Run], stop: &AtomicBool) -> Result<()> {
    let dist = find(runs, "disturbance")?;
    let with_dob = &dist.at_rest;
    let without_dob = &find(runs, "disturbance-nodob")?.at_rest;
    let mut clean = dist.scenario.clone();
    clean.disturbance = None;
    let (undisturbed, _) = run_inproc(&clean, None, stop)?;
    out.push_str(
        "\n## Disturbance observer\n\n\
         `disturbance` (observer on) and `disturbance-nodob` (off) against the same scenario \
         with the disturbance removed, from rest. The observer is judged per robot and per axis \
         on the excess MSE the disturbance adds over the undisturbed run: excess = MSE − MSE \
         undisturbed, and the aim is that the observer cuts it at least tenfold.\n\n\
         | robot | axis | undisturbed | observer on | observer off | off ÷ on (MSE) | excess on | excess off | off ÷ on (excess) | ≥ 10× |\n\
         |---|---|---|---|---|---|---|---|---|---|\n",
    );
    let mut missed = Vec::new();
    for robot in ["RL", "RF1", "RF2"] {
        let (u, d, n) = (
            &undisturbed.robots[robot],
            &with_dob.robots[robot],
            &without_dob.robots[robot],
        );
        for (axis, (u, d, n)) in [
            ("e_x", (u.mse_ex, d.mse_ex, n.mse_ex)),
            ("e_y", (u.mse_ey, d.mse_ey, n.mse_ey)),
        ] {
            let (on, off) = (d - u, n - u);
            let ratio = off / on;
            let met = on <= 0.0 || ratio >= 10.0;
            if !met {
                missed.push(format!("{robot} {axis} ({ratio:.1}×)"));
            }
            let _ = writeln!(
                out,
                "| {robot} | {axis} | {} | {} | {} | {:.1} | {} | {} | {} | {} |",
                sci(u),
                sci(d),
                sci(n),
                n / d,
                sci(on),
                sci(off),
                if on <= 0.0 {
                    "no excess left".to_string()
                } else {
                    format!("{ratio:.1}")
                },
                if met { "yes" } else { "**no**" }
            );
        }
    }
    let off_within = ["RL", "RF1", "RF2"].iter().all(|r| {
        let (u, n) = (&undisturbed.robots[*r], &without_dob.robots[*r]);
        (n.mse_ex - u.mse_ex).abs() <= 1e-3 && (n.mse_ey - u.mse_ey).abs() <= 1e-3
    });
    if off_within {
        out.push_str(
            "\nThe paper's own criterion, MSE within 0.001 of the undisturbed run, is not used: \
             at these magnitudes the run without the observer meets it too, so it cannot tell \
             the observer's work.\n",
        );
    }
    if missed.is_empty() {
        out.push_str(
            "\nOn the excess the tenfold aim is met on every robot and axis. Read from the MSE \
             itself (off ÷ on), an axis whose undisturbed run already has an error of the size \
             the observer leaves looks cut less than it is.\n",
        );
    } else {
        let _ = writeln!(out, "\nThe tenfold aim is missed on {}.", missed.join(", "));
    }
    let mut start_error = dist.scenario.clone();
    for f in &mut start_error.followers {
        f.initial_error.x = 0.25;
    }
    let (se, _) = run_inproc(&start_error, None, stop)?;
    let _ = writeln!(
        out,
        "\nThe disturbance scenarios start each follower on its virtual robot (the virtual robots \
         keep the 0.25 m start error). Also giving the followers a 0.25 m start error, as in \
         `obstacles`, costs more than the disturbance does under the ±35 rad/s limit: RF1 then \
         reaches MSE e_x = {} and RF2 {}, over the 1e-4 criterion: with the wheels limited to \
         ±35 rad/s the follower cannot close a 0.25 m sideways error quickly.",
        sci(se.robots["RF1"].mse_ex),
        sci(se.robots["RF2"].mse_ex),
    );
    Ok(())
}

/// The planner scenarios compared, the paper's two first.
const PLANNERS: [(&str, &str); 4] = [
    ("obstacles", "semicircle"),
    ("obstacles-halfsquare", "half square"),
    ("obstacles-tangent", "tangent"),
    ("obstacles-tangent-pair", "tangent, close pairs"),
];

/// The tangent planner's goal on the slot error while avoiding (m).
const SLOT_GOAL: f64 = 0.45;

/// Each follower's distance from its slot point at every tick, for the planners' figure.
#[derive(Clone, Default)]
struct SlotTrace {
    slots: Vec<formation_maths::control::sbc::Separation>,
    d: f64,
    /// Per follower.
    distance: Arc<Mutex<Vec<Vec<f64>>>>,
}

impl FrameSink for SlotTrace {
    fn frame(&mut self, frame: &Frame<'_>) -> std::io::Result<()> {
        let states: Vec<_> = frame.states().collect();
        let Some(leader) = states.first() else {
            return Ok(());
        };
        let leader = formation_tasks::participants::body_of(leader).pose;
        let mut distance = self.distance.lock().unwrap_or_else(|e| e.into_inner());
        distance.resize(self.slots.len(), Vec::new());
        for ((slot, out), f) in self.slots.iter().zip(distance.iter_mut()).zip(&states[1..]) {
            let p = formation_tasks::participants::body_of(f)
                .pose
                .point_p(self.d);
            out.push((p - formation_maths::control::sbc::slot_point(&leader, *slot)).norm());
        }
        Ok(())
    }

    fn finish(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

/// A planner scenario's metrics and its followers' slot distance over time.
struct PlannerRun {
    label: &'static str,
    scenario: Scenario,
    metrics: Metrics,
    distance: Vec<Vec<f64>>,
}

fn planner_runs(stop: &AtomicBool) -> Result<Vec<PlannerRun>> {
    let mut runs = Vec::new();
    for (name, label) in PLANNERS {
        let (s, _) = load(name, None)?;
        eprintln!("running {name} …");
        let trace = SlotTrace {
            slots: (0..s.followers.len())
                .map(|i| formation_tasks::participants::team::slot(&s, i))
                .collect(),
            d: s.robot.d,
            distance: Arc::default(),
        };
        let (metrics, _) =
            run_inproc_recorded(&s, None, None, vec![Box::new(trace.clone())], true, stop)?;
        let distance =
            std::mem::take(&mut *trace.distance.lock().unwrap_or_else(|e| e.into_inner()));
        runs.push(PlannerRun {
            label,
            scenario: s,
            metrics,
            distance,
        });
    }
    Ok(runs)
}

fn planners_section(out: &mut String, runs: &[PlannerRun], figure: &str) {
    out.push_str(
        "\n## The three planners\n\n\
         The `obstacles` scenario with each planner (`obstacles-tangent` differs from \
         `obstacles` only in the planner), and the tangent planner where the two obstacles of a \
         pair stand closer along the path than one detour is long (`obstacles-tangent-pair`). \
         Slot error = distance of the follower's P from its slot point behind the leader's \
         pose; \"avoiding\" = the ticks on which the planner's offset H is not zero. The \
         kinematic MSE is measured against the detour (the paper's measure, reference point − \
         P) and against the virtual robot (P_V − P). Clearances are from the body (the \
         footprint disc, `[robot] footprint` = 0.15 m, around the axle midpoint) and from P. \
         The tangent planner's goals: slot error while avoiding ≤ 0.45 m (half the \
         semicircle's), body clearance > 0, bodies never touching, wheel speeds within the \
         limit while avoiding, MSE against the detour < 1e-4.\n\n\
         | planner | follower | slot error while avoiding: max (at t) / RMS (m) | max abs Δl / Δφ avoiding (m / rad) | slot error otherwise: max (at t) / RMS (m) | MSE against the detour e_x / e_y | MSE against RV e_x / e_y | min clearance body (at t) / P (m) | max abs wheel speed avoiding (rad/s) | slot error ≤ 0.45 m |\n\
         |---|---|---|---|---|---|---|---|---|---|\n",
    );
    for run in runs {
        let dt = run.scenario.dt;
        for i in 1..=run.scenario.followers.len() {
            let robot = format!("RF{i}");
            let r = &run.metrics.robots[&robot];
            let (Some(f), Some(v), Some(c)) = (r.formation, r.against_virtual, r.clearance) else {
                continue;
            };
            let a = f.avoiding;
            let _ = writeln!(
                out,
                "| {} | {robot} | {:.3} ({:.1} s) / {:.3} | {:.3} / {:.3} | {:.3} ({:.1} s) / {:.3} | {} / {} | {} / {} | {:.3} ({:.1} s) / {:.3} | {} | {} |",
                run.label,
                a.distance.max,
                a.distance.max_tick.map_or(f64::NAN, |k| k as f64 * dt),
                a.distance.rms,
                a.l.max,
                a.phi.max,
                f.otherwise.distance.max,
                f.otherwise.distance.max_tick.map_or(f64::NAN, |k| k as f64 * dt),
                f.otherwise.distance.rms,
                sci(r.mse_ex),
                sci(r.mse_ey),
                sci(v.mse_ex),
                sci(v.mse_ey),
                c.body.value,
                c.body.tick as f64 * dt,
                c.point_p.value,
                f.max_abs_wheel_speed_avoiding.map_or("–".to_string(), |w| format!("{w:.1}")),
                if a.distance.max <= SLOT_GOAL { "yes" } else { "**no**" },
            );
        }
    }
    out.push_str("\nThe closest two robots came, in each run:\n\n| planner | body gap (m) | robots | at t (s) | between the points P (m) |\n|---|---|---|---|---|\n");
    for run in runs {
        if let Some(c) = &run.metrics.closest {
            let _ = writeln!(
                out,
                "| {} | {:.3} | {} | {:.2} | {:.3} |",
                run.label,
                c.body_gap.value,
                c.body_gap_robots.join(", "),
                c.body_gap.tick as f64 * run.scenario.dt,
                c.point_p.value
            );
        }
    }
    let _ = writeln!(
        out,
        "\nEach of these runs starts with a 0.25 m error of every RV and RF, which is where the \
         slot error outside avoidance is largest. The tangent planner keeps its reference \
         footprint + margin from the edge; the body, a disc around the axle midpoint, comes at \
         worst {:.1} mm closer than the margin on these two scenarios, because on the arc the \
         heading turns off P's path (by about atan(dω/v)), swinging the axle towards the \
         obstacle. That is measured here only: elsewhere the body comes far closer or collides \
         (obstacles on alternating sides, on both sides of a path, larger radii; the planner \
         ignores the other robots), see docs/avoidance.md, \"Where it fails\".\n\n\
         ![slot error of each planner]({figure})",
        1e3 * tangent_deficit(runs)
    );
}

/// How much closer than `planner.margin` the body of a follower with the tangent planner came
/// to an obstacle, at worst (m).
fn tangent_deficit(runs: &[PlannerRun]) -> f64 {
    runs.iter()
        .filter(|r| r.label.starts_with("tangent"))
        .flat_map(|r| {
            r.metrics
                .robots
                .values()
                .filter(|v| v.against_virtual.is_some())
                .filter_map(|v| v.clearance)
                .map(|c| r.scenario.planner.margin - c.body.value)
        })
        .fold(0.0, f64::max)
}

/// planners.png: each follower's slot distance over time under each planner of `runs`
/// (the paper's two and the tangent on `obstacles`).
fn planners_figure(file: &Path, runs: &[PlannerRun]) -> crate::pages::plot::DrawResult {
    use plotters::prelude::*;
    let runs: Vec<&PlannerRun> = runs.iter().take(3).collect();
    let followers = runs.first().map_or(0, |r| r.distance.len());
    let root =
        BitMapBackend::new(file, (1200, 40 + 300 * followers.max(1) as u32)).into_drawing_area();
    root.fill(&WHITE)?;
    let (head, body) = root.split_vertically(40);
    head.titled(
        "obstacles: distance of each follower's P from its slot point, by planner",
        ("sans-serif", 24),
    )?;
    let v1 = runs
        .iter()
        .flat_map(|r| r.distance.iter().flatten().copied())
        .fold(SLOT_GOAL, f64::max)
        * 1.05;
    for (i, area) in body.split_evenly((followers.max(1), 1)).iter().enumerate() {
        let t1 = runs.first().map_or(1.0, |r| r.scenario.duration);
        let mut chart = ChartBuilder::on(area)
            .caption(format!("RF{}", i + 1), ("sans-serif", 18))
            .margin(8)
            .x_label_area_size(35)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..t1, 0.0..v1)?;
        chart
            .configure_mesh()
            .x_desc("t (s)")
            .y_desc("m")
            .label_style(("sans-serif", 14))
            .light_line_style(WHITE)
            .draw()?;
        for (j, run) in runs.iter().enumerate() {
            let c = crate::pages::plot::TAB10[j];
            let dt = run.scenario.dt;
            if let Some(d) = run.distance.get(i) {
                chart
                    .draw_series(LineSeries::new(
                        d.iter().enumerate().map(|(k, v)| (k as f64 * dt, *v)),
                        c.stroke_width(1),
                    ))?
                    .label(run.label)
                    .legend(crate::pages::plot::line_mark(c));
            }
        }
        let grey = RGBColor(90, 90, 90);
        chart
            .draw_series(DashedLineSeries::new(
                [(0.0, SLOT_GOAL), (t1, SLOT_GOAL)],
                8,
                6,
                grey.stroke_width(1),
            ))?
            .label("tangent goal 0.45 m")
            .legend(crate::pages::plot::line_mark(grey));
        crate::pages::plot::legend(&mut chart, 14, false)?;
    }
    root.present()?;
    Ok(())
}

/// The literal discretisation of eq 2 against ours, on the paper's gain sets.
fn literal_eq2_section(out: &mut String, runs: &[Run], stop: &AtomicBool) -> Result<()> {
    out.push_str(
        "\n## The paper's gains under a 10 ms zero-order hold\n\n\
         With ė taken as a backward difference of e (the literal eq 2), the wheel loop's \
         characteristic is z² − (1 − K_p·dt − K_d) z − K_d, unstable once K_d > 1 − K_p·dt/2. \
         Our CTC resolves ė = η̇_r − η̇ in closed form instead (`docs/design.md` §1, `control/ctc.rs`), \
         with which every paper gain set above is stable and no other set is needed. The same \
         scenarios with the literal form, from rest:\n\n\
         | scenario | robot | K_p | K_d | 1 − K_p·dt/2 | MSE e_x (resolved) | MSE e_x (backward difference) | MSE e_ωR (backward difference) |\n\
         |---|---|---|---|---|---|---|---|\n",
    );
    for name in ["eight", "circle"] {
        let run = find(runs, name)?;
        let s = &run.scenario;
        let mut literal = s.clone();
        literal.ctc_derivative = DerivativeForm::BackwardDifference;
        let (lm, _) = run_inproc(&literal, None, stop)?;
        for (i, robot) in ["RL", "RF1", "RF2"].iter().enumerate() {
            let (kp, kd) = if i == 0 {
                (s.leader.gains.kp, s.leader.gains.kd)
            } else {
                (s.followers[i - 1].gains.kp, s.followers[i - 1].gains.kd)
            };
            let _ = writeln!(
                out,
                "| {name} | {robot} | {kp} | {kd} | {:.2} | {} | {} | {} |",
                1.0 - kp * s.dt / 2.0,
                sci(run.at_rest.robots[*robot].mse_ex),
                sci(lm.robots[*robot].mse_ex),
                sci(lm.robots[*robot].mse_ewr),
            );
        }
    }
    out.push_str(
        "\nAn RMS wheel error above the ±100 rad/s limit means the literal form's wheel loop \
         oscillates from limit to limit; the motors' clamp keeps the robot near its path, but no \
         motor would survive it.\n",
    );
    Ok(())
}

pub fn main(args: ResultsArgs, stop: &AtomicBool) -> Result<()> {
    let names = [
        "eight",
        "circle",
        "obstacles",
        "obstacles-halfsquare",
        "disturbance",
        "disturbance-nodob",
    ];
    let mut out = String::new();
    out.push_str(
        "# Results against the paper\n\n\
         Generated by `formation results` (in-process runs of the scenarios in `configs/`); do not \
         edit by hand. MSE is the mean over the ticks of the squared error: kinematic error = \
         reference point − P (m), wheel error = η_r − η (rad/s); the paper's value is given \
         where it has one. Virtual robots (RV) are listed for completeness: they are not \
         physical, so obstacles and the 1e-4 criterion do not apply to them.\n",
    );
    let mut runs = Vec::new();
    for name in names {
        runs.push(both_starts(name, stop)?);
    }
    setup_table(&mut out, &runs);
    out.push_str(
        "\n## Tracking\n\n\
         Each MSE over the whole run, over its first second (0 ≤ t < 1 s) and over the rest, \
         started from rest and moving. A start from rest puts most of the wheel error into the \
         first second: the wheels must spin up to the reference's speed at once.\n",
    );
    for run in &runs {
        tracking_table(&mut out, run);
    }
    observer_section(&mut out, &runs, stop)?;
    let planners = planner_runs(stop)?;
    let figure = "figures/planners.png";
    planners_section(&mut out, &planners, figure);
    literal_eq2_section(&mut out, &runs, stop)?;
    out.push_str(CHOICES);
    let dir = args.out.parent().unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir.join("figures"))?;
    crate::pages::plot::register_font();
    let figure_file = dir.join(figure);
    crate::run::folder::write_with(&figure_file, |tmp| {
        planners_figure(tmp, &planners).map_err(|e| anyhow::anyhow!("drawing: {e}"))
    })?;
    crate::run::folder::write_file(&args.out, out.as_bytes())?;
    crate::say!("wrote {} and {}", args.out.display(), figure_file.display());
    Ok(())
}

const CHOICES: &str = "
## Choices where the paper is silent

| what | our choice | where |
|---|---|---|
| eight reference | x = 4 sin(t/20), y = 2 sin(t/10), one period (126 s) | `configs/eight.toml` |
| circle reference | x = 4 cos(t/20), y = 4 sin(t/20): the paper's \"4 sin, 4 sin\" is a straight line, a typo | `configs/circle.toml` |
| run length | 126 s, one lap of either reference | every config |
| eq 5 | the y term lacks d sin θ_V in the paper; restored, so l is the distance from the leader's axle midpoint to the virtual robot's point P | `control/sbc.rs` |
| SBC gains | k1 = k2 = 5 | `[sbc]` |
| virtual robots' CTC gains | the leader's, as the paper says for RV | `Scenario::virtual_gains` |
| RF2 on the circle | the paper gives RF1's set only; RF2 uses it | `configs/circle.toml` |
| start | the leader's P on the reference at t = 0, heading along it; each virtual robot in its slot with the leader's heading; each follower on its virtual robot; then each robot's `initial_error`. The shipped configs start at rest (`at_rest = true`): the paper's peak error at t = 0.02 s (Fig. 8) points to a start from rest. `at_rest = false` starts the wheels at the speeds that keep the error-free start on its reference; the tables above show both | `participants/team.rs` |
| footprint | the robot's body is a disc of radius 0.15 m around the axle midpoint (it holds the wheels at ±b and P at d); body clearance = axle-midpoint clearance − footprint, body gap = axle distance − 2 footprints | `[robot] footprint` |
| slot error | distance of P from the slot point behind the leader's axle midpoint, and abs(l − l^r), abs(φ − φ^r) with l, φ from positions (eqs 5–6); \"avoiding\" = the planner's offset H is not zero | `record.rs` |
| circle heading error | 45° on RV1 and RV2 (`virtual_initial_error.theta`) | `configs/circle.toml` |
| obstacle start error | 0.25 m in x for every RV (from its slot) and RF (from its RV) | `configs/obstacles*.toml` |
| obstacles | 8 discs of radius 0.15 m, four on each virtual robot's path (radii 4.586 m and 3.504 m of the circle) | `configs/obstacles.toml` |
| sensor | sees every obstacle whose edge is within 0.8 m of the follower's P; reports range and bearing to its centre, and its radius | `participants/world.rs` |
| r_ob of eq 14 | the distance from the obstacle's centre to the follower's reference when it is first seen (≈ 0.95 m) | `avoid.rs`, `docs/avoidance.md` |
| semicircle end | where the virtual robot's predicted path leaves the r_ob circle, reached when the virtual robot gets there | `docs/avoidance.md` |
| half square | three sides of a square of half-side r_ob centred on the obstacle, aligned with the virtual robot's heading | `docs/avoidance.md` |
| tangent (beyond the paper) | P_V lifted sideways onto the circle of radius obstacle radius + footprint + `planner.margin` (0.1 m) and its 45° tangents, blended over 0.1 m; side of the follower unless the virtual robot already passes the other side by more than the margin | `avoid/tangent.rs`, `docs/avoidance.md` |
| disturbance | τ_d = 0.2·(sin 4πt, cos 4πt) + 0.2 from t = 10 s, on RL, RF1 and RF2; observer gain c_o = 50 (C = c_o M̄) | `configs/disturbance*.toml` |
| CTC ė | resolved in closed form (see above); `ctc_derivative = \"backward-difference\"` restores the literal form | `control/ctc.rs` |
| observer start | α(0) = −Cη(0), so τ_es(0) = 0 | `control/dob.rs` |
| plant | RK4 with 4 sub-steps per 10 ms tick, torque held over the tick, wheel speeds clamped after each sub-step | `model.rs` |
";
