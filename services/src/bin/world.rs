//! The world process: integrates every physical robot, publishes states and scans each tick.

use clap::Parser;
use ipc_types::{names, Command, RobotState, Scan, Tick};
use services::participants::{build, world::WorldOutput};
use services::runtime::ports::{fill_all, rejected};
use services::runtime::session::{decode, encode, TickReport};
use services::runtime::session::{serve, Participant};
use services::runtime::transport::{Sink, Transport};
use services::runtime::{exit_code, ParticipantArgs, Role, RuntimeError, Session};
use std::time::Instant;

#[derive(Parser)]
#[command(
    about = "formation world: the plant of every physical robot (started by `formation run`)"
)]
struct Args {
    #[command(flatten)]
    common: ParticipantArgs,
}

impl Participant for Args {
    fn serve<Tr: Transport>(self, session: Session<Tr>) -> Result<(), RuntimeError> {
        let run = &session.dir.run;
        let mut world = build(&session.scenario, session.dir.run_id).world;
        if let Some(r) = &session.resume {
            world.resume(decode(&r.state)?);
        }
        let robots = world.robots().to_vec();
        let mut ticks = session.input::<Tick>(&names::tick(run))?;
        let mut commands = robots
            .iter()
            .map(|id| session.input::<Command>(&names::command(run, &id.name())))
            .collect::<Result<Vec<_>, _>>()?;
        let states = robots
            .iter()
            .map(|id| {
                let consumers = session.roster.state_consumers(*id);
                session.output::<RobotState>(&names::state(run, &id.name()), &consumers)
            })
            .collect::<Result<Vec<_>, _>>()?;
        let scans = (1..=session.roster.followers)
            .map(|i| {
                session.output::<Scan>(
                    &names::scan(run, &Role::Follower(i).name()),
                    &[Role::Follower(i)],
                )
            })
            .collect::<Result<Vec<_>, _>>()?;
        let mut out = WorldOutput::default();
        let mut received: Vec<Option<Command>> = vec![None; robots.len()];
        session.run_ticks(|k, waiter| {
            let mut tick = None;
            received.iter_mut().for_each(|c| *c = None);
            let wait = waiter.until(
                &|| format!("tick {k} and the commands of tick {}", k.saturating_sub(1)),
                || {
                    let commands_in = k == 0 || fill_all(&mut received, &mut commands, k - 1)?;
                    Ok(ticks.fill(&mut tick, k)? & commands_in)
                },
            )?;
            let start = Instant::now();
            let cmds: Vec<Command> = received.iter().flatten().copied().collect();
            world.step(k, &cmds, &mut out);
            for (o, s) in states.iter().zip(&out.states) {
                o.send(*s)?;
            }
            for (o, s) in scans.iter().zip(&out.scans) {
                o.send(*s)?;
            }
            Ok(TickReport {
                wait,
                compute: start.elapsed(),
                rejected: ticks.rejected + rejected(&commands),
                state: encode(world.state())?,
            })
        })
    }
}

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    let common = args.common.clone();
    exit_code("world", serve(Role::World, &common, args))
}
