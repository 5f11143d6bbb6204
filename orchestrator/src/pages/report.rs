//! `formation report <run-dir>`: the paper's figures (Figs 8–24) as PNG from a run folder, and
//! a `report.md` with the MSE table beside the paper's values. The font is bundled: nothing is
//! looked up on the system.

use crate::pages::paper;
use crate::run::folder::{read_text, write_file, write_with};
use anyhow::{bail, Context, Result};
use clap::Args;
use formation_maths::control::sbc;
use formation_maths::model::Pose;
use formation_tasks::participants::team::slot;
use formation_tasks::scenario::Scenario;
use plotters::prelude::*;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};

const WIDTH: u32 = 1200;
const PANEL_HEIGHT: u32 = 260;

#[derive(Args, Debug)]
pub struct ReportArgs {
    /// A run folder written by `formation run` (summary.json, trajectory.csv, scenario.toml).
    pub run_dir: PathBuf,
    /// Where to write the figures and report.md [default: the run folder].
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// A second run folder of the same scenario shape (another gain, a fork, a run with
    /// faults) drawn beside the first: its paths dashed on paths.png, and compare.png, each
    /// robot's distance from where it is in the other run (`formation diff` says where they
    /// part).
    #[arg(long, value_name = "RUN_B")]
    pub compare: Option<PathBuf>,
}

/// One robot's rows of trajectory.csv.
#[derive(Default)]
struct Track {
    t: Vec<f64>,
    x: Vec<f64>,
    y: Vec<f64>,
    theta: Vec<f64>,
    e_x: Vec<f64>,
    e_y: Vec<f64>,
    e_wr: Vec<f64>,
    e_wl: Vec<f64>,
    /// The planner's offset (x_H, y_H).
    h_x: Vec<f64>,
    h_y: Vec<f64>,
}

/// The robots of `s`, in the order of each tick's rows: RL, RV1 … RVn, RF1 … RFn.
fn row_order(s: &Scenario) -> Vec<String> {
    let n = s.followers.len();
    std::iter::once("RL".to_string())
        .chain((1..=n).map(|i| format!("RV{i}")))
        .chain((1..=n).map(|i| format!("RF{i}")))
        .collect()
}

/// Where each column the report reads lies in a trajectory.csv header.
struct Columns {
    tick: usize,
    t: usize,
    robot: usize,
    pose: [usize; 3],
    e: [usize; 2],
    /// ω_R, ω_L, η_r,R, η_r,L.
    wheels: [usize; 4],
    offset: [usize; 2],
}

impl Columns {
    fn of(header: &[&str], path: &Path) -> Result<Self> {
        let col = |name: &str| {
            header
                .iter()
                .position(|h| *h == name)
                .with_context(|| format!("{}: no column {name}", path.display()))
        };
        Ok(Self {
            tick: col("tick")?,
            t: col("t")?,
            robot: col("robot")?,
            pose: [col("x")?, col("y")?, col("theta")?],
            e: [col("e_x")?, col("e_y")?],
            wheels: [
                col("omega_r")?,
                col("omega_l")?,
                col("eta_ref_r")?,
                col("eta_ref_l")?,
            ],
            offset: [col("offset_x")?, col("offset_y")?],
        })
    }
}

