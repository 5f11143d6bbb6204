//! The clock process: publishes Tick{k}, waits for every participant's Ack{k}, and in real-time
//! mode paces ticks to the wall clock. Writes clock.json (tick timing) at the end.

use clap::Parser;
use hdrhistogram::Histogram;
use ipc_types::{names, Ack, Header, Tick, READY};
use services::participants::Clock;
use services::runtime::report::{ClockReport, ParticipantReport, Percentiles, Stall};
use services::runtime::session::{decode, encode};
use services::runtime::session::{serve, CpuMeter, Participant};
use services::runtime::transport::{Sink, Transport};
use services::runtime::{exit_code, ParticipantArgs, Role, RuntimeError, Session};
use std::cell::Cell;
use std::io::Write;
use std::time::{Duration, Instant};

#[derive(Parser)]
#[command(about = "formation clock: the lockstep tick of a run (started by `formation run`)")]
struct Args {
    #[command(flatten)]
    common: ParticipantArgs,
    /// Pace ticks to the wall clock, this many times faster than real time (1 = real time).
    #[arg(long)]
    realtime: Option<f64>,
    /// In real-time mode, spin (yielding) for the last this many microseconds before each slot
    /// instead of sleeping, so ticks start on time (the sleep before it has a timer slack of
    /// 1 ns, so it wakes within this).
    #[arg(long, default_value_t = 300)]
    spin_us: u64,
}

/// Sleeps to shortly before `slot`, then yields until it.
fn pace_to(slot: Instant, spin: Duration) {
    let now = Instant::now();
    if slot > now + spin {
        std::thread::sleep(slot - now - spin);
    }
    while Instant::now() < slot {
        std::thread::yield_now();
    }
}

/// How far downstream a participant is within a tick: who waits for whom.
fn upstream(role: Role) -> u8 {
    match role {
        Role::World => 0,
        Role::Leader | Role::Virtual(_) => 1,
        Role::Follower(_) => 2,
        _ => 3,
    }
}

/// A tick slower than this is a stall: the clock logs which participant held it.
const STALL: Duration = Duration::from_millis(50);
/// How many stalls clock.json lists one by one.
const MAX_STALLS: usize = 1000;

fn histogram() -> Result<Histogram<u64>, RuntimeError> {
    Histogram::new(3).map_err(|e| RuntimeError::Other(format!("histogram: {e}")))
}

