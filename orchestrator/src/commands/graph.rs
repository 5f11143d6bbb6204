//! `formation graph`: the tick graph of a scenario, read off the same table every program
//! runs by (`services/tasks/src/graph.rs`).

use anyhow::Result;
use clap::{Args, ValueEnum};
use formation_tasks::{graph_doc, Graph, Roster};

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum Format {
    /// One stream per line, the depth of each role and the critical path.
    Text,
    /// The table of docs/ipc.md.
    Markdown,
    /// Graphviz (`formation graph --format dot | dot -Tpng > graph.png`).
    Dot,
    /// A Mermaid flowchart.
    Mermaid,
    /// Every stream and consumer, for programs.
    Json,
}

#[derive(Args, Debug)]
pub struct GraphArgs {
    /// Scenario file, or the name of one in ./configs.
    #[arg(default_value = "eight")]
    pub scenario: String,
    /// Number of followers (overrides the scenario).
    #[arg(long)]
    pub followers: Option<usize>,
    /// The graph of a run without the recorder (as `formation bench` runs the participants).
    #[arg(long)]
    pub no_recorder: bool,
    #[arg(long, value_enum, default_value_t = Format::Text)]
    pub format: Format,
}

pub fn main(args: GraphArgs) -> Result<()> {
    let (s, _) = crate::commands::run::load(&args.scenario, args.followers)?;
    let mut roster = Roster::new(s.followers.len());
    roster.recorder = !args.no_recorder;
    let g = Graph::new(roster);
    let text = match args.format {
        Format::Text => graph_doc::text(&g),
        Format::Markdown => graph_doc::markdown(&g),
        Format::Dot => graph_doc::dot(&g),
        Format::Mermaid => graph_doc::mermaid(&g),
        Format::Json => graph_doc::json(&g),
    };
    crate::say_part!("{text}");
    Ok(())
}
