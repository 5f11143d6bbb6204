//! The benchmark as people read it: Markdown tables (printed, and written to `--doc` with the
//! targets of issue #5 checked against the figures) and a PNG of tick latency against
//! followers.

use super::bench_table::{over, table, us, Target};
use crate::bench::measure::Config;
use crate::bench::report::Report;
use anyhow::{Context, Result};
use plotters::prelude::*;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

fn ratio(r: Option<f64>) -> String {
    r.map_or("–".into(), |r| format!("{r:.2}"))
}

/// The tables of every measurement.
pub fn tables(r: &Report) -> String {
    let mut s = String::new();
    let rounds = if r.rounds > 1 {
        format!(
            " (each row the round with the median p50 of {}, one round of every configuration \
             of a follower count after another)",
            r.rounds
        )
    } else {
        String::new()
    };
    let _ = writeln!(
        s,
        "{} ticks of `{}` per fast-mode configuration{rounds}; {} cores ({}), kernel {}, {}.",
        r.ticks, r.scenario, r.machine.cores, r.machine.cpu, r.machine.kernel, r.machine.date
    );
    fast_table(&mut s, r);
    per_participant_table(&mut s, r);
    ratios_table(&mut s, r);
    growth_table(&mut s, r);
    pingpong_table(&mut s, r);
    super::bench_goals::wake_floor_table(&mut s, r);
    micro_table(&mut s, r);
    realtime_table(&mut s, r);
    super::bench_goals::cold_cache_table(&mut s, r);
    super::bench_goals::cpu_by_process_table(&mut s, r);
    super::bench_goals::startup_table(&mut s, r);
    s
}

/// The fast-mode tick of every configuration.
fn fast_table(s: &mut String, r: &Report) {
    table(
        s,
        "Fast mode: Tick{k} published → last Ack{k} received",
        &[
            "followers",
            "processes",
            "<configuration",
            "p50 µs",
            "p90 µs",
            "p99 µs",
            "p99.9 µs",
            "max µs",
            "ticks/s",
            "CPU µs/tick",
            "switches/tick",
        ],
        r.configs
            .iter()
            .map(|c| {
                vec![
                    c.followers.to_string(),
                    c.processes.to_string(),
                    c.label(),
                    us(c.p50_ns),
                    us(c.p90_ns),
                    us(c.p99_ns),
                    us(c.p999_ns),
                    us(c.max_ns),
                    format!("{:.0}", c.ticks_per_s),
                    format!("{:.1}", c.cpu_ns_per_tick / 1e3),
                    format!("{:.1}", c.switches_per_tick),
                ]
            })
            .collect(),
    );
}

/// Each participant's compute and wait time, at 2 followers.
fn per_participant_table(s: &mut String, r: &Report) {
    let per: Vec<_> = r
        .configs
        .iter()
        .filter(|c| c.followers == 2 && !c.participants.is_empty())
        .collect();
    if let Some(first) = per.first() {
        let names: Vec<&String> = first.participants.keys().collect();
        let mut head = vec!["<configuration"];
        head.extend(names.iter().map(|n| n.as_str()));
        table(
            s,
            "Per participant, 2 followers: mean µs per tick in `step` / waiting for inputs",
            &head,
            per.iter()
                .map(|c| {
                    let mut row = vec![c.label()];
                    row.extend(names.iter().map(|n| match c.participants.get(*n) {
                        Some(p) => format!(
                            "{:.1} / {:.1}",
                            p.compute_ns_mean / 1e3,
                            p.wait_ns_mean / 1e3
                        ),
                        None => "–".into(),
                    }));
                    row
                })
                .collect(),
        );
    }
}

/// The ratios of tick p50 within the run.
fn ratios_table(s: &mut String, r: &Report) {
    table(
        s,
        "Ratios of tick p50 (same run)",
        &[
            "followers",
            "<wait",
            "iceoryx2 ÷ UDS, same wait",
            "iceoryx2 ÷ UDS block",
            "iceoryx2 ÷ in-process",
            "with recorder ÷ without",
            "with a Foxglove viewer ÷ recorder only",
        ],
        r.ratios
            .iter()
            .map(|x| {
                vec![
                    x.followers.to_string(),
                    x.wait.clone(),
                    ratio(x.iceoryx2_over_uds_p50),
                    ratio(x.iceoryx2_over_uds_block_p50),
                    ratio(x.iceoryx2_over_inproc_p50),
                    ratio(x.recorder_over_bare_p50),
                    ratio(x.viewer_over_recorder_p50),
                ]
            })
            .collect(),
    );
}

