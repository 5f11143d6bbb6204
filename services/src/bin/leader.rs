//! The leader process RL: its state in, its wheel torques out.

use clap::Parser;
use ipc_types::{names, Command, RobotState};
use services::participants::build;
use services::runtime::session::{decode, encode, TickReport};
use services::runtime::session::{serve, Participant};
use services::runtime::transport::{Sink, Transport};
use services::runtime::{exit_code, ParticipantArgs, Role, RuntimeError, Session};
use std::time::Instant;

#[derive(Parser)]
#[command(about = "formation leader: RL's IOL + CTC controller (started by `formation run`)")]
struct Args {
    #[command(flatten)]
    common: ParticipantArgs,
}

impl Participant for Args {
    fn serve<Tr: Transport>(self, session: Session<Tr>) -> Result<(), RuntimeError> {
        let run = &session.dir.run;
        let mut leader = build(&session.scenario, session.dir.run_id).leader;
        if let Some(r) = &session.resume {
            leader.resume(decode(&r.state)?);
        }
        let name = Role::Leader.name();
        let mut state = session.input::<RobotState>(&names::state(run, &name))?;
        let command = session
            .output::<Command>(&names::command(run, &name), &[Role::World, Role::Recorder])?;
        session.run_ticks(|k, waiter| {
            let mut own = None;
            let wait = waiter.until(&|| format!("RL's state of tick {k}"), || {
                state.fill(&mut own, k)
            })?;
            let start = Instant::now();
            if let Some(own) = own {
                command.send(leader.step(k, &own))?;
            }
            Ok(TickReport {
                wait,
                compute: start.elapsed(),
                rejected: state.rejected,
                state: encode(leader.state())?,
            })
        })
    }
}

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    let common = args.common.clone();
    exit_code("leader", serve(Role::Leader, &common, args))
}
