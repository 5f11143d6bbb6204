//! `formation`: run the paper's scenarios in one process or as one process per robot, and
//! report them against the paper.

mod bench;
mod commands;
mod hosts;
mod output;
mod pages;
mod progress;
mod ros2;
mod run;
mod scratch;
mod view;

use clap::{Parser, Subcommand};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// Leader-follower formation simulator (CTC + virtual structure + obstacle avoidance).
///
/// Scenarios are TOML files; a bare name like `circle` is looked up in ./configs.
/// Every robot runs as its own process (clock, world, leader, virtual, follower) over
/// iceoryx2, unless `--mode inproc`.
/// Examples:
///   formation run                          the eight, distributed, into runs/eight
///   formation run obstacles --realtime     paced to 10 ms per tick
///   formation run circle --mode inproc --followers 8
///   formation ps                           live runs and their participants
///   formation results                      writes docs/results.md
#[derive(Parser)]
#[command(name = "formation", version, verbatim_doc_comment)]
struct Cli {
    /// Folder for the runs' live files (iceoryx2 resources, pids, status): it must be yours,
    /// writable by nobody else, and at most 30 bytes long [default: $FORMATION_RUNTIME_DIR,
    /// else $XDG_RUNTIME_DIR/formation, else formation-<uid> in $TMPDIR, else in /dev/shm if
    /// it is tmpfs, else in /tmp]
    #[arg(long, global = true)]
    runtime_dir: Option<std::path::PathBuf>,
    /// More log lines on stderr (-v: info, -vv: debug).
    #[arg(long, short, global = true, action = clap::ArgAction::Count)]
    verbose: u8,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run one scenario and write summary.json and trajectory.csv.
    Run(commands::run::RunArgs),
    /// Measure the lockstep loop: tick latency, ticks/s and CPU per tick over iceoryx2 and a
    /// Unix-socket baseline, for each wait strategy and follower count, against the in-process
    /// baseline; a two-process ping-pong; optionally real-time runs and docs/benchmarks.md.
    Bench(bench::BenchArgs),
    /// The answering side of `formation bench`'s ping-pong (started by it).
    #[command(hide = true)]
    BenchPeer(bench::PeerArgs),
    /// Run every paper scenario in process and write docs/results.md (ours beside the paper's).
    Results(pages::results::ResultsArgs),
    /// Draw the paper's figures (paths, kinematic and wheel errors, formation) as PNG from a
    /// run folder, with report.md beside the paper's values.
    Report(pages::report::ReportArgs),
    /// Print the tick graph: who publishes what, who consumes it at which tick, the critical
    /// path (text, markdown, dot, mermaid or json).
    Graph(commands::graph::GraphArgs),
    /// Compare two runs: identical to the bit, or the first tick, robot and quantities where
    /// they part and each robot's largest deviation after (exit 0 identical, 1 not, 2 error).
    Diff(commands::diff::DiffArgs),
    /// Re-run one participant on the inputs a recording holds for it and compare every message
    /// it publishes with the recorded one: identical, or the first tick, stream and field where
    /// they part (exit 0 identical, 1 not, 2 error); --scenario for a what-if, --external for
    /// a program of one's own (the Python client) in its place.
    Replay(commands::replay::ReplayArgs),
    /// Kill, stop or continue a participant of a live run.
    Fault(commands::fault::FaultArgs),
    /// List the live runs and their participants.
    Ps(commands::ps::PsArgs),
    /// Print the wire types' layouts (name, iceoryx2 type name, size, alignment, every field's
    /// offset and size) as JSON, the table other languages check their structs against.
    Layout(commands::layout::LayoutArgs),
    /// Remove what dead runs left behind (iceoryx2 files, run folders).
    Clean(commands::clean::CleanArgs),
    /// Lend this host to runs whose orchestrator is on another (`formation run --host …
    /// --place …`): starts this installation's participant programs on request, for an
    /// orchestrator that presents the token (docs/multihost.md). Runs until Ctrl-C.
    Agent(hosts::agent::AgentArgs),
    /// Make the certificates of TLS between hosts: an authority in DIR (made once, reused) and
    /// for each host a key and certificate it signs, naming the addresses the host listens on
    /// (docs/multihost.md).
    Certs(commands::certs::CertsArgs),
}

/// Refuses a runtime folder that is not the user's own before a command uses it: commands that
/// start processes make it if it is missing; those that only look at it accept that it is.
fn check_runtime_dir(
    command: &Command,
    runtime_dir: &std::path::Path,
) -> Result<(), formation_runtime::RuntimeError> {
    use formation_runtime::run_dir::checked_runtime_dir;
    let create = match command {
        Command::Run(a) if a.mode == commands::run::Mode::Inproc => return Ok(()),
        Command::Run(_) => true,
        Command::Bench(a) if a.from_json.is_some() => return Ok(()),
        Command::Bench(_) => true,
        Command::BenchPeer(_) | Command::Agent(_) => true,
        Command::Ps(_) | Command::Fault(_) | Command::Clean(_) => false,
        Command::Results(_)
        | Command::Report(_)
        | Command::Graph(_)
        | Command::Layout(_)
        | Command::Certs(_)
        | Command::Diff(_) => return Ok(()),
        // a replay with --external is a run of its own
        Command::Replay(a) => match a.external {
            true => true,
            false => return Ok(()),
        },
    };
    if !create && std::fs::symlink_metadata(runtime_dir).is_err() {
        return Ok(());
    }
    checked_runtime_dir(runtime_dir, create)
}

