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

/// Why a paced tick costs more CPU than a fast one, where the figures show it: a small
/// working set read hot and after one tick's pause, beside the paced and the fast run's CPU a
/// tick (the same processes, hybrid, with the recorder).
pub(super) fn paced_cpu_reading(r: &Report) -> Option<String> {
    let c = r.cold_cache.as_ref()?;
    let h = r.paced_here("hybrid")?;
    let fast = r.find("iceoryx2", "hybrid", h.followers, true)?;
    let tick_s = h.seconds / h.ticks.max(1) as f64;
    let paced_ns = h.cpu_pct_of_core / 100.0 * tick_s * 1e9;
    // only a missed goal, a paced tick dearer than a fast one and caches that lose their lines
    // are explained
    let missed = h.cpu_pct_of_core > PACED_PCT_OF_CORE;
    if !(missed && c.measured() && c.times_slower() >= 2.0 && paced_ns > fast.cpu_ns_per_tick) {
        return None;
    }
    let (hot, cold) = c.per_line_ns();
    let spin = r
        .paced_here("spin")
        .map(|s| {
            format!(
                " The spin wait, which never sleeps, took {:.0} % of a core, and its paced tick \
                 (p50 {} µs) is still slower than a fast one.",
                s.cpu_pct_of_core,
                us(s.tick_p50_ns)
            )
        })
        .unwrap_or_default();
    Some(format!(
        "**Why a paced tick costs more CPU than a fast one.** The paced run (hybrid, the \
         recorder, {n} followers) spends {paced:.0} µs of CPU a tick ({waiting:.0} % of it \
         outside the steps: waiting, waking, receiving, sending); the same processes in fast \
         mode {fast:.0} µs, with the same steps: × {x:.1}. Between two paced ticks every \
         process sleeps, and on this machine what the caches held is gone when it wakes (lost \
         meanwhile, or the thread comes back on a core that never had it: the probe cannot \
         tell). A {kib} KiB working set, read one cache line at a time in a random order, takes \
         {hot_us} µs straight after the read before ({hot:.0} ns a line) and {cold_us} µs after \
         sleeping {sleep} µs ({cold:.0} ns a line, × {slower:.1}; p50 of {rounds} each). So \
         each tick of a paced run starts cold and pays main memory's latency for what a fast \
         tick finds in cache. What would reach the goal: fewer cache lines and pages touched a \
         tick (fewer processes, ports or shared-memory segments a message), or cores that keep \
         their caches between ticks.{spin}\n",
        n = h.followers,
        paced = paced_ns / 1e3,
        waiting = 100.0 * h.waiting_cpu_pct_of_core / h.cpu_pct_of_core.max(1e-9),
        fast = fast.cpu_ns_per_tick / 1e3,
        x = paced_ns / fast.cpu_ns_per_tick.max(1.0),
        kib = c.working_set_kib,
        hot_us = us(c.hot_p50_ns),
        cold_us = us(c.after_sleep_p50_ns),
        sleep = c.sleep_us,
        slower = c.times_slower(),
        rounds = c.rounds,
    ))
}

/// The cache probe's figures.
pub(super) fn cold_cache_table(s: &mut String, r: &Report) {
    let Some(c) = &r.cold_cache else {
        return;
    };
    let (hot, cold) = c.per_line_ns();
    table(
        s,
        "The caches after a pause of one tick (a working set read in a random order)",
        &[
            "working set KiB",
            "rounds",
            "pause µs",
            "hot p50 µs",
            "after the pause p50 µs",
            "ns a line hot",
            "after the pause",
            "×",
        ],
        vec![vec![
            c.working_set_kib.to_string(),
            c.rounds.to_string(),
            c.sleep_us.to_string(),
            us(c.hot_p50_ns),
            us(c.after_sleep_p50_ns),
            format!("{hot:.1}"),
            format!("{cold:.1}"),
            format!("{:.1}", c.times_slower()),
        ]],
    );
}

