//! `formation report <run-dir>`: the paper's figures (Figs 8–24) as PNG from a run folder, and
//! a `report.md` with the MSE table beside the paper's values. The font is bundled: nothing is
//! looked up on the system.

use crate::paper;
use crate::run_folder::{read_text, write_file, write_with};
use anyhow::{bail, Context, Result};
use clap::Args;
use plotters::prelude::*;
use services::control::sbc;
use services::model::Pose;
use services::participants::team::slot;
use services::scenario::Scenario;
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
}

/// The robots of `s`, in the order of each tick's rows: RL, RV1 … RVn, RF1 … RFn.
fn row_order(s: &Scenario) -> Vec<String> {
    let n = s.followers.len();
    std::iter::once("RL".to_string())
        .chain((1..=n).map(|i| format!("RV{i}")))
        .chain((1..=n).map(|i| format!("RF{i}")))
        .collect()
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
    let col = |name: &str| {
        header
            .iter()
            .position(|h| *h == name)
            .with_context(|| format!("{}: no column {name}", path.display()))
    };
    let (ck, ct, cr, cx, cy, cth) = (
        col("tick")?,
        col("t")?,
        col("robot")?,
        col("x")?,
        col("y")?,
        col("theta")?,
    );
    let (cex, cey) = (col("e_x")?, col("e_y")?);
    let (cwr, cwl, crr, crl) = (
        col("omega_r")?,
        col("omega_l")?,
        col("eta_ref_r")?,
        col("eta_ref_l")?,
    );
    let mut tracks: BTreeMap<String, Track> = BTreeMap::new();
    let mut rows = 0usize;
    for (n, line) in lines.enumerate() {
        if n % 4096 == 0 && stop.load(Ordering::Relaxed) {
            bail!("interrupted");
        }
        let f: Vec<&str> = line.split(',').collect();
        let num = |i: usize| -> Result<f64> {
            let v: f64 = f.get(i).and_then(|v| v.parse().ok()).with_context(|| {
                format!(
                    "{}:{}: bad number in column {}",
                    path.display(),
                    n + 2,
                    header[i]
                )
            })?;
            if !v.is_finite() {
                bail!(
                    "{}:{}: column {} is {v}: the run diverged, there is nothing to draw",
                    path.display(),
                    n + 2,
                    header[i]
                );
            }
            Ok(v)
        };
        let robot = f
            .get(cr)
            .with_context(|| format!("{}:{}: no robot", path.display(), n + 2))?;
        // row n is robot n mod R of tick n / R, at t = tick·dt
        let (tick, expected) = (n / order.len(), &order[n % order.len()]);
        let line_tick: Option<u64> = f.get(ck).and_then(|v| v.parse().ok());
        let t = num(ct)?;
        if *robot != expected || line_tick != Some(tick as u64) || t != tick as f64 * s.dt {
            bail!(
                "{}:{}: expected {expected}'s row of tick {tick} (t = {}), found {line:?}: the \
                 file is not this run's trajectory",
                path.display(),
                n + 2,
                tick as f64 * s.dt
            );
        }
        let tr = tracks.entry(robot.to_string()).or_default();
        tr.t.push(t);
        tr.x.push(num(cx)?);
        tr.y.push(num(cy)?);
        tr.theta.push(num(cth)?);
        tr.e_x.push(num(cex)?);
        tr.e_y.push(num(cey)?);
        tr.e_wr.push(num(crr)? - num(cwr)?);
        tr.e_wl.push(num(crl)? - num(cwl)?);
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

fn color(name: &str) -> RGBColor {
    let index: usize = name.get(2..).and_then(|n| n.parse().ok()).unwrap_or(0);
    let palette = [0, 3, 2, 4, 1, 9, 5, 6].map(|i| crate::plot::TAB10[i]);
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

use crate::plot::{legend, line_mark, DrawResult};

fn circle_points(cx: f64, cy: f64, r: f64) -> Vec<(f64, f64)> {
    (0..=72)
        .map(|i| {
            let a = i as f64 / 72.0 * std::f64::consts::TAU;
            (cx + r * a.cos(), cy + r * a.sin())
        })
        .collect()
}

fn paths(file: &Path, s: &Scenario, tracks: &BTreeMap<String, Track>) -> DrawResult {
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
    }
    legend(&mut chart, 16, true)?;
    root.present()?;
    Ok(())
}

/// Time and two named series of one panel.
type Series<'a> = (&'a [f64], [(&'a str, &'a [f64]); 2]);

/// One figure with a panel per robot, each with two series.
fn panels<'a>(
    file: &Path,
    title: &str,
    unit: &str,
    robots: &[String],
    series: &dyn Fn(&str) -> Option<Series<'a>>,
) -> DrawResult {
    let n = robots.len().max(1) as u32;
    let root = BitMapBackend::new(file, (WIDTH, PANEL_HEIGHT * n + 40)).into_drawing_area();
    root.fill(&WHITE)?;
    let (head, body) = root.split_vertically(40);
    head.titled(title, ("sans-serif", 26))?;
    for (area, robot) in body.split_evenly((n as usize, 1)).iter().zip(robots) {
        let Some((t, [(na, a), (nb, b)])) = series(robot) else {
            continue;
        };
        let (t0, t1) = range(t.iter().copied());
        let (v0, v1) = range(a.iter().chain(b).copied());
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
        for (name, data, c) in [
            (na, a, RGBColor(31, 119, 180)),
            (nb, b, RGBColor(214, 39, 40)),
        ] {
            chart
                .draw_series(LineSeries::new(
                    t.iter().copied().zip(data.iter().copied()),
                    c.stroke_width(1),
                ))?
                .label(name)
                .legend(line_mark(c));
        }
        legend(&mut chart, 14, false)?;
    }
    root.present()?;
    Ok(())
}