/// Logs on stderr at the level `-v` asks for (errors only for `run --quiet`), colour only for a
/// terminal, and the watches that turn Zenoh's debug lines about refused sessions into our
/// messages.
fn start_logging(quiet: bool, verbose: u8) {
    use tracing_subscriber::filter::Targets;
    use tracing_subscriber::prelude::*;
    let level = match (quiet, verbose) {
        (true, _) => tracing::Level::ERROR,
        (_, 0) => tracing::Level::WARN,
        (_, 1) => tracing::Level::INFO,
        _ => tracing::Level::DEBUG,
    };
    // Zenoh's own log lines (with their source paths) only with -vv: what matters of them comes
    // back as our errors, said plainly
    let zenoh_level = match verbose >= 2 {
        true => tracing::level_filters::LevelFilter::from_level(level),
        false => tracing::level_filters::LevelFilter::OFF,
    };
    tracing_subscriber::registry()
        .with(
            tracing_subscriber::fmt::layer()
                .with_writer(std::io::stderr)
                .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
                .with_target(false)
                .with_filter(
                    Targets::new()
                        .with_default(level)
                        .with_target("zenoh", zenoh_level),
                ),
        )
        .with(
            hosts::agent::RefusalWatch
                .with_filter(Targets::new().with_targets(hosts::agent::REFUSAL_TARGETS)),
        )
        .with(hosts::EstablishmentWatch.with_filter(
            Targets::new().with_target(hosts::ESTABLISHMENT_TARGET, tracing::Level::DEBUG),
        ))
        // what the run says, to a live view's log too
        .with(
            view::tap::Tap.with_filter(
                Targets::new()
                    .with_target("orchestrator", tracing::Level::INFO)
                    .with_target("formation", tracing::Level::INFO)
                    .with_target("formation_runtime", tracing::Level::INFO),
            ),
        )
        .init();
}

/// The signals that stop `formation` as Ctrl-C does: they set the flag the run loop looks at,
/// which stops the participants SIGINT → SIGTERM → SIGKILL and removes the run's files.
const STOPPING: [i32; 7] = [
    signal_hook::consts::SIGINT,
    signal_hook::consts::SIGTERM,
    // the terminal closed
    signal_hook::consts::SIGHUP,
    signal_hook::consts::SIGQUIT,
    signal_hook::consts::SIGUSR1,
    signal_hook::consts::SIGUSR2,
    signal_hook::consts::SIGALRM,
];

