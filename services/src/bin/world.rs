//! The world process: integrates every physical robot, publishes states and scans each tick.

use clap::Parser;
use services::participants::World;
use services::runtime::task_loop::program;
use services::runtime::{ParticipantArgs, Role};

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