/// How the tick grows with followers.
fn growth_table(s: &mut String, r: &Report) {
    table(
        s,
        "Growth with followers (p50 ∝ followers^exponent, least squares)",
        &["<configuration", "exponent"],
        r.growth
            .iter()
            .map(|g| vec![g.label.clone(), format!("{:.3}", g.exponent)])
            .collect(),
    );
}

/// The ping-pongs.
fn pingpong_table(s: &mut String, r: &Report) {
    table(
        s,
        "Ping-pong: one message to a second process and back (round trip)",
        &[
            "<transport",
            "<wait",
            "rounds",
            "p50 µs",
            "p99 µs",
            "max µs",
        ],
        r.pingpong
            .iter()
            .map(|p| {
                vec![
                    p.transport.clone(),
                    p.wait.clone(),
                    p.rounds.to_string(),
                    us(p.p50_ns),
                    us(p.p99_ns),
                    us(p.max_ns),
                ]
            })
            .collect(),
    );
}

/// The criterion micro-benchmarks.
fn micro_table(s: &mut String, r: &Report) {
    table(
        s,
        "Computing alone: criterion, `cargo bench -p formation-tasks --bench steps` (obstacles, mid-run)",
        &["<benchmark", "mean µs", "95 % interval µs"],
        r.micro
            .iter()
            .map(|m| {
                vec![
                    m.id.clone(),
                    format!("{:.3}", m.mean_ns / 1e3),
                    format!("{:.3} – {:.3}", m.low_ns / 1e3, m.high_ns / 1e3),
                ]
            })
            .collect(),
    );
}

/// The paced runs.
fn realtime_table(s: &mut String, r: &Report) {
    table(
        s,
        "Real time: 10 ms ticks, iceoryx2 with the recorder, as `formation run --realtime`",
        &[
            "<wait",
            "followers",
            "seconds",
            "ticks",
            "lateness p50 µs",
            "p99 µs",
            "max µs",
            "deadline misses",
            "tick p50 µs",
            "tick p99 µs",
            "CPU % of a core",
            "of it waiting",
        ],
        r.realtime
            .iter()
            .map(|x| {
                vec![
                    match &x.split_host {
                        Some(h) => format!("{}, followers on {h} (CPU of this host)", x.wait),
                        None => x.wait.clone(),
                    },
                    x.followers.to_string(),
                    format!("{:.1}", x.seconds),
                    x.ticks.to_string(),
                    us(x.lateness_p50_ns),
                    us(x.lateness_p99_ns),
                    us(x.lateness_max_ns),
                    x.deadline_misses.to_string(),
                    us(x.tick_p50_ns),
                    us(x.tick_p99_ns),
                    format!("{:.1}", x.cpu_pct_of_core),
                    format!("{:.1}", x.waiting_cpu_pct_of_core),
                ]
            })
            .collect(),
    );
}

