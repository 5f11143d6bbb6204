//! The world process: integrates every physical robot, publishes states and scans each tick.

use clap::Parser;
use formation_runtime::task_loop::program;
use formation_runtime::ParticipantArgs;
use formation_tasks::participants::World;
use formation_tasks::Role;

#[derive(Parser)]
#[command(
    about = "formation world: the plant of every physical robot (started by `formation run`)"
)]
struct Args {
    #[command(flatten)]
    common: ParticipantArgs,
}

fn main() -> std::process::ExitCode {
    program::<World>(Role::World, &Args::parse().common)
}
