//! A follower process RFi: its state, its virtual robot's state and its scan in, torques out.

use clap::Parser;
use services::participants::Follower;
use services::runtime::session::IndexedArgs;
use services::runtime::task_loop::program;
use services::runtime::Role;

#[derive(Parser)]
#[command(
    about = "formation follower: follower RFi's planner, IOL and CTC (started by `formation run`)"
)]
struct Args {
    #[command(flatten)]
    args: IndexedArgs,
}

fn main() -> std::process::ExitCode {
    let a = Args::parse().args;
    program::<Follower>(Role::Follower(a.index), &a.common)
}
