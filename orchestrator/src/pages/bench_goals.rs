//! The goals of two later issues in `docs/benchmarks.md`, checked against one benchmark's
//! figures: what a tick costs in CPU (#29: each process against the in-process tick, a paced
//! run's share of a core) and leaving one host (#30: the split tick against the local one and
//! Zenoh's round trip, a paced split run, the start-up of a big team). Also the tables they
//! read: each process's CPU per tick, and the start-up.

use super::bench_table::{over, table, us, Target};
use crate::bench::measure::Config;
use crate::bench::report::{median, Report};
use std::fmt::Write as _;

/// The most CPU per tick a process may spend, as a multiple of the in-process tick's (#29).
const CPU_TIMES_INPROC: [(bool, f64); 2] = [(false, 10.0), (true, 12.0)];
/// A paced run's whole CPU at most, in % of one core (#29).
const PACED_PCT_OF_CORE: f64 = 2.0;
/// The split tick at most, as a multiple of the same run's on one host (#30).
const SPLIT_TIMES_LOCAL: f64 = 5.0;
/// The split tick at most: the local tick and this many of Zenoh's round trips (#30).
const SPLIT_ROUND_TRIPS: f64 = 3.0;
/// A paced split run's lateness p99 at most (#30).
const SPLIT_LATENESS_P99_NS: u64 = 1_000_000;
/// A big team's start-up and whole command at most (#30).
const STARTUP_S: f64 = 5.0;
const STARTUP_WHOLE_S: f64 = 10.0;

/// Every goal of #29 and #30 the report has the figures for.
pub(super) fn targets(r: &Report, t: &mut Vec<Target>) {
    cpu_targets(r, t);
    split_targets(r, t);
    startup_targets(r, t);
}

/// Each process's CPU per tick against the in-process tick's (iceoryx2 block, 2 followers),
/// and the paced run's share of a core.
fn cpu_targets(r: &Report, t: &mut Vec<Target>) {
    let n = 2;
    let inproc = r
        .find("inproc", "none", n, false)
        .map(|c| c.cpu_ns_per_tick);
    for (recorder, times) in CPU_TIMES_INPROC {
        let (Some(base), Some(c)) = (inproc, r.find("iceoryx2", "block", n, recorder)) else {
            continue;
        };
        if c.cpu_ns_per_tick_by.is_empty() {
            continue;
        }
        let limit = base * times;
        let mut by: Vec<(&String, &f64)> = c.cpu_ns_per_tick_by.iter().collect();
        by.sort_by(|a, b| b.1.total_cmp(a.1));
        let within = by.iter().filter(|(_, v)| **v <= limit).count();
        let each: Vec<String> = by
            .iter()
            .map(|(who, v)| format!("{who} {:.1} (× {:.1})", *v / 1e3, *v / base.max(1.0)))
            .collect();
        t.push(Target {
            what: format!(
                "every process's CPU per tick ≤ {times:.0} × the in-process tick's ({}, \
                 {n} followers)",
                c.label()
            ),
            figure: format!(
                "in-process {:.1} µs; µs a tick: {}; {within} of {} within",
                base / 1e3,
                each.join(", "),
                by.len()
            ),
            met: Some(within == by.len()),
        });
    }
    if let Some(h) = r.paced_here("hybrid") {
        // the scenario's dt sets the tick: 10 ms for the paper's scenarios
        let tick_s = h.seconds / h.ticks.max(1) as f64;
        t.push(Target {
            what: format!(
                "real time ({:.0} ms ticks, hybrid, recorder, {} followers): the whole run ≤ \
                 {PACED_PCT_OF_CORE:.0} % of one core",
                tick_s * 1e3,
                h.followers
            ),
            figure: format!(
                "{:.1} % ({} processes, {:.0} µs of CPU a tick)",
                h.cpu_pct_of_core,
                h.processes,
                h.cpu_pct_of_core / 100.0 * tick_s * 1e6
            ),
            met: Some(h.cpu_pct_of_core <= PACED_PCT_OF_CORE),
        });
    }
}

