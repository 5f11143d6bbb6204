//! The clock process: publishes Tick{k}, waits for every participant's Ack{k}, and in real-time
//! mode paces ticks to the wall clock. Writes clock.json (tick timing) at the end.

use clap::Parser;
use formation_runtime::clock_loop::{self, Pacing};
use formation_runtime::session::{serve, Program};
use formation_runtime::transport::Transport;
use formation_runtime::{exit_code, ParticipantArgs, RuntimeError, Session};
use formation_tasks::Role;
use std::time::Duration;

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
    #[arg(long, default_value_t = 300, value_parser = clap::value_parser!(u64).range(0..=1_000_000))]
    spin_us: u64,
    /// Ticks whose Tick{k} goes out only once the recorder too has acked k − 1 (the ticks of
    /// injected faults: the recorder injects them between the two ticks).
    #[arg(long, value_delimiter = ',')]
    sync_at: Vec<u64>,
    /// With --resume: still wait for every participant's READY before the first tick (a fork
    /// starts every process from a snapshot at once).
    #[arg(long, requires = "resume")]
    await_ready: bool,
}

struct Clock(Pacing);

impl Program for Clock {
    fn serve<Tr: Transport>(self, session: Session<Tr>) -> Result<(), RuntimeError> {
        clock_loop::serve(session, self.0)
    }
}

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    let pacing = Pacing {
        speedup: args.realtime.filter(|s| s.is_finite() && *s > 0.0),
        spin: Duration::from_micros(args.spin_us),
        sync_at: args.sync_at.into_iter().collect(),
        await_ready: args.await_ready,
    };
    exit_code("clock", serve(Role::Clock, &args.common, Clock(pacing)))
}
