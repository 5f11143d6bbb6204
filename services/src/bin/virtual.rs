//! A virtual robot process RVi: the leader's state in, its own state out.

use clap::Parser;
use formation_runtime::session::IndexedArgs;
use formation_runtime::task_loop::program;
use formation_tasks::participants::VirtualRobot;
use formation_tasks::Role;

#[derive(Parser)]
#[command(
    about = "formation virtual: virtual robot RVi's SBC + CTC and its own dynamics (started by `formation run`)"
)]
struct Args {
    #[command(flatten)]
    args: IndexedArgs,
}

fn main() -> std::process::ExitCode {
    let a = Args::parse().args;
    program::<VirtualRobot>(Role::Virtual(a.index), &a.common)
}