/// Every robot's rows of trajectory.csv, checked against the run's scenario: each tick has a
/// row per robot in order, with its tick and its time, and `ticks` ticks in all.
fn read_tracks(
    path: &Path,
    s: &Scenario,
    ticks: Option<u64>,
    stop: &AtomicBool,
) -> Result<BTreeMap<String, Track>> {
    let text = read_text(path)?;
    let order = row_order(s);
    let mut lines = text.lines();
    let header: Vec<&str> = lines
        .next()
        .context("empty trajectory.csv")?
        .split(',')
        .collect();
    let c = Columns::of(&header, path)?;
    let mut tracks: BTreeMap<String, Track> = BTreeMap::new();
    let mut rows = 0usize;
    // a fork (`run --from`) begins at its tick, a run at 0
    let first: u64 = text
        .lines()
        .nth(1)
        .and_then(|l| l.split(',').next()?.parse().ok())
        .unwrap_or(0);
    for (n, line) in lines.enumerate() {
        if n % 4096 == 0 && stop.load(Ordering::Relaxed) {
            bail!("interrupted");
        }
        // row n is robot n mod R of tick first + n / R, at t = tick·dt
        let (tick, expected) = (first as usize + n / order.len(), &order[n % order.len()]);
        let row = Row {
            path,
            header: &header,
            line,
            number: n + 2,
            fields: line.split(',').collect(),
        };
        row.check_place(&c, expected, tick as u64, s.dt)?;
        let tr = tracks.entry(expected.to_string()).or_default();
        let num = |i| row.number(i);
        tr.t.push(num(c.t)?);
        tr.x.push(num(c.pose[0])?);
        tr.y.push(num(c.pose[1])?);
        tr.theta.push(num(c.pose[2])?);
        tr.e_x.push(num(c.e[0])?);
        tr.e_y.push(num(c.e[1])?);
        tr.e_wr.push(num(c.wheels[2])? - num(c.wheels[0])?);
        tr.e_wl.push(num(c.wheels[3])? - num(c.wheels[1])?);
        tr.h_x.push(num(c.offset[0])?);
        tr.h_y.push(num(c.offset[1])?);
        rows += 1;
    }
    let want = ticks.map(|t| t as usize * order.len());
    if !rows.is_multiple_of(order.len()) || want.is_some_and(|w| w != rows) {
        bail!(
            "{}: {rows} rows, not {} ticks of {} robots (summary.json): the file is cut short or \
             not this run's",
            path.display(),
            ticks.map_or("whole".to_string(), |t| t.to_string()),
            order.len()
        );
    }
    Ok(tracks)
}

/// One row of a trajectory.csv, for the messages.
struct Row<'a> {
    path: &'a Path,
    header: &'a [&'a str],
    line: &'a str,
    /// 1-based line of the file.
    number: usize,
    fields: Vec<&'a str>,
}

impl Row<'_> {
    /// The finite number in column `i`.
    fn number(&self, i: usize) -> Result<f64> {
        let (path, n, column) = (self.path.display(), self.number, self.header[i]);
        let v: f64 = self
            .fields
            .get(i)
            .and_then(|v| v.parse().ok())
            .with_context(|| format!("{path}:{n}: bad number in column {column}"))?;
        if !v.is_finite() {
            bail!("{path}:{n}: column {column} is {v}: the run diverged, there is nothing to draw");
        }
        Ok(v)
    }

    /// That the row is `expected`'s of `tick`, at t = tick·dt.
    fn check_place(&self, c: &Columns, expected: &str, tick: u64, dt: f64) -> Result<()> {
        let (path, n) = (self.path.display(), self.number);
        let robot = self
            .fields
            .get(c.robot)
            .with_context(|| format!("{path}:{n}: no robot"))?;
        let line_tick: Option<u64> = self.fields.get(c.tick).and_then(|v| v.parse().ok());
        let t = self.number(c.t)?;
        if *robot != expected || line_tick != Some(tick) || t != tick as f64 * dt {
            bail!(
                "{path}:{n}: expected {expected}'s row of tick {tick} (t = {}), found {:?}: the \
                 file is not this run's trajectory",
                tick as f64 * dt,
                self.line
            );
        }
        Ok(())
    }
}

fn color(name: &str) -> RGBColor {
    let index: usize = name.get(2..).and_then(|n| n.parse().ok()).unwrap_or(0);
    let palette = [0, 3, 2, 4, 1, 9, 5, 6].map(|i| crate::pages::plot::TAB10[i]);
    if name == "RL" {
        BLACK
    } else {
        palette[(index.max(1) - 1) % palette.len()]
    }
}

fn ordered(tracks: &BTreeMap<String, Track>, prefix: &str) -> Vec<String> {
    let mut v: Vec<String> = tracks
        .keys()
        .filter(|k| k.starts_with(prefix))
        .cloned()
        .collect();
    v.sort_by_key(|k| k.get(2..).and_then(|n| n.parse::<u32>().ok()).unwrap_or(0));
    v
}

fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
        (lo.min(v), hi.max(v))
    });
    if !lo.is_finite() {
        return (-1.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(1e-12);
    (lo - pad, hi + pad)
}

use crate::pages::plot::{legend, line_mark, DrawResult};

fn circle_points(cx: f64, cy: f64, r: f64) -> Vec<(f64, f64)> {
    (0..=72)
        .map(|i| {
            let a = i as f64 / 72.0 * std::f64::consts::TAU;
            (cx + r * a.cos(), cy + r * a.sin())
        })
        .collect()
}

fn paths(
    file: &Path,
    s: &Scenario,
    tracks: &BTreeMap<String, Track>,
    other: Option<&BTreeMap<String, Track>>,
) -> DrawResult {
    let root = BitMapBackend::new(file, (WIDTH, WIDTH)).into_drawing_area();
    root.fill(&WHITE)?;
    let reach = s.sensor_range;
    let (x0, x1) = range(
        tracks.values().flat_map(|t| t.x.iter().copied()).chain(
            s.obstacles
                .iter()
                .flat_map(|o| [o.x - o.radius - reach, o.x + o.radius + reach]),
        ),
    );
    let (y0, y1) = range(
        tracks.values().flat_map(|t| t.y.iter().copied()).chain(
            s.obstacles
                .iter()
                .flat_map(|o| [o.y - o.radius - reach, o.y + o.radius + reach]),
        ),
    );
    // equal scale on both axes
    let span = (x1 - x0).max(y1 - y0) / 2.0;
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!("{}: paths of the axle midpoints", s.name),
            ("sans-serif", 28),
        )
        .margin(20)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d(cx - span..cx + span, cy - span..cy + span)?;
    chart
        .configure_mesh()
        .x_desc("x (m)")
        .y_desc("y (m)")
        .label_style(("sans-serif", 16))
        .light_line_style(WHITE)
        .draw()?;
    for o in &s.obstacles {
        chart.draw_series(std::iter::once(Polygon::new(
            circle_points(o.x, o.y, o.radius),
            RGBColor(120, 120, 120).filled(),
        )))?;
        chart.draw_series(std::iter::once(PathElement::new(
            circle_points(o.x, o.y, o.radius + reach),
            RGBColor(190, 190, 190).stroke_width(1),
        )))?;
    }
    let mut names = ordered(tracks, "RV");
    names.extend(std::iter::once("RL".to_string()));
    names.extend(ordered(tracks, "RF"));
    for name in names {
        let Some(t) = tracks.get(&name) else { continue };
        let c = color(&name);
        let style = if name.starts_with("RV") {
            c.mix(0.35).stroke_width(1)
        } else {
            c.stroke_width(2)
        };
        chart
            .draw_series(LineSeries::new(
                t.x.iter().copied().zip(t.y.iter().copied()),
                style,
            ))?
            .label(if name.starts_with("RV") {
                format!("{name} (virtual)")
            } else {
                name.clone()
            })
            .legend(line_mark(c));
        if let Some(b) = other.and_then(|o| o.get(&name)) {
            chart
                .draw_series(DashedLineSeries::new(
                    b.x.iter().copied().zip(b.y.iter().copied()),
                    8,
                    6,
                    c.mix(0.9).stroke_width(2),
                ))?
                .label(format!("{name}, run B (dashed)"))
                .legend(line_mark(c));
        }
    }
    legend(&mut chart, 16, true)?;
    root.present()?;
    Ok(())
}

/// Each robot's distance |P_A − P_B| (m) from where it is in the other run, at each time both
/// have (a fork begins later than its original): the times and the distances.
fn deviations(
    a: &BTreeMap<String, Track>,
    b: &BTreeMap<String, Track>,
) -> BTreeMap<String, (Vec<f64>, Vec<f64>)> {
    a.iter()
        .filter_map(|(name, ta)| {
            let tb = b.get(name)?;
            let (start_a, start_b) = (ta.t.first()?, tb.t.first()?);
            let skip_a = ta.t.iter().take_while(|t| *t < start_b).count();
            let skip_b = tb.t.iter().take_while(|t| *t < start_a).count();
            let pairs = (ta.t.iter().zip(&ta.x).zip(&ta.y).skip(skip_a))
                .zip(tb.x.iter().zip(&tb.y).skip(skip_b));
            let (t, d) = pairs
                .map(|(((t, xa), ya), (xb, yb))| (*t, (xa - xb).hypot(ya - yb)))
                .unzip();
            Some((name.clone(), (t, d)))
        })
        .collect()
}

