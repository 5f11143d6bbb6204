//! A virtual robot process RVi: the leader's state in, its own state out.

use clap::Parser;
use ipc_types::{names, RobotState, VirtualState};
use services::participants::build;
use services::runtime::session::{decode, encode, TickReport};
use services::runtime::session::{serve, Participant};
use services::runtime::transport::{Sink, Transport};
use services::runtime::{exit_code, ParticipantArgs, Role, RuntimeError, Session};
use std::time::Instant;

#[derive(Parser)]
#[command(
    about = "formation virtual: virtual robot RVi's SBC + CTC and its own dynamics (started by `formation run`)"
)]
struct Args {
    #[command(flatten)]
    common: ParticipantArgs,
    /// Which virtual robot, 1-based (RV1, RV2, ...).
    #[arg(long)]
    index: u32,
}

impl Participant for Args {
    fn serve<Tr: Transport>(self, session: Session<Tr>) -> Result<(), RuntimeError> {
        let args = self;
        let role = Role::Virtual(args.index);
        let run = &session.dir.run;
        let mut rv = build(&session.scenario, session.dir.run_id)
            .take_virtual(args.index)
            .map_err(RuntimeError::Other)?;
        if let Some(r) = &session.resume {
            rv.resume(decode(&r.state)?);
        }
        let mut leader = session.input::<RobotState>(&names::state(run, &Role::Leader.name()))?;
        let output = session.output::<VirtualState>(
            &names::virtual_state(run, &role.name()),
            &[Role::Follower(args.index), Role::Recorder],
        )?;
        session.run_ticks(|k, waiter| {
            let mut l = None;
            let wait = waiter.until(&|| format!("RL's state of tick {k}"), || {
                leader.fill(&mut l, k)
            })?;
            let start = Instant::now();
            if let Some(l) = l {
                output.send(rv.step(k, &l))?;
            }
            Ok(TickReport {
                wait,
                compute: start.elapsed(),
                rejected: leader.rejected,
                state: encode(rv.state())?,
            })
        })
    }
}

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    let common = args.common.clone();
    exit_code("virtual", serve(Role::Virtual(args.index), &common, args))
}