/// Where the time of a tick goes, from the figures of 2 followers.
fn reading(r: &Report) -> Option<String> {
    let n = 2;
    let best = r.best_iceoryx2(n)?;
    let floor = |t: &str| {
        r.pingpong
            .iter()
            .filter(|p| p.transport == t)
            .map(|p| p.p50_ns)
            .min()
    };
    let block = r.find("iceoryx2", "block", n, false);
    let uds_block = r.find("uds", "block", n, false);
    let inproc = r.find("inproc", "none", n, false);
    let mut s = format!(
        "With {n} followers a tick passes three hops (clock → world → RL, the virtual robots \
         and the followers side by side; then their acks to the clock; the recorder trails) \
         through {} processes on {} cores. \
         Computing is the smallest part: the whole tick in one process takes {} µs. The best \
         iceoryx2 tick ({}) takes {} µs with {:.0} context switches, about {:.1} µs a switch",
        best.processes - 1,
        r.machine.cores,
        inproc.map_or("–".into(), |c| us(c.p50_ns)),
        best.wait,
        us(best.p50_ns),
        best.switches_per_tick,
        best.p50_ns as f64 / 1e3 / best.switches_per_tick.max(1.0),
    );
    if let (Some(i), Some(u)) = (floor("iceoryx2"), floor("uds")) {
        s += &format!(
            ", while one message to another process and back costs {} µs over iceoryx2 and {} µs \
             over a socket when both sides have a core of their own",
            us(i),
            us(u)
        );
    }
    s += ". The tick is bound by the scheduler handing the cores from process to process, which \
          both transports pay alike, so their ratio stays near one when both poll.";
    if let (Some(b), Some(u)) = (block, uds_block) {
        s += &format!(
            " Blocking costs iceoryx2 more ({} µs against {} µs a tick): its event is itself a \
             Unix datagram, sent after the shared-memory publish, and drained by the woken \
             consumer with a further call.",
            us(b.p50_ns),
            us(u.p50_ns)
        );
    }
    s += " What would bring the tick towards the transport's floor: as many cores as processes \
          on the tick's path (or processes pinned so that each hop crosses to a core that is \
          not busy) and fewer processes per tick.";
    if let Some(p) = r.best_of(ICEORYX2[1], n) {
        s += &format!(
            " Pinned (`formation run --pin` deals the processes out over the cores in the order of \
             the tick; on 2 cores the clock, RL and the virtual robots share one, the world, the \
             followers and the recorder the other), the best tick takes {} µs ({}) with {:.0} \
             context switches: the robots of a hop step on both cores instead of queueing on \
             one.",
            us(p.p50_ns),
            p.wait,
            p.switches_per_tick
        );
    }
    if r.configs.iter().any(|c| c.recorder) {
        s += " The recorder is off the tick's path (the clock waits for its ack of a tick 128 \
              back; it acks every 8 ticks), and yields its core after each tick it records, \
              but on 2 cores its work still takes core time from the participants: see *with \
              recorder ÷ without*";
        s += if r
            .configs
            .iter()
            .any(|c| c.recorder_cpu_ns_per_tick.is_some())
        {
            ", and *Behind the missed targets* for how much."
        } else {
            "."
        };
    }
    Some(s)
}

/// What the recorder costs, and why the tail is long: the measurements behind the targets the
/// run misses.
fn missed(r: &Report) -> Option<String> {
    let cores = r.machine.cores.max(1) as f64;
    let mut rows = Vec::new();
    for (tr, w, n, bare, rec) in recorder_pairs(r) {
        let Some(own) = rec.recorder_cpu_ns_per_tick else {
            continue;
        };
        let tick = 1e9 / bare.ticks_per_s.max(1e-9);
        rows.push(vec![
            format!("{tr} {w}"),
            n.to_string(),
            format!("{:.1}", tick / 1e3),
            format!("{:.0} %", 100.0 * bare.cpu_ns_per_tick / (cores * tick)),
            format!("{:.1}", 0.15 * tick / 1e3),
            format!("{:.1}", own / 1e3),
            format!("{:.2}", bare.ticks_per_s / rec.ticks_per_s.max(1e-9)),
        ]);
    }
    let mut s = String::new();
    if !rows.is_empty() {
        s += &format!(
            "**What the recorder costs.** The recorder's process (its tick loop and the CSV \
             writer's thread) uses the CPU time below for each tick, on the same {cores} cores \
             as the participants, which in fast mode keep them busy (*busy*: every process's \
             CPU a tick without the recorder ÷ the cores' time; spinning counts as busy). A \
             tick runs its hops one after another, so a µs in which the recorder holds a core \
             that the next hop waits for adds a µs to the tick: within × 1.15, the recorder may \
             take at most 15 % of a tick from the chain (*15 % of a tick*). Where its CPU a \
             tick is above that, the target is met only as far as its work falls in the gaps \
             between the hops.\n"
        );
        table(
            &mut s,
            "The recorder's core time",
            &[
                "<configuration",
                "followers",
                "tick without µs",
                "busy without",
                "15 % of a tick µs",
                "recorder's CPU µs/tick",
                "with ÷ without (ticks/s)",
            ],
            rows,
        );
    }
    let pp = r
        .pingpong
        .iter()
        .find(|p| p.transport == "iceoryx2" && p.wait == "spin");
    let tick = r.find("iceoryx2", "spin", 2, false);
    let inproc = r.find("inproc", "none", 2, false);
    if let (Some(pp), Some(tick), Some(inproc)) = (pp, tick, inproc) {
        let pp_tail = over(pp.p99_ns, pp.p50_ns);
        let inproc_tail = over(inproc.p99_ns, inproc.p50_ns);
        let tick_tail = over(tick.p99_ns, tick.p50_ns);
        // said only where the figures show it: short tails on cores of their own, a long one
        // shared
        if pp_tail <= 2.0 && inproc_tail <= 2.0 && tick_tail > 2.0 {
            s += &format!(
                "\n**Why the tail is long.** Where each process has a core, the tail is short: \
                 one message and its answer between two processes (iceoryx2 spin) has p99 ÷ p50 \
                 = {pp_tail:.1}, and the whole tick in one process {inproc_tail:.1}. The tick \
                 through {} processes on {cores} cores has {tick_tail:.1} (iceoryx2 spin, 2 \
                 followers): a hop whose consumer is not on a core waits for the scheduler, and \
                 one tick in a hundred meets a turn that runs long.\n",
                tick.processes - 1,
            );
        }
    }
    if let Some(why) = super::bench_goals::block_cpu_reading(r) {
        s += &format!("\n{why}");
    }
    if let Some(why) = super::bench_goals::paced_cpu_reading(r) {
        s += &format!("\n{why}");
    }
    (!s.is_empty()).then_some(s)
}