/// The split tick against the same run on one host and against Zenoh's round trip; the paced
/// split runs.
fn split_targets(r: &Report, t: &mut Vec<Target>) {
    for c in r.split() {
        let Some(local) = r.on_one_host(c) else {
            continue;
        };
        t.push(Target {
            what: format!(
                "split tick p50 ≤ {SPLIT_TIMES_LOCAL:.0} × the same run's on one host ({} + \
                 recorder, {} followers)",
                c.wait, c.followers
            ),
            figure: format!(
                "{} vs {} µs: × {:.1}",
                us(c.p50_ns),
                us(local.p50_ns),
                over(c.p50_ns, local.p50_ns)
            ),
            met: Some(c.p50_ns as f64 <= SPLIT_TIMES_LOCAL * local.p50_ns as f64),
        });
        let zenoh = r
            .pingpong
            .iter()
            .find(|p| p.transport == "zenoh" && p.wait == c.wait);
        if let Some(z) = zenoh {
            let limit = local.p50_ns as f64 + SPLIT_ROUND_TRIPS * z.p50_ns as f64;
            t.push(Target {
                what: format!(
                    "split tick p50 ≤ the local tick + {SPLIT_ROUND_TRIPS:.0} × Zenoh's round \
                     trip ({}, {} followers)",
                    c.wait, c.followers
                ),
                figure: format!(
                    "{} vs {} + {SPLIT_ROUND_TRIPS:.0} × {} = {:.1} µs",
                    us(c.p50_ns),
                    us(local.p50_ns),
                    us(z.p50_ns),
                    limit / 1e3
                ),
                met: Some(c.p50_ns as f64 <= limit),
            });
        }
    }
    for x in r.realtime.iter().filter(|x| x.split_host.is_some()) {
        t.push(Target {
            what: format!(
                "a split run at real time ({}, followers on {}): lateness p99 ≤ {} µs, no \
                 deadline missed",
                x.wait,
                x.split_host.as_deref().unwrap_or("?"),
                us(SPLIT_LATENESS_P99_NS)
            ),
            figure: format!(
                "lateness p99 {} µs, {} deadlines missed of {} ticks",
                us(x.lateness_p99_ns),
                x.deadline_misses,
                x.ticks
            ),
            met: Some(x.lateness_p99_ns <= SPLIT_LATENESS_P99_NS && x.deadline_misses == 0),
        });
    }
}

/// The start-up of a big team, and its whole command.
fn startup_targets(r: &Report, t: &mut Vec<Target>) {
    let Some(s) = &r.startup else {
        return;
    };
    let run = format!(
        "`formation run --followers {}` of {} s simulated",
        s.followers, s.simulated_s
    );
    let list = |v: &[f64]| {
        v.iter()
            .map(|x| format!("{x:.2}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    for (what, v, limit) in [
        (
            "from the command to the first tick",
            &s.startup_s,
            STARTUP_S,
        ),
        ("the whole command", &s.whole_s, STARTUP_WHOLE_S),
    ] {
        let m = median(v);
        t.push(Target {
            what: format!("{run}: {what} ≤ {limit:.0} s"),
            figure: match m {
                Some(m) => format!("{m:.2} s at the median of {} runs ({} s)", v.len(), list(v)),
                None => format!("no valid runs ({} s)", list(v)),
            },
            met: m.map(|m| m <= limit),
        });
    }
}

/// Each process's CPU per tick in the iceoryx2 runs of 2 followers.
pub(super) fn cpu_by_process_table(s: &mut String, r: &Report) {
    let rows: Vec<&Config> = r
        .configs
        .iter()
        .filter(|c| c.followers == 2 && !c.cpu_ns_per_tick_by.is_empty())
        .collect();
    let Some(first) = rows.first() else {
        return;
    };
    let mut who: Vec<&String> = first.cpu_ns_per_tick_by.keys().collect();
    for c in &rows {
        for k in c.cpu_ns_per_tick_by.keys() {
            if !who.contains(&k) {
                who.push(k);
            }
        }
    }
    let mut head = vec!["<configuration".to_string()];
    head.extend(who.iter().map(|w| w.to_string()));
    let head: Vec<&str> = head.iter().map(String::as_str).collect();
    table(
        s,
        "CPU per tick of each process, 2 followers (µs; the split rows: this host's processes)",
        &head,
        rows.iter()
            .map(|c| {
                std::iter::once(c.label())
                    .chain(who.iter().map(|w| {
                        c.cpu_ns_per_tick_by
                            .get(*w)
                            .map_or("–".into(), |v| format!("{:.1}", v / 1e3))
                    }))
                    .collect()
            })
            .collect(),
    );
}

/// The start-up runs.
pub(super) fn startup_table(s: &mut String, r: &Report) {
    let Some(st) = r.startup.as_ref().filter(|st| !st.startup_s.is_empty()) else {
        return;
    };
    table(
        s,
        &format!(
            "Start-up: `formation run --followers {}` of {} s simulated, as a user times it",
            st.followers, st.simulated_s
        ),
        &["run", "command → first tick s", "whole command s"],
        st.startup_s
            .iter()
            .zip(&st.whole_s)
            .enumerate()
            .map(|(i, (a, b))| vec![(i + 1).to_string(), format!("{a:.2}"), format!("{b:.2}")])
            .collect(),
    );
    let _ = writeln!(
        s,
        "\nThe first tick is when the clock writes its `started` file, just before Tick{{0}}."
    );
}
