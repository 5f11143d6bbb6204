//! `formation run`: one scenario, one run folder.

use anyhow::{Context, Result};
use clap::{Args, ValueEnum};
use serde::Serialize;
use services::record::{Metrics, Recorder};
use services::scenario::{self, Scenario};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// Every participant in this process, no IPC.
    Inproc,
}

#[derive(Args, Debug)]
pub struct RunArgs {
    /// Scenario file, or the name of one in ./configs (eight, circle, obstacles,
    /// obstacles-halfsquare, disturbance, disturbance-nodob).
    #[arg(default_value = "eight")]
    pub scenario: String,
    /// How to run the participants.
    #[arg(long, value_enum, default_value_t = Mode::Inproc)]
    pub mode: Mode,
    /// Run folder for summary.json and trajectory.csv [default: runs/<scenario>]
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Number of followers (overrides the scenario; extra ones extend the chevron).
    #[arg(long)]
    pub followers: Option<usize>,
    /// Print nothing but errors.
    #[arg(long, short)]
    pub quiet: bool,
}

/// `summary.json`.
#[derive(Debug, Serialize)]
pub struct Summary {
    pub scenario: String,
    pub scenario_file: String,
    pub scenario_hash: String,
    pub mode: Mode,
    pub dt: f64,
    pub ticks: u64,
    pub duration: f64,
    pub followers: usize,
    pub wall_time_s: f64,
    #[serde(flatten)]
    pub metrics: Metrics,
}

/// Loads a scenario by name or path and applies the command-line overrides.
pub fn load(arg: &str, followers: Option<usize>) -> Result<(Scenario, PathBuf)> {
    let path = scenario::resolve(arg)?;
    let mut s = Scenario::load(&path)?;
    if let Some(n) = followers {
        s = s.with_followers(n)?;
    }
    Ok((s, path))
}

/// Runs `s` in this process; with `out`, writes trajectory.csv there.
pub fn run_inproc(s: &Scenario, out: Option<&Path>) -> Result<(Metrics, f64)> {
    let csv = match out {
        Some(dir) => {
            let path = dir.join("trajectory.csv");
            let f = File::create(&path).with_context(|| format!("creating {}", path.display()))?;
            Some(Box::new(BufWriter::with_capacity(1 << 20, f)) as Box<dyn std::io::Write>)
        }
        None => None,
    };
    let start = Instant::now();
    let mut recorder = Recorder::new(s, csv)?;
    services::inproc::run(s, 0, &mut recorder, 0, &mut |_, _| {})?;
    let metrics = recorder.finish()?;
    Ok((metrics, start.elapsed().as_secs_f64()))
}

pub fn main(args: RunArgs) -> Result<()> {
    let (s, path) = load(&args.scenario, args.followers)?;
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("runs").join(&s.name));
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let (metrics, wall) = match args.mode {
        Mode::Inproc => run_inproc(&s, Some(&out))?,
    };
    let summary = Summary {
        scenario: s.name.clone(),
        scenario_file: path.display().to_string(),
        scenario_hash: s.hash(),
        mode: args.mode,
        dt: s.dt,
        ticks: metrics.ticks,
        duration: s.duration,
        followers: s.followers.len(),
        wall_time_s: wall,
        metrics,
    };
    let summary_path = out.join("summary.json");
    std::fs::write(
        &summary_path,
        serde_json::to_string_pretty(&summary)? + "\n",
    )
    .with_context(|| format!("writing {}", summary_path.display()))?;
    if !args.quiet {
        print_table(&summary);
        println!("wrote {}", out.display());
    }
    Ok(())
}

fn print_table(s: &Summary) {
    println!(
        "{} ({:?}, {} ticks of {} s, {:.3} s wall)",
        s.scenario, s.mode, s.ticks, s.dt, s.wall_time_s
    );
    println!(
        "{:<6} {:>11} {:>11} {:>11} {:>11} {:>9} {:>9}",
        "robot", "mse_ex", "mse_ey", "mse_ewr", "mse_ewl", "max|ω|", "clear"
    );
    for (name, r) in &s.metrics.robots {
        println!(
            "{:<6} {:>11.4e} {:>11.4e} {:>11.4e} {:>11.4e} {:>9.3} {:>9}",
            name,
            r.mse_ex,
            r.mse_ey,
            r.mse_ewr,
            r.mse_ewl,
            r.max_abs_wheel_speed,
            r.min_obstacle_clearance
                .map_or("-".to_string(), |c| format!("{c:.3}"))
        );
    }
}