/// The iceoryx2 runs as `formation run` has them, then pinned (`--pin`) if measured.
const ICEORYX2: [&str; 2] = ["iceoryx2", crate::bench::measure::ICEORYX2_PINNED];

/// Each iceoryx2 configuration (unpinned and pinned, every wait, 2 and 8 followers) measured
/// both without and with the recorder: its transport, wait and followers, and the two.
fn recorder_pairs(
    r: &Report,
) -> impl Iterator<Item = (&'static str, &'static str, usize, &Config, &Config)> + '_ {
    [2, 8]
        .into_iter()
        .flat_map(|n| ICEORYX2.map(|tr| (n, tr)))
        .flat_map(|(n, tr)| ["block", "spin", "hybrid"].map(|w| (n, tr, w)))
        .filter_map(|(n, tr, w)| {
            Some((tr, w, n, r.find(tr, w, n, false)?, r.find(tr, w, n, true)?))
        })
}

fn targets(r: &Report) -> Vec<Target> {
    let mut t = Vec::new();
    recorder_targets(r, &mut t);
    viewer_targets(r, &mut t);
    tick_targets(r, &mut t);
    whole_run_target(r, &mut t);
    rate_and_tail_targets(r, &mut t);
    growth_and_realtime_targets(r, &mut t);
    super::bench_goals::targets(r, &mut t);
    t
}

/// The recorder off the tick's path: p50 and throughput, each wait, 2 and 8 followers.
fn recorder_targets(r: &Report, t: &mut Vec<Target>) {
    // the recorder off the path: p50 and throughput, each wait, 2 and 8 followers
    for (tr, w, n, bare, rec) in recorder_pairs(r) {
        let p50 = over(rec.p50_ns, bare.p50_ns);
        let rate = bare.ticks_per_s / rec.ticks_per_s.max(1e-9);
        t.push(Target {
            what: format!("with the recorder ÷ without ≤ 1.15 ({tr} {w}, {n} followers)"),
            figure: format!(
                "p50 {} vs {} µs: × {p50:.2}; ticks/s {:.0} vs {:.0}: × {rate:.2} slower",
                us(rec.p50_ns),
                us(bare.p50_ns),
                rec.ticks_per_s,
                bare.ticks_per_s
            ),
            met: Some(p50 <= 1.15 && rate <= 1.15),
        });
    }
}

/// The Foxglove view with a viewer reading it, against the same run with the recorder only:
/// p50 and throughput, each wait, 2 followers (#27: at most 5 % of the tick).
fn viewer_targets(r: &Report, t: &mut Vec<Target>) {
    let n = 2;
    for w in ["block", "spin", "hybrid"] {
        let (Some(rec), Some(viewed)) = (
            r.find("iceoryx2", w, n, true),
            r.find(crate::bench::measure::ICEORYX2_VIEWED, w, n, true),
        ) else {
            continue;
        };
        let p50 = over(viewed.p50_ns, rec.p50_ns);
        let rate = rec.ticks_per_s / viewed.ticks_per_s.max(1e-9);
        t.push(Target {
            what: format!(
                "with a Foxglove viewer ÷ recorder only ≤ 1.05 (iceoryx2 {w}, {n} followers)"
            ),
            figure: format!(
                "p50 {} vs {} µs: × {p50:.2}; ticks/s {:.0} vs {:.0}: × {rate:.2} slower",
                us(viewed.p50_ns),
                us(rec.p50_ns),
                viewed.ticks_per_s,
                rec.ticks_per_s
            ),
            met: Some(p50 <= 1.05 && rate <= 1.05),
        });
    }
}

