//! `formation`: run the paper's scenarios in one process or as one process per robot, and
//! report them against the paper.

mod results;
mod run;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

/// Leader-follower formation simulator (CTC + virtual structure + obstacle avoidance).
///
/// Scenarios are TOML files; a bare name like `circle` is looked up in ./configs.
/// Examples:
///   formation run eight --mode inproc --out runs/eight
///   formation results
#[derive(Parser)]
#[command(name = "formation", version, verbatim_doc_comment)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run one scenario and write summary.json and trajectory.csv.
    Run(run::RunArgs),
    /// Run every paper scenario in process and write docs/results.md (ours beside the paper's).
    Results(results::ResultsArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Run(args) => run::main(args),
        Command::Results(args) => results::main(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("formation: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
