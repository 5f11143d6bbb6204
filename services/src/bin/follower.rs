//! A follower process RFi: its state, its virtual robot's state and its scan in, torques out.

use clap::Parser;
use services::participants::Follower;
use services::runtime::task_loop::program;
use services::runtime::{ParticipantArgs, Role};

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

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    program::<Follower>(Role::Follower(args.index), &args.common)
}
