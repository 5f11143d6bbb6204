//! The leader process RL: its state in, its wheel torques out.

use clap::Parser;
use services::participants::Leader;
use services::runtime::task_loop::program;
use services::runtime::{ParticipantArgs, Role};

#[derive(Parser)]
#[command(about = "formation leader: RL's IOL + CTC controller (started by `formation run`)")]
struct Args {
    #[command(flatten)]
    common: ParticipantArgs,
}

fn main() -> std::process::ExitCode {
    program::<Leader>(Role::Leader, &Args::parse().common)
}