/// The tick of the best iceoryx2 run against the in-process one and the socket baseline.
fn tick_targets(r: &Report, t: &mut Vec<Target>) {
    let n = 2;
    if let Some(inproc) = r.find("inproc", "none", n, false) {
        for (tr, best) in ICEORYX2.map(|tr| (tr, r.best_of(tr, n))) {
            let Some(best) = best else { continue };
            let x = over(best.p50_ns, inproc.p50_ns);
            t.push(Target {
                what: format!("best {tr} tick ÷ in-process tick ≤ 8 ({n} followers)"),
                figure: format!(
                    "{} ({}) vs {} µs: × {x:.1}",
                    us(best.p50_ns),
                    best.wait,
                    us(inproc.p50_ns)
                ),
                met: Some(x <= 8.0),
            });
        }
    }
    if let (Some(best), Some(u)) = (r.best_iceoryx2(n), r.best_of("uds", n)) {
        let x = over(best.p50_ns, u.p50_ns);
        t.push(Target {
            what: format!("best iceoryx2 tick ≤ 0.8 × best socket tick ({n} followers)"),
            figure: format!(
                "{} ({}) vs {} µs ({}): × {x:.2}",
                us(best.p50_ns),
                best.wait,
                us(u.p50_ns),
                u.wait
            ),
            met: Some(x <= 0.8),
        });
    }
}

/// The whole in-process command.
fn whole_run_target(r: &Report, t: &mut Vec<Target>) {
    let n = 2;
    let Some(w) = &r.whole_run else {
        return;
    };
    let how = if w.whole_command {
        "the whole command as a user times it: the process's start, the scenario, the CSV, \
         the summary and the run folder"
    } else {
        "CSV included (the run itself: the process's start, the summary and the folder's \
         fsync left out)"
    };
    let steps = r.find("inproc", "none", n, false).map_or("–".into(), |c| {
        format!(
            "{:.2} M/s ({n} followers, in-process row)",
            (1 + 2 * n) as f64 * 1e3 / c.p50_ns.max(1) as f64
        )
    });
    let rates = w.rates();
    t.push(Target {
        what: format!(
            "`formation run {} --mode inproc` ≥ 1,000,000 robot-steps/s, {how}",
            w.scenario
        ),
        figure: match rates {
            Some((median, best)) => format!(
                "{:.2} M/s at the median of {} runs (best {:.2} M/s); the steps alone, {steps}",
                median / 1e6,
                w.wall_s.len(),
                best / 1e6
            ),
            None => format!("no valid runs ({:?} s)", w.wall_s),
        },
        met: rates.map(|(median, _)| median >= 1e6),
    });
}

/// Ticks per second as a run goes, and the tail of the tick.
fn rate_and_tail_targets(r: &Report, t: &mut Vec<Target>) {
    let n = 2;
    for (tr, how) in ICEORYX2
        .into_iter()
        .zip(["`formation run`", "`formation run --pin`"])
    {
        if let Some(d) = r.find(tr, "hybrid", n, true) {
            t.push(Target {
                what: format!(
                    "{how} as it runs (hybrid, recorder) ≥ 20,000 ticks/s ({n} followers; reported, not tested)"
                ),
                figure: format!("{:.0} ticks/s", d.ticks_per_s),
                met: Some(d.ticks_per_s >= 20_000.0),
            });
        }
    }
    for (tr, w) in ICEORYX2
        .into_iter()
        .flat_map(|tr| ["spin", "hybrid"].map(|w| (tr, w)))
    {
        for rec in [false, true] {
            if let Some(c) = r.find(tr, w, n, rec) {
                t.push(Target {
                    what: format!("p99 ≤ 2 × p50 ({}, {n} followers)", c.label()),
                    figure: format!(
                        "{} vs {} µs: × {:.1}",
                        us(c.p99_ns),
                        us(c.p50_ns),
                        over(c.p99_ns, c.p50_ns)
                    ),
                    met: Some(c.p99_ns <= 2 * c.p50_ns),
                });
            }
        }
    }
}

/// Growth with followers, and the paced runs.
fn growth_and_realtime_targets(r: &Report, t: &mut Vec<Target>) {
    for g in &r.growth {
        t.push(Target {
            what: format!("growth with followers no worse than linear ({})", g.label),
            figure: format!("exponent {:.3}", g.exponent),
            met: Some(g.exponent <= 1.0),
        });
    }
    if let Some(h) = r.paced_here("hybrid") {
        t.push(Target {
            what: "real time, hybrid: lateness p99 ≤ 200 µs".into(),
            figure: format!("{} µs", us(h.lateness_p99_ns)),
            met: Some(h.lateness_p99_ns <= 200_000),
        });
        t.push(Target {
            what: "real time, hybrid: under 10 % of a core while waiting".into(),
            figure: format!(
                "{:.1} % for the whole run ({} processes), {:.1} % per process",
                h.waiting_cpu_pct_of_core,
                h.processes,
                h.waiting_cpu_pct_of_core / h.processes.max(1) as f64
            ),
            met: Some(h.waiting_cpu_pct_of_core < 10.0),
        });
    }
}