/// One panel: time, named series, and the ticks to shade (a follower avoiding).
struct Panel<'a> {
    t: &'a [f64],
    series: Vec<(&'a str, &'a [f64])>,
    shade: Option<&'a [bool]>,
}

impl<'a> Panel<'a> {
    fn new(t: &'a [f64], series: Vec<(&'a str, &'a [f64])>) -> Self {
        Self {
            t,
            series,
            shade: None,
        }
    }
}

/// One figure with a panel per robot.
fn panels<'a>(
    file: &Path,
    title: &str,
    unit: &str,
    robots: &[String],
    panel: &dyn Fn(&str) -> Option<Panel<'a>>,
) -> DrawResult {
    let n = robots.len().max(1) as u32;
    let root = BitMapBackend::new(file, (WIDTH, PANEL_HEIGHT * n + 40)).into_drawing_area();
    root.fill(&WHITE)?;
    let (head, body) = root.split_vertically(40);
    head.titled(title, ("sans-serif", 26))?;
    for (area, robot) in body.split_evenly((n as usize, 1)).iter().zip(robots) {
        let Some(Panel { t, series, shade }) = panel(robot) else {
            continue;
        };
        let (t0, t1) = range(t.iter().copied());
        let (v0, v1) = range(series.iter().flat_map(|(_, s)| s.iter().copied()));
        let mut chart = ChartBuilder::on(area)
            .caption(robot, ("sans-serif", 18))
            .margin(8)
            .x_label_area_size(35)
            .y_label_area_size(90)
            .build_cartesian_2d(t0..t1, v0..v1)?;
        chart
            .configure_mesh()
            .x_desc("t (s)")
            .y_desc(unit)
            .label_style(("sans-serif", 14))
            .light_line_style(WHITE)
            .y_label_formatter(&|v| {
                if v.abs() < 1e-15 {
                    "0".to_string()
                } else {
                    format!("{v:.1e}")
                }
            })
            .draw()?;
        if let Some(shade) = shade {
            let spans = spans(t, shade);
            let grey = RGBColor(225, 225, 225).filled();
            chart
                .draw_series(
                    spans
                        .iter()
                        .map(|&(a, b)| Rectangle::new([(a, v0), (b, v1)], grey)),
                )?
                .label("avoiding")
                .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 20, y + 5)], grey));
        }
        for (i, (name, data)) in series.iter().enumerate() {
            let c = crate::pages::plot::TAB10[[0, 3, 2, 1][i % 4]];
            chart
                .draw_series(LineSeries::new(
                    t.iter().copied().zip(data.iter().copied()),
                    c.stroke_width(1),
                ))?
                .label(*name)
                .legend(line_mark(c));
        }
        legend(&mut chart, 14, false)?;
    }
    root.present()?;
    Ok(())
}

/// The time spans over which `mask` holds.
fn spans(t: &[f64], mask: &[bool]) -> Vec<(f64, f64)> {
    let mut out = Vec::new();
    let mut start = None;
    for (k, (&tk, &on)) in t.iter().zip(mask).enumerate() {
        match (on, start) {
            (true, None) => start = Some(tk),
            (false, Some(a)) => {
                out.push((a, t[k.saturating_sub(1)]));
                start = None;
            }
            _ => {}
        }
    }
    if let (Some(a), Some(&b)) = (start, t.last()) {
        out.push((a, b));
    }
    out
}

/// One follower's slot error over time (eqs 5–6 from positions), its kinematic error against
/// its virtual robot, and the ticks it avoids on.
struct FollowerSeries {
    t: Vec<f64>,
    /// |P − slot point|
    distance: Vec<f64>,
    dl: Vec<f64>,
    dphi: Vec<f64>,
    /// e − H: against the virtual robot, not the detour
    ev_x: Vec<f64>,
    ev_y: Vec<f64>,
    avoiding: Vec<bool>,
}

