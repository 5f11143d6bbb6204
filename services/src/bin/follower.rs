//! A follower process RFi: its state, its virtual robot's state and its scan in, torques out.

use clap::Parser;
use ipc_types::{names, Command, RobotState, Scan, VirtualState};
use services::participants::build;
use services::runtime::session::{decode, encode, TickReport};
use services::runtime::session::{serve, Participant};
use services::runtime::transport::{Sink, Transport};
use services::runtime::{exit_code, ParticipantArgs, Role, RuntimeError, Session};
use std::time::Instant;

#[derive(Parser)]
#[command(
    about = "formation follower: follower RFi's planner, IOL and CTC (started by `formation run`)"
)]
struct Args {
    #[command(flatten)]
    common: ParticipantArgs,
    /// Which follower, 1-based (RF1, RF2, ...).
    #[arg(long)]
    index: u32,
}

impl Participant for Args {
    fn serve<Tr: Transport>(self, session: Session<Tr>) -> Result<(), RuntimeError> {
        let args = self;
        let role = Role::Follower(args.index);
        let run = &session.dir.run;
        let mut follower = build(&session.scenario, session.dir.run_id)
            .take_follower(args.index)
            .map_err(RuntimeError::Other)?;
        if let Some(r) = &session.resume {
            follower.resume(decode(&r.state)?);
        }
        let name = role.name();
        let mut state = session.input::<RobotState>(&names::state(run, &name))?;
        let mut rv = session.input::<VirtualState>(&names::virtual_state(
            run,
            &Role::Virtual(args.index).name(),
        ))?;
        let mut scan = session.input::<Scan>(&names::scan(run, &name))?;
        let command = session
            .output::<Command>(&names::command(run, &name), &[Role::World, Role::Recorder])?;
        session.run_ticks(|k, waiter| {
            let (mut s, mut v, mut sc) = (None, None, None);
            let wait = waiter.until(
                &|| {
                    format!(
                        "{name}'s state, RV{}'s state and the scan of tick {k}",
                        args.index
                    )
                },
                || Ok(state.fill(&mut s, k)? & rv.fill(&mut v, k)? & scan.fill(&mut sc, k)?),
            )?;
            let start = Instant::now();
            if let (Some(s), Some(v), Some(sc)) = (s, v, sc) {
                command.send(follower.step(k, &s, &v, &sc))?;
            }
            Ok(TickReport {
                wait,
                compute: start.elapsed(),
                rejected: state.rejected + rv.rejected + scan.rejected,
                state: encode(follower.state())?,
            })
        })
    }
}

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    let common = args.common.clone();
    exit_code("follower", serve(Role::Follower(args.index), &common, args))
}