use crate::pages::plot::{legend, line_mark, DrawResult, TAB10};

fn color(i: usize) -> RGBColor {
    TAB10[i % TAB10.len()]
}

/// Tick p50 (solid) and p99 (dashed) against followers, log-log, one colour per configuration.
fn plot(r: &Report, file: &Path) -> DrawResult {
    crate::pages::plot::register_font();
    let mut labels: Vec<String> = r.configs.iter().map(|c| c.label()).collect();
    labels.sort();
    labels.dedup();
    let xs = r.configs.iter().map(|c| c.followers.max(1) as f64);
    let x1 = xs.fold(1.0f64, f64::max) * 1.3;
    let ys = r
        .configs
        .iter()
        .flat_map(|c| [c.p50_ns, c.p99_ns])
        .map(|v| v.max(1) as f64 / 1e3);
    let (y0, y1) = ys.fold((f64::MAX, 1e-3f64), |(a, b), v| (a.min(v), b.max(v)));
    let root = BitMapBackend::new(file, (1200, 800)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!(
                "Tick latency against followers ({} cores, {}) — p50 solid, p99 dashed",
                r.machine.cores, r.machine.date
            ),
            ("sans-serif", 24),
        )
        .margin(16)
        .x_label_area_size(50)
        .y_label_area_size(80)
        .build_cartesian_2d(
            (0.8f64..x1).log_scale(),
            ((y0 * 0.7).max(1e-3)..y1 * 1.5).log_scale(),
        )?;
    chart
        .configure_mesh()
        .x_desc("followers")
        .y_desc("tick latency (µs)")
        .label_style(("sans-serif", 16))
        .x_label_formatter(&|v| format!("{v:.0}"))
        .y_label_formatter(&|v| format!("{v:.0}"))
        .draw()?;
    for (i, label) in labels.iter().enumerate() {
        let c = color(i);
        let pts: Vec<_> = r.configs.iter().filter(|x| &x.label() == label).collect();
        let p50: Vec<(f64, f64)> = pts
            .iter()
            .map(|x| (x.followers.max(1) as f64, x.p50_ns.max(1) as f64 / 1e3))
            .collect();
        let p99: Vec<(f64, f64)> = pts
            .iter()
            .map(|x| (x.followers.max(1) as f64, x.p99_ns.max(1) as f64 / 1e3))
            .collect();
        chart
            .draw_series(LineSeries::new(p50.clone(), c.stroke_width(2)))?
            .label(label.as_str())
            .legend(line_mark(c));
        chart.draw_series(p50.iter().map(|&p| Circle::new(p, 4, c.filled())))?;
        chart.draw_series(DashedLineSeries::new(p99, 6, 4, c.stroke_width(1)))?;
    }
    legend(&mut chart, 15, true)?;
    root.present()?;
    Ok(())
}