impl Participant for Args {
    fn serve<Tr: Transport>(self, session: Session<Tr>) -> Result<(), RuntimeError> {
        let args = self;
        let run = &session.dir.run;
        let ackers = session.roster.ackers();
        let names_of: Vec<String> = ackers.iter().map(Role::name).collect();
        let mut acks = session.input::<Ack>(&names::ack(run))?;
        let tick_out = session.output::<Tick>(&names::tick(run), &[Role::World])?;
        let mut clock = Clock::new(
            session.dir.run_id,
            session.scenario.dt,
            session.scenario.ticks(),
        );
        // restarted: continue with the tick after the last one completed
        if let Some(r) = &session.resume {
            clock.resume(decode(&r.state)?);
        }
        // the orchestrator starts the others once this line is out: our subscriber now exists
        println!("ready");
        let _ = std::io::stdout().flush();

        let period = args
            .realtime
            .map(|speedup| Duration::from_secs_f64(session.scenario.dt / speedup.max(1e-6)));
        let spin = Duration::from_micros(args.spin_us);
        if period.is_some() {
            // the default slack of 50 µs would make every sleep overshoot by as much
            let _ = nix::sys::prctl::set_timerslack(1);
        }
        let mut latency = histogram()?;
        let mut lateness = histogram()?;
        let mut report = ClockReport {
            ticks: clock.ticks(),
            pacing: if period.is_some() { "realtime" } else { "fast" }.into(),
            speedup: args.realtime,
            ..Default::default()
        };
        let mut per: Vec<ParticipantReport> = vec![ParticipantReport::default(); ackers.len()];
        let mut last_tick: Vec<Option<u64>> = vec![None; ackers.len()];
        let mut last_status = Instant::now();
        let mut cpu = CpuMeter::default();
        let mut last_k = 0;
        session.with_waiter(|waiter| {
            // a restarted clock finds everyone long since ready
            let mut ready = vec![session.resume.is_some(); ackers.len()];
            // acks of a tick still to come (a restarted clock is handed READY and the acks it
            // missed at once): kept for their tick
            let mut later: Vec<Ack> = Vec::new();
            waiter.until(
                &|| format!("READY from every participant ({})", names_of.join(", ")),
                || {
                    acks.drain(|a: Ack| {
                        if a.header.tick == READY {
                            if let Some(r) = ready.get_mut(a.participant as usize) {
                                *r = true;
                            }
                        } else {
                            later.push(a);
                        }
                    })?;
                    Ok(ready.iter().all(|r| *r))
                },
            )?;
            let t0 = Instant::now();
            while let Some(tick) = clock.step() {
                let k = tick.header.tick;
                let _ = session.injected_delay(k);
                let slot = period.map(|p| t0 + p.mul_f64(k as f64));
                if let Some(slot) = slot {
                    pace_to(slot, spin);
                    let _ = lateness
                        .record(Instant::now().saturating_duration_since(slot).as_nanos() as u64);
                }
                let sent = Instant::now();
                tick_out.send(Tick {
                    header: Header::new(session.dir.run_id, k),
                    ..tick
                })?;
                let acked: Vec<Cell<bool>> = vec![Cell::new(false); ackers.len()];
                let mut last = 0usize;
                // when each ack arrived, to find who held a stalled tick
                let mut arrived: Vec<Option<Instant>> = vec![None; ackers.len()];
                waiter.until(
                    &|| {
                        let missing: Vec<&str> = acked
                            .iter()
                            .zip(&names_of)
                            .filter(|(a, _)| !a.get())
                            .map(|(_, n)| n.as_str())
                            .collect();
                        format!("the acks of tick {k} from {}", missing.join(", "))
                    },
                    || {
                        let earlier = std::mem::take(&mut later);
                        let mut take = |a: Ack| {
                            let i = a.participant as usize;
                            if a.header.tick > k && a.header.tick != READY {
                                later.push(a);
                            } else if a.header.tick == k && i < acked.len() && !acked[i].get() {
                                acked[i].set(true);
                                last = i;
                                arrived[i] = Some(Instant::now());
                                let p = &mut per[i];
                                p.compute_ns_mean += a.compute_ns as f64;
                                p.wait_ns_mean += a.wait_ns as f64;
                                p.rejected = u64::from(a.rejected);
                                last_tick[i] = Some(k);
                            }
                        };
                        for a in earlier {
                            take(a);
                        }
                        acks.drain(&mut take)?;
                        Ok(acked.iter().all(Cell::get))
                    },
                )?;
                session.send_snapshot(k, &encode(clock.state())?)?;
                let done = Instant::now();
                let _ = latency.record((done - sent).as_nanos() as u64);
                per[last].last_to_ack += 1;
                if done - sent > STALL {
                    // who held it: of those still missing when the tick stalled, the one furthest
                    // upstream in the tick's data flow (world, then RL and the virtual robots, then
                    // the followers, then the recorder), as the others were waiting for it
                    let holder = arrived
                        .iter()
                        .enumerate()
                        .filter_map(|(i, a)| {
                            a.filter(|t| *t >= sent + STALL)
                                .map(|t| (upstream(ackers[i]), t, i))
                        })
                        .min()
                        .map_or(last, |(_, _, i)| i);
                    let ms = (done - sent).as_secs_f64() * 1e3;
                    eprintln!("clock: tick {k} held {ms:.0} ms by {}", names_of[holder]);
                    per[holder].held_ticks += 1;
                    per[holder].held_ms += ms;
                    if report.stalls.len() < MAX_STALLS {
                        report.stalls.push(Stall {
                            tick: k,
                            participant: names_of[holder].clone(),
                            ms,
                        });
                    }
                }
                if let (Some(p), Some(slot)) = (period, slot) {
                    if done > slot + p {
                        report.deadline_misses += 1;
                        per[last].late_ticks += 1;
                    }
                }
                if last_status.elapsed() > Duration::from_millis(250) || tick.last == 1 {
                    last_status = Instant::now();
                    write_status(&session, &names_of, &last_tick, &per, k);
                }
                cpu.ticked(k);
                last_k = k;
            }
            report.wall_time_s = t0.elapsed().as_secs_f64();
            Ok(())
        })?;
        cpu.write(&session.dir, "clock", last_k);
        let ticks = report.ticks.max(1) as f64;
        for (name, mut p) in names_of.iter().zip(per) {
            p.compute_ns_mean /= ticks;
            p.wait_ns_mean /= ticks;
            report.participants.insert(name.clone(), p);
        }
        report.tick_latency = Percentiles::of(&latency);
        report.lateness = period.map(|_| Percentiles::of(&lateness));
        let json = serde_json::to_string_pretty(&report)
            .map_err(|e| RuntimeError::Other(e.to_string()))?;
        std::fs::write(session.dir.clock_file(), json)?;
        Ok(())
    }
}

/// status.json: each participant's last acked tick, mean compute and wait time so far, and
/// late ticks, for `formation ps`.
fn write_status<Tr: Transport>(
    session: &Session<Tr>,
    names: &[String],
    last: &[Option<u64>],
    per: &[ParticipantReport],
    tick: u64,
) {
    let n = (tick + 1) as f64;
    let participants: serde_json::Map<String, serde_json::Value> = names
        .iter()
        .zip(last)
        .zip(per)
        .map(|((name, t), p)| {
            let v = serde_json::json!({
                "tick": t,
                "compute_ns_mean": p.compute_ns_mean / n,
                "wait_ns_mean": p.wait_ns_mean / n,
                "late_ticks": p.late_ticks,
                "rejected": p.rejected,
            });
            (name.clone(), v)
        })
        .collect();
    let status = serde_json::json!({ "tick": tick, "ticks": session.scenario.ticks(), "participants": participants });
    let path = session.dir.status_file();
    let tmp = path.with_extension("json.tmp");
    if std::fs::write(&tmp, status.to_string()).is_ok() {
        let _ = std::fs::rename(&tmp, &path);
    }
}

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    let common = args.common.clone();
    exit_code("clock", serve(Role::Clock, &common, args))
}