/// Each follower's series behind RL.
fn formation_series(
    s: &Scenario,
    tracks: &BTreeMap<String, Track>,
) -> BTreeMap<String, FollowerSeries> {
    let mut out = BTreeMap::new();
    let Some(rl) = tracks.get("RL") else {
        return out;
    };
    let d = s.robot.d;
    for (i, name) in ordered(tracks, "RF").iter().enumerate() {
        let Some(f) = tracks.get(name) else { continue };
        let target = slot(s, i.min(s.followers.len().saturating_sub(1)));
        let k_max = rl.t.len().min(f.t.len());
        let mut fs = FollowerSeries {
            t: f.t[..k_max].to_vec(),
            distance: Vec::with_capacity(k_max),
            dl: Vec::with_capacity(k_max),
            dphi: Vec::with_capacity(k_max),
            ev_x: (0..k_max).map(|k| f.e_x[k] - f.h_x[k]).collect(),
            ev_y: (0..k_max).map(|k| f.e_y[k] - f.h_y[k]).collect(),
            avoiding: (0..k_max)
                .map(|k| f.h_x[k] != 0.0 || f.h_y[k] != 0.0)
                .collect(),
        };
        for k in 0..k_max {
            let leader = Pose {
                x: rl.x[k],
                y: rl.y[k],
                theta: rl.theta[k],
            };
            let robot = Pose {
                x: f.x[k],
                y: f.y[k],
                theta: f.theta[k],
            };
            let m = sbc::measure(&leader, &robot, d);
            fs.distance
                .push((robot.point_p(d) - sbc::slot_point(&leader, target)).norm());
            fs.dl.push(m.l - target.l);
            fs.dphi
                .push(formation_maths::control::wrap_angle(m.phi - target.phi));
        }
        out.insert(name.clone(), fs);
    }
    out
}

/// What a run folder holds that the report draws: the scenario that ran, its summary and each
/// robot's tracks.
struct RunData {
    s: Scenario,
    summary: serde_json::Value,
    tracks: BTreeMap<String, Track>,
}

impl RunData {
    fn read(run_dir: &Path, stop: &AtomicBool) -> Result<Self> {
        let scenario_file = run_dir.join("scenario.toml");
        let text = read_text(&scenario_file).with_context(|| {
            format!("{} is written by `formation run`", scenario_file.display())
        })?;
        let s = Scenario::parse(&text, &scenario_file.display().to_string(), "run")?;
        let summary: serde_json::Value =
            serde_json::from_str(&read_text(&run_dir.join("summary.json"))?)?;
        let tracks = read_tracks(
            &run_dir.join("trajectory.csv"),
            &s,
            summary["ticks"].as_u64(),
            stop,
        )?;
        if !tracks.contains_key("RL") {
            bail!("{}: trajectory.csv has no RL rows", run_dir.display());
        }
        Ok(Self { s, summary, tracks })
    }
}

/// Writes every figure and report.md, with run `compare` beside it if given; returns the
/// files written.
pub fn write(
    run_dir: &Path,
    compare: Option<&Path>,
    out: &Path,
    stop: &AtomicBool,
) -> Result<Vec<PathBuf>> {
    crate::pages::plot::register_font();
    let run = RunData::read(run_dir, stop)?;
    let other = compare.map(|b| RunData::read(b, stop)).transpose()?;
    if let Some(o) = &other {
        if o.s.followers.len() != run.s.followers.len() {
            bail!(
                "--compare: {} has {} followers, {} has {}: draw runs of one formation",
                run_dir.display(),
                run.s.followers.len(),
                compare.map_or(String::new(), |c| c.display().to_string()),
                o.s.followers.len()
            );
        }
    }
    std::fs::create_dir_all(out)?;
    let mut written = draw_figures(&run, other.as_ref(), out, stop)?;
    let report = out.join("report.md");
    let mut md = report_md(&run);
    if let Some(b) = compare {
        md.push_str(&format!(
            "\nCompared with {}: its paths are dashed on paths.png; compare.png has each \
             robot's distance from where it is in that run.\n",
            b.display()
        ));
    }
    write_file(&report, md.as_bytes())?;
    written.push(report);
    Ok(written)
}