/// Writes `path` (Markdown), the report as JSON beside it (same name, `.json`) and its plot;
/// returns the files written.
pub fn write(r: &Report, path: &Path) -> Result<Vec<PathBuf>> {
    let json = path.with_extension("json");
    if path == json {
        anyhow::bail!(
            "{}: --doc is the Markdown page, e.g. docs/benchmarks.md",
            path.display()
        );
    }
    // only an earlier bench page and its JSON are replaced
    refuse_foreign(path, "# Benchmarks")?;
    refuse_foreign(&json, "{")?;
    let dir = path.parent().unwrap_or(Path::new("."));
    let figures = dir.join("figures");
    std::fs::create_dir_all(&figures).with_context(|| format!("creating {}", figures.display()))?;
    let png = figures.join("bench-latency-vs-followers.png");
    crate::run::folder::write_with(&png, |tmp| {
        plot(r, tmp).map_err(|e| anyhow::anyhow!("drawing {}: {e}", png.display()))
    })?;
    let mut s = String::new();
    let _ = writeln!(s, "# Benchmarks\n");
    let json_name = json
        .file_name()
        .map(|n| n.to_string_lossy().to_string())
        .unwrap_or_default();
    let _ = writeln!(
        s,
        "Measured by `{}` on {} ({} cores, {}, kernel {}); every figure below is in \
         [`{json_name}`]({json_name}), and `formation bench --from-json {json_name} --doc \
         <this page>` writes this page again from it. Run the command again to measure anew; \
         figures from another machine or another day are not comparable, ratios within one \
         run are.\n",
        r.command, r.machine.date, r.machine.cores, r.machine.cpu, r.machine.kernel
    );
    let _ = writeln!(
        s,
        "What is measured. *Tick latency*: the clock's time from publishing Tick{{k}} to \
         receiving the last Ack{{k}}, every tick, in fast mode (the next tick starts as soon as \
         the last one is acked). The participants are the real programs of `formation run`. \
         *iceoryx2* and *uds* run the same tick protocol, the same participants and the same \
         messages, over iceoryx2 zero-copy publish-subscribe or over Unix datagram sockets \
         (`services/runtime/src/uds.rs`), without the recorder; *+ recorder* is iceoryx2 as \
         `formation run` runs it, with the orchestrator's recorder (which acks every 8 ticks). \
         *block* waits on events (iceoryx2) or a blocking `recv` (UDS); *spin* polls and yields; \
         *hybrid* polls for {budget} µs, then blocks, and blocks at once when its inputs are due \
         more than {idle} µs away (between the ticks of a paced run). *in-process* steps the \
         same participants in one process. CPU is user + system time of every process from the \
         end of its first tick to its last; context switches are counted over the whole run.\n",
        budget = r.spin_budget_us,
        idle = r.spin_budget_us * u64::from(formation_runtime::ports::IDLE_BUDGETS),
    );
    let _ = writeln!(s, "## Targets\n");
    let _ = writeln!(s, "| target | measured | met |");
    let _ = writeln!(s, "|---|---|---|");
    for t in targets(r) {
        let met = match t.met {
            Some(true) => "yes",
            Some(false) => "**no**",
            None => "–",
        };
        let _ = writeln!(s, "| {} | {} | {} |", t.what, t.figure, met);
    }
    if let Some(why) = reading(r) {
        let _ = writeln!(s, "\n## Reading the figures\n\n{why}");
    }
    if let Some(missed) = missed(r) {
        let _ = writeln!(s, "\n## Behind the missed targets\n\n{missed}");
    }
    if let Some(across) = across_hosts(r) {
        let _ = writeln!(s, "\n## Across hosts\n\n{across}");
    }
    let _ = writeln!(
        s,
        "\n## Replays and forks\n\nNot measured by this benchmark: `formation replay` and \
         `formation run --from` are timed as whole commands in [replay.md](replay.md) (*How \
         fast*), with the date they were measured.\n\n## Where the CPU of a tick goes\n\nNot \
         measured by this benchmark either: a profile of each process of a run (kernel, \
         iceoryx2, our code) and its system calls a tick are in [tick-cpu.md](tick-cpu.md), with \
         where the time of the in-process command goes (*The in-process command*)."
    );
    let _ = writeln!(s, "\n## Latency against followers\n");
    let rel = png
        .strip_prefix(dir)
        .map(|p| p.display().to_string())
        .unwrap_or_else(|_| png.display().to_string());
    let _ = writeln!(s, "![tick latency against followers]({rel})\n");
    let _ = writeln!(s, "## Figures\n");
    s.push_str(&tables(r));
    crate::run::folder::write_file(path, s.as_bytes())?;
    crate::run::folder::write_file(&json, serde_json::to_string_pretty(r)?.as_bytes())?;
    Ok(vec![path.to_path_buf(), json, png])
}