/// Why a blocking process costs more than ten in-process ticks, where the figures show it:
/// the cheapest blocking wake-up this machine has (a futex between two threads) against the
/// in-process tick and each process's CPU a tick under `block`.
pub(super) fn block_cpu_reading(r: &Report) -> Option<String> {
    let n = 2;
    let w = r.wake_floor.as_ref()?;
    let inproc = r.find("inproc", "none", n, false)?.cpu_ns_per_tick;
    let (low, high) = w.spread();
    if !(w.cpu_ns_per_wake.is_finite() && low > 0.0 && high.is_finite() && inproc > 0.0) {
        return None;
    }
    let c = r.find("iceoryx2", "block", n, false)?;
    let (_, times) = CPU_TIMES_INPROC[0];
    let limit = inproc * times;
    let over: Vec<String> = c
        .cpu_ns_per_tick_by
        .iter()
        .filter(|(_, v)| **v > limit)
        .map(|(who, v)| format!("{who} {:.1} µs", v / 1e3))
        .collect();
    if over.is_empty() {
        return None;
    }
    let (least, most) = c
        .cpu_ns_per_tick_by
        .values()
        .fold((f64::MAX, 0.0_f64), |(a, b), v| (a.min(*v), b.max(*v)));
    let batches = match w.batches_cpu_ns_per_wake.len() {
        0 | 1 => String::new(),
        k => format!(
            "the median of {k} batches, which ranged from {:.1} to {:.1} µs; ",
            low / 1e3,
            high / 1e3
        ),
    };
    Some(format!(
        "**Why a blocking process costs more than {times:.0} in-process ticks.** On this \
         machine the cheapest blocking wake-up there is, two threads handing a turn to each \
         other through a futex, costs {wake:.1} µs of CPU (one wake-up and one sleep; \
         {batches}{rt:.1} µs there and back, {trips} round trips in all). The in-process tick of {n} followers costs \
         {inproc:.1} µs, so the limit of × {times:.0} is {limit:.1} µs a process: about {share:.0} \
         wake-ups. Under `block` each process is woken at least once a tick, through iceoryx2's \
         event (a Unix datagram, the epoll wake-up and the drain of its socket, on top of the \
         futex's work), and a process that feeds others also pays for waking them: the \
         processes take {least:.1} to {most:.1} µs a tick, and over the limit are {over}. What \
         would reach it: fewer wake-ups a tick than processes (the clock woken once for all \
         acks), a cheaper wake-up than the datagram (the futex above is its floor), or cores \
         that stay awake (`spin`, `hybrid`).\n",
        wake = w.cpu_ns_per_wake / 1e3,
        rt = w.round_trip_ns / 1e3,
        trips = w.round_trips,
        inproc = inproc / 1e3,
        limit = limit / 1e3,
        share = limit / w.cpu_ns_per_wake.max(1.0),
        least = least / 1e3,
        most = most / 1e3,
        over = over.join(", "),
    ))
}