/// Draws each figure of `run` into `out`, between checks of Ctrl-C; the files drawn.
fn draw_figures(
    run: &RunData,
    other: Option<&RunData>,
    out: &Path,
    stop: &AtomicBool,
) -> Result<Vec<PathBuf>> {
    let (s, tracks) = (&run.s, &run.tracks);
    let mut physical = vec!["RL".to_string()];
    physical.extend(ordered(tracks, "RF"));
    let files = [
        out.join("paths.png"),
        out.join("kinematic_errors.png"),
        out.join("wheel_errors.png"),
        out.join("formation.png"),
        out.join("against_virtual.png"),
    ];
    let err = |e: Box<dyn std::error::Error>| anyhow::anyhow!("drawing: {e}");
    // each figure is drawn beside its file and renamed over it, between checks of Ctrl-C
    let draw = |file: &Path, f: &dyn Fn(&Path) -> DrawResult| -> Result<()> {
        if stop.load(Ordering::Relaxed) {
            bail!("interrupted");
        }
        write_with(file, |tmp| f(tmp).map_err(err))
    };
    draw(&files[0], &|p| {
        paths(p, s, tracks, other.map(|o| &o.tracks))
    })?;
    draw(&files[1], &|p| {
        let title = format!("{}: kinematic error (reference point − P)", s.name);
        panels(p, &title, "m", &physical, &|r| {
            let t = tracks.get(r)?;
            Some(Panel::new(&t.t, vec![("e_x", &t.e_x), ("e_y", &t.e_y)]))
        })
    })?;
    draw(&files[2], &|p| {
        let title = format!("{}: wheel-speed error (η_r − η)", s.name);
        panels(p, &title, "rad/s", &physical, &|r| {
            let t = tracks.get(r)?;
            Some(Panel::new(&t.t, vec![("e_ωR", &t.e_wr), ("e_ωL", &t.e_wl)]))
        })
    })?;
    let formation = formation_series(s, tracks);
    let followers: Vec<String> = formation.keys().cloned().collect();
    draw(&files[3], &|p| {
        let title = format!(
            "{}: formation slot error behind RL (eqs 5–6; shaded: avoiding)",
            s.name
        );
        panels(p, &title, "m / rad", &followers, &|r| {
            formation.get(r).map(|f| Panel {
                t: &f.t,
                series: vec![
                    ("|P − slot point| (m)", f.distance.as_slice()),
                    ("l − l^r (m)", f.dl.as_slice()),
                    ("φ − φ^r (rad)", f.dphi.as_slice()),
                ],
                shade: Some(&f.avoiding),
            })
        })
    })?;
    draw(&files[4], &|p| {
        let title = format!(
            "{}: kinematic error against the detour (e) and against the virtual robot (e − H)",
            s.name
        );
        panels(p, &title, "m", &followers, &|r| {
            let (t, f) = (tracks.get(r)?, formation.get(r)?);
            Some(Panel {
                t: &f.t,
                series: vec![
                    ("e_x", t.e_x.as_slice()),
                    ("e_y", t.e_y.as_slice()),
                    ("e_x − x_H", f.ev_x.as_slice()),
                    ("e_y − y_H", f.ev_y.as_slice()),
                ],
                shade: Some(&f.avoiding),
            })
        })
    })?;
    let mut files = files.to_vec();
    if let Some(o) = other {
        let apart = deviations(tracks, &o.tracks);
        let mut robots = physical.clone();
        robots.extend(ordered(tracks, "RV"));
        let file = out.join("compare.png");
        draw(&file, &|p| {
            let title = format!("{}: |P_A − P_B|, each robot against the other run", s.name);
            panels(p, &title, "m", &robots, &|r| {
                let (t, d) = apart.get(r)?;
                Some(Panel::new(t, vec![("|P_A − P_B|", d.as_slice())]))
            })
        })?;
        files.push(file);
    }
    Ok(files)
}

