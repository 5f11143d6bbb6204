//! A virtual robot process RVi: the leader's state in, its own state out.

use clap::Parser;
use services::participants::VirtualRobot;
use services::runtime::task_loop::program;
use services::runtime::{ParticipantArgs, Role};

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

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    program::<VirtualRobot>(Role::Virtual(args.index), &args.common)
}
