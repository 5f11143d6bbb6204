//! The leader process RL: its state in, its wheel torques out.

use clap::Parser;
use formation_runtime::task_loop::program;
use formation_runtime::ParticipantArgs;
use formation_tasks::participants::Leader;
use formation_tasks::Role;

#[derive(Parser)]
#[command(about = "formation leader: RL's IOL + CTC controller (started by `formation run`)")]
struct Args {
    #[command(flatten)]
    common: ParticipantArgs,
}

fn main() -> std::process::ExitCode {
    program::<Leader>(Role::Leader, &Args::parse().common)
}
