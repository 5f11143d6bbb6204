//! A follower process RFi: its state, its virtual robot's state and its scan in, torques out.

use clap::Parser;
use formation_runtime::session::IndexedArgs;
use formation_runtime::task_loop::program;
use formation_tasks::participants::Follower;
use formation_tasks::Role;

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