/// Time, l − l^r and φ − φ^r of one follower.
type SlotError = (Vec<f64>, Vec<f64>, Vec<f64>);

/// l and φ of each follower behind RL (eqs 5–6), over time.
fn formation_series(s: &Scenario, tracks: &BTreeMap<String, Track>) -> BTreeMap<String, SlotError> {
    let mut out = BTreeMap::new();
    let Some(rl) = tracks.get("RL") else {
        return out;
    };
    for (i, name) in ordered(tracks, "RF").iter().enumerate() {
        let Some(f) = tracks.get(name) else { continue };
        let target = slot(s, i.min(s.followers.len().saturating_sub(1)));
        let mut dl = Vec::new();
        let mut dphi = Vec::new();
        for k in 0..rl.t.len().min(f.t.len()) {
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
            let m = sbc::measure(&leader, &robot, s.robot.d);
            dl.push(m.l - target.l);
            dphi.push(services::control::wrap_angle(m.phi - target.phi));
        }
        out.insert(name.clone(), (f.t.clone(), dl, dphi));
    }
    out
}

/// Writes every figure and report.md; returns the files written.
pub fn write(run_dir: &Path, out: &Path, stop: &AtomicBool) -> Result<Vec<PathBuf>> {
    crate::plot::register_font();
    let scenario_file = run_dir.join("scenario.toml");
    let text = read_text(&scenario_file)
        .with_context(|| format!("{} is written by `formation run`", scenario_file.display()))?;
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
    std::fs::create_dir_all(out)?;
    let mut physical = vec!["RL".to_string()];
    physical.extend(ordered(&tracks, "RF"));
    let files = [
        out.join("paths.png"),
        out.join("kinematic_errors.png"),
        out.join("wheel_errors.png"),
        out.join("formation.png"),
    ];
    let err = |e: Box<dyn std::error::Error>| anyhow::anyhow!("drawing: {e}");
    // each figure is drawn beside its file and renamed over it, between checks of Ctrl-C
    let draw = |file: &Path, f: &dyn Fn(&Path) -> DrawResult| -> Result<()> {
        if stop.load(Ordering::Relaxed) {
            bail!("interrupted");
        }
        write_with(file, |tmp| f(tmp).map_err(err))
    };
    draw(&files[0], &|p| paths(p, &s, &tracks))?;
    draw(&files[1], &|p| {
        panels(
            p,
            &format!("{}: kinematic error (reference point − P)", s.name),
            "m",
            &physical,
            &|r| {
                tracks.get(r).map(|t| {
                    (
                        t.t.as_slice(),
                        [("e_x", t.e_x.as_slice()), ("e_y", t.e_y.as_slice())],
                    )
                })
            },
        )
    })?;
    draw(&files[2], &|p| {
        panels(
            p,
            &format!("{}: wheel-speed error (η_r − η)", s.name),
            "rad/s",
            &physical,
            &|r| {
                tracks.get(r).map(|t| {
                    (
                        t.t.as_slice(),
                        [("e_ωR", t.e_wr.as_slice()), ("e_ωL", t.e_wl.as_slice())],
                    )
                })
            },
        )
    })?;
    let formation = formation_series(&s, &tracks);
    let followers: Vec<String> = formation.keys().cloned().collect();
    draw(&files[3], &|p| {
        panels(
            p,
            &format!("{}: formation slot error behind RL (eqs 5–6)", s.name),
            "m / rad",
            &followers,
            &|r| {
                formation.get(r).map(|(t, dl, dphi)| {
                    (
                        t.as_slice(),
                        [
                            ("l − l^r (m)", dl.as_slice()),
                            ("φ − φ^r (rad)", dphi.as_slice()),
                        ],
                    )
                })
            },
        )
    })?;

    let mut md = String::new();
    let _ = writeln!(md, "# Report: {}\n\n{}\n", s.name, s.description);
    let _ = writeln!(
        md,
        "Mode {}, {} ticks of {} s. Our MSE, the paper's in brackets where it gives one.\n",
        summary["mode"].as_str().unwrap_or("?"),
        summary["ticks"],
        summary["dt"]
    );
    md.push_str("| robot | MSE e_x | MSE e_y | MSE e_ωR | MSE e_ωL | max abs wheel speed | min obstacle clearance |\n|---|---|---|---|---|---|---|\n");
    let mut robots: Vec<String> = vec!["RL".into()];
    robots.extend(ordered(&tracks, "RV"));
    robots.extend(ordered(&tracks, "RF"));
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
    md.push_str("\n![paths](paths.png)\n\n![kinematic errors](kinematic_errors.png)\n\n![wheel errors](wheel_errors.png)\n\n![formation](formation.png)\n");
    let report = out.join("report.md");
    write_file(&report, md.as_bytes())?;
    let mut written = files.to_vec();
    written.push(report);
    Ok(written)
}

pub fn main(args: ReportArgs, stop: &AtomicBool) -> Result<()> {
    let out = args.out.clone().unwrap_or_else(|| args.run_dir.clone());
    for f in write(&args.run_dir, &out, stop)? {
        crate::say!("wrote {}", f.display());
    }
    Ok(())
}