/// The futex floor's figures.
pub(super) fn wake_floor_table(s: &mut String, r: &Report) {
    let Some(w) = &r.wake_floor else {
        return;
    };
    table(
        s,
        "The cheapest blocking wake-up: two threads handing a turn over through a futex",
        &[
            "round trips",
            "round trip µs",
            "CPU µs a wake-up (median batch)",
            "least",
            "most",
        ],
        {
            let (low, high) = w.spread();
            vec![vec![
                w.round_trips.to_string(),
                format!("{:.1}", w.round_trip_ns / 1e3),
                format!("{:.1}", w.cpu_ns_per_wake / 1e3),
                format!("{:.1}", low / 1e3),
                format!("{:.1}", high / 1e3),
            ]]
        },
    );
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    /// A report with a paced hybrid run of `paced_pct` % of a core, the same run fast at
    /// `fast_ns` of CPU a tick, and the cache probe's `hot_ns` and `cold_ns`.
    fn report(paced_pct: f64, fast_ns: f64, (hot_ns, cold_ns): (u64, u64)) -> Report {
        serde_json::from_value(json!({
            "machine": {"cores": 2, "cpu": "x", "kernel": "y", "date": "z"},
            "scenario": "eight", "ticks": 3000, "ratios": [], "growth": [], "pingpong": [],
            "configs": [{"transport": "iceoryx2", "wait": "hybrid", "followers": 2,
                "recorder": true, "processes": 8, "ticks": 3000, "p50_ns": 50_000,
                "p90_ns": 50_000, "p99_ns": 90_000, "p999_ns": 90_000, "max_ns": 90_000,
                "ticks_per_s": 20_000.0, "cpu_ns_per_tick": fast_ns, "switches_per_tick": 20.0}],
            "realtime": [{"transport": "iceoryx2", "wait": "hybrid", "followers": 2,
                "processes": 8, "seconds": 10.0, "ticks": 1000, "lateness_p50_ns": 1000,
                "lateness_p99_ns": 9000, "lateness_max_ns": 20_000, "deadline_misses": 0,
                "tick_p50_ns": 500_000, "tick_p99_ns": 900_000, "cpu_pct_of_core": paced_pct,
                "waiting_cpu_pct_of_core": paced_pct / 2.0}],
            "cold_cache": {"working_set_kib": 256, "rounds": 200, "sleep_us": 10_000,
                "hot_p50_ns": hot_ns, "after_sleep_p50_ns": cold_ns},
        }))
        .unwrap()
    }

    #[test]
    fn a_paced_tick_s_cpu_is_set_beside_the_caches_after_a_pause() {
        // 10 % of a core at 10 ms ticks is 1000 µs a tick, against 200 µs fast
        let s = paced_cpu_reading(&report(10.0, 200_000.0, (24_000, 448_000))).unwrap();
        assert!(s.contains("spends 1000 µs of CPU a tick"), "{s}");
        assert!(s.contains("(50 % of it outside the steps"), "{s}");
        assert!(
            s.contains("fast mode 200 µs, with the same steps: × 5.0"),
            "{s}"
        );
        assert!(s.contains("takes 24.0 µs"), "{s}");
        assert!(
            s.contains("448.0 µs after sleeping 10000 µs (109 ns a line, × 18.7"),
            "{s}"
        );
        let mut t = String::new();
        cold_cache_table(&mut t, &report(10.0, 200_000.0, (24_000, 448_000)));
        assert!(
            t.contains("| 256 | 200 | 10000 | 24.0 | 448.0 | 5.9 | 109.4 | 18.7 |"),
            "{t}"
        );
    }

    /// A report of the in-process tick at 4 µs of CPU, iceoryx2 block with the world at
    /// `world_ns` and the clock at 30 µs a tick, and the futex floor at 17 µs a wake-up.
    fn blocking(world_ns: f64) -> Report {
        let config = |transport: &str, wait: &str, cpu: f64, by: serde_json::Value| {
            json!({"transport": transport, "wait": wait, "followers": 2, "recorder": false,
                "processes": 8, "ticks": 3000, "p50_ns": 50_000, "p90_ns": 50_000,
                "p99_ns": 90_000, "p999_ns": 90_000, "max_ns": 90_000, "ticks_per_s": 5000.0,
                "cpu_ns_per_tick": cpu, "switches_per_tick": 9.0, "cpu_ns_per_tick_by": by})
        };
        serde_json::from_value(json!({
            "machine": {"cores": 2, "cpu": "x", "kernel": "y", "date": "z"},
            "scenario": "eight", "ticks": 3000, "ratios": [], "growth": [], "pingpong": [],
            "realtime": [],
            "configs": [config("inproc", "none", 4000.0, json!({})),
                config("iceoryx2", "block", 250_000.0,
                       json!({"world": world_ns, "clock": 30_000.0}))],
            "wake_floor": {"round_trips": 10_000, "round_trip_ns": 50_000.0,
                "cpu_ns_per_wake": 17_000.0},
        }))
        .unwrap()
    }

    #[test]
    fn a_blocking_process_s_cpu_is_set_beside_the_cheapest_wake_up() {
        let s = block_cpu_reading(&blocking(66_000.0)).unwrap();
        assert!(s.contains("costs 17.0 µs of CPU"), "{s}");
        assert!(
            s.contains("the limit of × 10 is 40.0 µs a process: about 2 wake-ups"),
            "{s}"
        );
        assert!(
            s.contains("take 30.0 to 66.0 µs a tick, and over the limit are world 66.0 µs."),
            "{s}"
        );
        // within the limit, nothing to explain
        assert!(block_cpu_reading(&blocking(39_000.0)).is_none());
        let mut t = String::new();
        wake_floor_table(&mut t, &blocking(66_000.0));
        assert!(t.contains("| 10000 | 50.0 | 17.0 | 17.0 | 17.0 |"), "{t}");
        // a floor of zero (an edited JSON) explains nothing
        let mut zero = blocking(66_000.0);
        if let Some(w) = zero.wake_floor.as_mut() {
            w.cpu_ns_per_wake = 0.0;
        }
        assert!(block_cpu_reading(&zero).is_none());
    }

    #[test]
    fn caches_that_keep_their_lines_explain_nothing() {
        assert!(paced_cpu_reading(&report(10.0, 200_000.0, (24_000, 30_000))).is_none());
        // nor a goal met (1 % of a core), a paced tick cheaper than a fast one, or a probe of
        // zeros
        assert!(paced_cpu_reading(&report(1.0, 50_000.0, (24_000, 448_000))).is_none());
        assert!(paced_cpu_reading(&report(10.0, 2_000_000.0, (24_000, 448_000))).is_none());
        assert!(paced_cpu_reading(&report(10.0, 200_000.0, (0, 448_000))).is_none());
    }
}