/// What a hop between hosts costs against a local one, when the run measured a split
/// configuration (`--split-host`): each split row beside the same wait on one host, both with
/// the recorder, and the Zenoh ping-pong beside iceoryx2's.
fn across_hosts(r: &Report) -> Option<String> {
    let split: Vec<&Config> = r.split().collect();
    if split.is_empty() {
        return None;
    }
    let mut s = String::from(
        "2 followers and their virtual robots on the other host (`--split-host`), with the \
         recorder, against the same run on one host. A tick crosses between the hosts twice \
         (the world's states to the followers, their acks back), and the recorder receives \
         every stream published on the other host. CPU and context switches of the split rows \
         count the orchestrator's host only.\n\n\
         | wait | one host p50 µs | split p50 µs | × | one host ticks/s | split ticks/s |\n\
         |---|---:|---:|---:|---:|---:|\n",
    );
    for c in split {
        if let Some(local) = r.on_one_host(c) {
            let _ = writeln!(
                s,
                "| {} | {:.1} | {:.1} | {:.1} | {:.0} | {:.0} |",
                c.wait,
                local.p50_ns as f64 / 1e3,
                c.p50_ns as f64 / 1e3,
                over(c.p50_ns, local.p50_ns),
                local.ticks_per_s,
                c.ticks_per_s
            );
        }
    }
    let pp = |t: &str| {
        r.pingpong
            .iter()
            .filter(|p| p.transport == t)
            .map(|p| p.p50_ns)
            .min()
    };
    if let (Some(z), Some(i)) = (pp("zenoh"), pp("iceoryx2")) {
        let _ = write!(
            s,
            "\nOne message and its answer through a Zenoh router on one host (the best wait): \
             {:.1} µs, against {:.1} µs over iceoryx2 (× {:.0}).",
            z as f64 / 1e3,
            i as f64 / 1e3,
            z as f64 / i.max(1) as f64
        );
    }
    Some(s)
}

/// Refuses to replace an existing file that does not start with `head` (an earlier page or
/// JSON of `formation bench`): `--doc` is not to overwrite anything else.
fn refuse_foreign(path: &Path, head: &str) -> Result<()> {
    if std::fs::symlink_metadata(path).is_err() {
        return Ok(());
    }
    let start = crate::run::folder::read_text(path).unwrap_or_default();
    let ours =
        start.trim_start().starts_with(head) && (head != "{" || start.contains("\"configs\""));
    if !ours {
        anyhow::bail!(
            "{} exists and is not a page of `formation bench`: refusing to replace it",
            path.display()
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    /// A report of an in-process run, iceoryx2 spin without and with the recorder and a
    /// ping-pong, each with the p50 and p99 given (ns).
    fn report(inproc: (u64, u64), tick: (u64, u64), pingpong: (u64, u64)) -> Report {
        let config = |transport: &str, wait: &str, recorder: bool, (p50, p99): (u64, u64)| {
            json!({"transport": transport, "wait": wait, "followers": 2, "recorder": recorder,
                   "processes": 8, "ticks": 3000, "p50_ns": p50, "p90_ns": p50, "p99_ns": p99,
                   "p999_ns": p99, "max_ns": p99, "ticks_per_s": 1e9 / p50 as f64,
                   "cpu_ns_per_tick": 2.0 * p50 as f64, "switches_per_tick": 20.0,
                   "recorder_cpu_ns_per_tick": recorder.then_some(p50 as f64 / 4.0)})
        };
        serde_json::from_value(json!({
            "machine": {"cores": 2, "cpu": "x", "kernel": "y", "date": "z"},
            "scenario": "eight", "ticks": 3000, "ratios": [], "growth": [], "realtime": [],
            "configs": [
                config("inproc", "none", false, inproc),
                config("iceoryx2", "spin", false, tick),
                config("iceoryx2", "spin", true, (tick.0 * 3 / 2, tick.1 * 3 / 2)),
            ],
            "pingpong": [{"transport": "iceoryx2", "wait": "spin", "rounds": 100,
                          "p50_ns": pingpong.0, "p99_ns": pingpong.1, "max_ns": pingpong.1}],
        }))
        .unwrap()
    }

    #[test]
    fn the_recorder_s_core_time_is_set_beside_15_percent_of_a_tick() {
        let s = missed(&report((2500, 3000), (20_000, 80_000), (2300, 3400))).unwrap();
        // without the recorder a tick of 20 µs using 40 µs of the 2 cores' 40; with it, 30 µs,
        // of which the recorder 7.5, against 15 % of 20 µs
        assert!(
            s.contains("| iceoryx2 spin | 2 | 20.0 | 100 % | 3.0 | 7.5 | 1.50 |"),
            "{s}"
        );
    }

    #[test]
    fn the_tail_is_explained_only_where_the_figures_show_it() {
        let shown = missed(&report((2500, 3000), (20_000, 80_000), (2300, 3400))).unwrap();
        assert!(shown.contains("p99 ÷ p50 = 1.5"), "{shown}");
        assert!(shown.contains("2 cores has 4.0"), "{shown}");
        // a long tail in process, or a short one on shared cores, is not what it explains
        for (inproc, tick) in [
            ((2500, 9000), (20_000, 80_000)),
            ((2500, 3000), (20_000, 30_000)),
        ] {
            let s = missed(&report(inproc, tick, (2300, 3400))).unwrap();
            assert!(!s.contains("Why the tail is long"), "{s}");
        }
    }
}