fn main() -> ExitCode {
    // a `formation run` a benchmark started dies with it, before it has made anything
    // (orchestrator/src/bench/commands.rs); without FORMATION_DIE_WITH this does nothing
    formation_runtime::lifeline::die_with_parent();
    let cli = Cli::parse();
    // before any thread: Zenoh reads it when it first starts, and every participant this
    // process starts inherits it
    if let Err(e) = formation_runtime::zenoh_link::one_runtime() {
        eprintln!("formation: error: {e}");
        return ExitCode::FAILURE;
    }
    // its own exit status: 0 identical, 1 different, 2 unreadable
    if let Command::Diff(args) = cli.command {
        return commands::diff::main(args);
    }
    // `run --quiet` prints nothing but errors, whatever this process or its participants meet
    let quiet = matches!(&cli.command, Command::Run(a) if a.quiet);
    if quiet {
        formation_runtime::be_quiet();
    }
    start_logging(quiet, cli.verbose);
    let runs_processes = matches!(
        cli.command,
        Command::Run(_) | Command::Bench(_) | Command::Agent(_)
    );
    let interruptible =
        runs_processes || matches!(cli.command, Command::Results(_) | Command::Report(_));
    let runtime_dir = cli
        .runtime_dir
        .unwrap_or_else(formation_runtime::run_dir::runtime_dir);
    let stop = Arc::new(AtomicBool::new(false));
    for signal in STOPPING {
        if let Err(e) = signal_hook::flag::register(signal, Arc::clone(&stop)) {
            eprintln!("formation: error: cannot catch signal {signal}: {e}");
            return ExitCode::FAILURE;
        }
    }
    if let Err(e) = check_runtime_dir(&cli.command, &runtime_dir) {
        eprintln!("formation: error: {e}");
        return ExitCode::FAILURE;
    }
    if let Command::Replay(args) = cli.command {
        return commands::replay::main(args, &runtime_dir, &stop);
    }
    let is_run = matches!(cli.command, Command::Run(_));
    let result = dispatch(cli.command, &runtime_dir, &stop);
    if is_run && result.is_ok() && stop.load(Ordering::Relaxed) {
        // the signal came once the run was written: it stands, and nothing was removed
        eprintln!("formation: a stop signal came after the run was complete: it is kept");
        return ExitCode::SUCCESS;
    }
    if interruptible && stop.load(Ordering::Relaxed) {
        match runs_processes {
            true => eprintln!(
                "formation: interrupted; every participant stopped and the run's files removed"
            ),
            false => eprintln!("formation: interrupted"),
        }
        return ExitCode::from(130);
    }
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("formation: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// Runs `command`.
fn dispatch(
    command: Command,
    runtime_dir: &std::path::Path,
    stop: &Arc<AtomicBool>,
) -> anyhow::Result<()> {
    match command {
        Command::Run(args) => commands::run::main(args, runtime_dir, Arc::clone(stop)),
        Command::Results(args) => pages::results::main(args, stop),
        Command::Bench(args) => bench::main(args, runtime_dir, Arc::clone(stop)),
        Command::BenchPeer(args) => bench::peer_main(args, runtime_dir, Arc::clone(stop)),
        Command::Ps(args) => commands::ps::main(args, runtime_dir, stop),
        Command::Report(args) => pages::report::main(args, stop),
        Command::Fault(args) => commands::fault::main(args, runtime_dir),
        Command::Graph(args) => commands::graph::main(args),
        Command::Layout(args) => commands::layout::main(args),
        // their own exit status (0 identical, 1 different, 2 error): answered in main
        Command::Diff(_) | Command::Replay(_) => anyhow::bail!("answered before dispatch"),
        Command::Clean(args) => commands::clean::main(args, runtime_dir),
        Command::Certs(args) => commands::certs::main(args),
        Command::Agent(args) => {
            hosts::agent::run(args, runtime_dir.to_path_buf(), Arc::clone(stop))
        }
    }
}

/// No command line, however odd, panics `formation`: every argument list parses or is refused
/// by clap, and a run's arguments are then checked (scenario, overrides, faults, policies)
/// without starting anything.
#[cfg(test)]
mod no_panic {
    use super::*;
    use proptest::prelude::*;

    fn word() -> impl Strategy<Value = String> {
        prop_oneof![
            prop::sample::select(vec![
                "run",
                "circle",
                "eight",
                "obstacles",
                "nope",
                "--mode",
                "inproc",
                "distributed",
                "--followers",
                "--fault",
                "--policy",
                "--realtime",
                "--give-up",
                "--wait",
                "spin",
                "--spin-budget-us",
                "--out",
                "--record",
                "bench",
                "--ticks",
                "ps",
                "--json",
                "clean",
                "fault",
                "kill",
                "RF1",
                "report",
                "results",
                "kill:RF1@1s",
                "stop:RL@5s+2s",
                "delay:RV2@3s+1s=30ms",
                "RF1=brake",
                "world=hold",
                "0",
                "1",
                "100",
                "101",
                "-1",
                "1e20",
                "nan",
                "inf",
                "@",
                "=",
            ])
            .prop_map(String::from),
            "[a-zA-Z0-9:@+=.,_-]{0,12}",
            "\\PC{0,8}",
        ]
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]

        #[test]
        fn any_command_line_parses_or_is_refused(words in proptest::collection::vec(word(), 0..8)) {
            let argv = std::iter::once("formation".to_string()).chain(words);
            if let Ok(Cli { command: Command::Run(args), .. }) = Cli::try_parse_from(argv) {
                let _ = commands::run::prepare(&args);
            }
        }
    }
}

/// `--external` names a participant program of the run, once, and not the clock.
#[cfg(test)]
mod external_flag {
    use super::*;

    fn prepared(args: &[&str]) -> anyhow::Result<commands::run::Prepared> {
        let argv = ["formation", "run", "circle"].iter().chain(args);
        match Cli::try_parse_from(argv) {
            Ok(Cli {
                command: Command::Run(a),
                ..
            }) => commands::run::prepare(&a),
            _ => panic!("{args:?} does not parse"),
        }
    }

    #[test]
    fn external_participants_are_checked() {
        let p = prepared(&["--external", "RF2", "--external", "world"]).unwrap();
        assert_eq!(
            p.external,
            vec![
                formation_tasks::Role::Follower(2),
                formation_tasks::Role::World
            ]
        );
        for (args, says) in [
            (&["--external", "RF3"][..], "no such participant"),
            (&["--external", "clock"][..], "cannot be external"),
            (&["--external", "recorder"][..], "no such participant"),
            (
                &["--external", "RF1", "--external", "RF1"][..],
                "given twice",
            ),
            (
                &["--external", "RF1", "--mode", "inproc"][..],
                "does not apply",
            ),
            (
                &["--external", "RF1", "--fault", "kill:RF1@1s"][..],
                "is --external",
            ),
        ] {
            let e = format!("{:#}", prepared(args).err().expect("refused"));
            assert!(e.contains(says), "{args:?}: {e}");
        }
    }

    #[test]
    fn pinning_is_for_processes() {
        assert!(prepared(&["--pin"]).is_ok());
        let e = format!(
            "{:#}",
            prepared(&["--pin", "--mode", "inproc"])
                .err()
                .expect("refused")
        );
        assert!(e.contains("does not apply to --mode inproc"), "{e}");
    }
}