/// report.md of `run`: its MSE beside the paper's, the formation table, the figures.
fn report_md(run: &RunData) -> String {
    let (s, summary, tracks) = (&run.s, &run.summary, &run.tracks);
    let mut md = String::new();
    let _ = writeln!(md, "# Report: {}\n\n{}\n", s.name, s.description);
    let _ = writeln!(
        md,
        "Mode {}, {} ticks of {} s. Our MSE, the paper's in brackets where it gives one.\n",
        summary["mode"].as_str().unwrap_or("?"),
        summary["ticks"],
        summary["dt"]
    );
    md.push_str("| robot | MSE e_x | MSE e_y | MSE e_ωR | MSE e_ωL | max abs wheel speed | min obstacle clearance (axle midpoint) |\n|---|---|---|---|---|---|---|\n");
    let mut robots: Vec<String> = vec!["RL".into()];
    robots.extend(ordered(tracks, "RV"));
    robots.extend(ordered(tracks, "RF"));
    for r in &robots {
        let v = &summary["robots"][r];
        let p = paper::values(&s.name, r);
        let f = |key: &str, i: usize| {
            let ours = v[key].as_f64().map_or("–".into(), |x| format!("{x:.3e}"));
            match p[i] {
                Some(pv) => format!("{ours} ({pv:.3e})"),
                None => ours,
            }
        };
        let _ = writeln!(
            md,
            "| {r} | {} | {} | {} | {} | {} | {} |",
            f("mse_ex", 0),
            f("mse_ey", 1),
            f("mse_ewr", 2),
            f("mse_ewl", 3),
            v["max_abs_wheel_speed"]
                .as_f64()
                .map_or("–".into(), |x| format!("{x:.2}")),
            v["min_obstacle_clearance"]
                .as_f64()
                .map_or("–".into(), |x| format!("{x:.3} m"))
        );
    }
    formation_table(&mut md, summary, &ordered(tracks, "RF"));
    md.push_str("\n![paths](paths.png)\n\n![kinematic errors](kinematic_errors.png)\n\n![wheel errors](wheel_errors.png)\n\n![formation](formation.png)\n\n![against the virtual robot](against_virtual.png)\n");
    md
}

/// The followers' formation figures of summary.json: slot error while avoiding and otherwise,
/// clearance from the body, kinematic error against the virtual robot.
fn formation_table(md: &mut String, summary: &serde_json::Value, followers: &[String]) {
    let num =
        |v: &serde_json::Value, fmt: &dyn Fn(f64) -> String| v.as_f64().map_or("–".into(), fmt);
    let m3 = |x: f64| format!("{x:.3}");
    let e3 = |x: f64| format!("{x:.3e}");
    md.push_str(
        "\n| follower | slot error max / RMS avoiding (m) | ticks avoiding | slot error max / RMS otherwise (m) | min body clearance (m, tick) | MSE against RV e_x / e_y |\n|---|---|---|---|---|---|\n",
    );
    for r in followers {
        let v = &summary["robots"][r];
        let (a, o) = (&v["formation"]["avoiding"], &v["formation"]["otherwise"]);
        let body = &v["clearance"]["body"];
        let _ = writeln!(
            md,
            "| {r} | {} / {} | {} | {} / {} | {} ({}) | {} / {} |",
            num(&a["distance"]["max"], &m3),
            num(&a["distance"]["rms"], &m3),
            a["ticks"],
            num(&o["distance"]["max"], &m3),
            num(&o["distance"]["rms"], &m3),
            num(&body["value"], &m3),
            body["tick"],
            num(&v["against_virtual"]["mse_ex"], &e3),
            num(&v["against_virtual"]["mse_ey"], &e3),
        );
    }
    let c = &summary["closest"];
    if c.is_object() {
        let _ = writeln!(
            md,
            "\nClosest two robots came: body gap {} m ({} and {}, tick {}), points P {} m apart.",
            num(&c["body_gap"]["value"], &m3),
            c["body_gap_robots"][0].as_str().unwrap_or("?"),
            c["body_gap_robots"][1].as_str().unwrap_or("?"),
            c["body_gap"]["tick"],
            num(&c["point_p"]["value"], &m3),
        );
    }
}

pub fn main(args: ReportArgs, stop: &AtomicBool) -> Result<()> {
    let out = args.out.clone().unwrap_or_else(|| args.run_dir.clone());
    for f in write(&args.run_dir, args.compare.as_deref(), &out, stop)? {
        crate::say!("wrote {}", f.display());
    }
    Ok(())
}
