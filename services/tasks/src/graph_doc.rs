//! The tick graph as people and tools read it: plain text, the Markdown table of `docs/ipc.md`,
//! Graphviz dot, Mermaid and JSON (`formation graph`). Everything here is read off
//! [`Graph`]; nothing is written by hand.

use crate::graph::{Consumer, Graph, Lag, StreamKind, Take};
use crate::Role;
use ipc_types::RobotId;
use serde::Serialize;
use std::fmt::Write as _;

/// How one consumer takes a stream, in words.
fn taking(c: &Consumer) -> &'static str {
    match (c.take, c.lag) {
        (Take::Drain, _) => "drains",
        (Take::Wait, Lag::Same) => "tick k",
        (Take::Wait, Lag::Previous) => "tick k−1",
    }
}

fn consumers(g: &Graph, id: usize) -> String {
    g.stream(id)
        .consumers
        .iter()
        .map(|c| format!("{} ({})", c.role.name(), taking(c)))
        .collect::<Vec<_>>()
        .join(", ")
}

fn publishers(g: &Graph, id: usize) -> String {
    let p = &g.stream(id).publishers;
    if p.len() > 3 {
        format!(
            "{}, {} … {}",
            p[0].name(),
            p[1].name(),
            p[p.len() - 1].name()
        )
    } else {
        p.iter().map(Role::name).collect::<Vec<_>>().join(", ")
    }
}

/// The critical path: `clock -tick-> world -state/RL-> RV1 …`.
pub fn critical_path(g: &Graph) -> String {
    let hops = g.critical_path();
    let mut s = hops
        .first()
        .map(|(from, _, _)| from.name())
        .unwrap_or_default();
    for (_, id, to) in &hops {
        let _ = write!(s, " -{}-> {}", g.stream(*id).short_name(), to.name());
    }
    format!("{} hops: {s}", hops.len())
}

/// Plain text, one stream per line.
pub fn text(g: &Graph) -> String {
    let mut s = format!(
        "tick graph of a run with {} followers{}\n\nroles (depth, hops after Tick{{k}}):\n",
        g.roster.followers,
        if g.roster.recorder {
            " and the recorder"
        } else {
            ", without the recorder"
        }
    );
    let roles: Vec<String> = g
        .roles()
        .iter()
        .map(|r| format!("{} {}", r.name(), g.depth(*r)))
        .collect();
    let _ = writeln!(
        s,
        "  {}\n\nstreams (publisher → consumers, the tick each input belongs to):",
        roles.join(", ")
    );
    let width = g
        .streams
        .iter()
        .map(|st| st.short_name().len())
        .max()
        .unwrap_or(0);
    for (id, st) in g.streams.iter().enumerate() {
        let _ = writeln!(
            s,
            "  {:<width$}  {:<12}  {} → {}",
            st.short_name(),
            st.payload.name(),
            publishers(g, id),
            consumers(g, id),
        );
    }
    let _ = writeln!(s, "\ncritical path, {}", critical_path(g));
    if let Some(w) = recorder_window(g) {
        let _ = writeln!(s, "{w}");
    }
    s
}

/// A stream's name with its follower written `RFi`/`RVi` and its participant `<participant>`.
fn general_name(kind: &StreamKind) -> String {
    let robot = |r: &RobotId| match r.role {
        RobotId::LEADER => "RL".to_string(),
        RobotId::VIRTUAL => "RVi".to_string(),
        _ => "RFi".to_string(),
    };
    match kind {
        StreamKind::Tick => "tick".into(),
        StreamKind::State(r) => format!("state/{}", robot(r)),
        StreamKind::Virtual(r) => format!("virtual/{}", robot(r)),
        StreamKind::Next(r) => format!("next/{}", robot(r)),
        StreamKind::Scan(r) => format!("scan/{}", robot(r)),
        StreamKind::Command(r) => format!("command/{}", robot(r)),
        StreamKind::Ack => "ack".into(),
        StreamKind::Snapshot(_) => "snapshot/<participant>".into(),
        StreamKind::Named(n) => (*n).to_string(),
    }
}

/// A role with its follower written `RFi`/`RVi`.
fn general_role(r: Role) -> String {
    match r {
        Role::Follower(_) => "RFi".into(),
        Role::Virtual(_) => "RVi".into(),
        r => r.name(),
    }
}

/// The Markdown of `docs/ipc.md`: one row per kind of stream (those of one follower stand for
/// every follower's), then the critical path.
pub fn markdown(g: &Graph) -> String {
    let mut s = String::from(
        "| service | payload | publisher | consumers (the tick each input belongs to) |\n|---|---|---|---|\n",
    );
    let mut seen = std::collections::BTreeSet::new();
    for st in &g.streams {
        let name = general_name(&st.kind);
        if !seen.insert(name.clone()) {
            continue;
        }
        let publishers = match &st.kind {
            StreamKind::Ack => "every participant but the clock".to_string(),
            StreamKind::Snapshot(_) => "every participant".to_string(),
            _ => st
                .publishers
                .iter()
                .map(|r| general_role(*r))
                .collect::<Vec<_>>()
                .join(", "),
        };
        let mut consumers: Vec<String> = Vec::new();
        for c in &st.consumers {
            let item = format!("{} ({})", general_role(c.role), taking(c));
            let every = format!("every {item}");
            if consumers.contains(&item) {
                let at = consumers.iter().position(|x| *x == item).unwrap_or(0);
                consumers[at] = every;
            } else if !consumers.contains(&every) {
                consumers.push(item);
            }
        }
        let _ = writeln!(
            s,
            "| `formation/<run>/{name}` | `{}` | {publishers} | {} |",
            st.payload.name(),
            consumers.join(", ")
        );
    }
    let _ = writeln!(s, "\nCritical path, {}.", critical_path(g));
    if let Some(w) = recorder_window(g) {
        let _ = writeln!(s, "{w}");
    }
    s
}

/// What the clock waits for of the recorder, if the run has one.
fn recorder_window(g: &Graph) -> Option<String> {
    g.ack_index(Role::Recorder)?;
    Some(format!(
        "The clock starts Tick{{k+1}} once every participant has acked k and the recorder \
         k − {}: the recorder is off the path unless it falls that far behind. The recorder \
         acks every {every} ticks, and the last tick and each tick before a kill or stop. It \
         reads the others' acks every {every} ticks too, and at each look while a fault is \
         under way, someone has died or a recording logs them.",
        g.ack_window(Role::Recorder),
        every = crate::graph::RECORDER_ACK_EVERY
    ))
}

/// Graphviz dot: a node per role, an edge per stream and consumer.
pub fn dot(g: &Graph) -> String {
    let mut s = String::from("digraph tick {\n  rankdir=LR;\n  node [shape=box];\n");
    for (id, st) in g.streams.iter().enumerate() {
        for p in &st.publishers {
            for c in &st.consumers {
                let style = match (c.take, c.lag) {
                    (Take::Drain, _) => " style=dotted",
                    (_, Lag::Previous) => " style=dashed",
                    _ => "",
                };
                let _ = writeln!(
                    s,
                    "  \"{}\" -> \"{}\" [label=\"{}\"{style}];",
                    p.name(),
                    c.role.name(),
                    g.stream(id).short_name()
                );
            }
        }
    }
    s.push_str("}\n");
    s
}

/// A Mermaid flowchart, as dot.
pub fn mermaid(g: &Graph) -> String {
    let mut s = String::from("flowchart LR\n");
    for st in &g.streams {
        for p in &st.publishers {
            for c in &st.consumers {
                let arrow = match (c.take, c.lag) {
                    (Take::Drain, _) => "-.->",
                    (_, Lag::Previous) => "==>",
                    _ => "-->",
                };
                let _ = writeln!(
                    s,
                    "  {} {arrow}|{}| {}",
                    p.name(),
                    st.short_name(),
                    c.role.name()
                );
            }
        }
    }
    s
}

#[derive(Serialize)]
struct JsonConsumer {
    role: String,
    lag: &'static str,
    waits: bool,
    woken: bool,
}

#[derive(Serialize)]
struct JsonStream {
    service: String,
    payload: &'static str,
    publishers: Vec<String>,
    consumers: Vec<JsonConsumer>,
}

#[derive(Serialize)]
struct JsonGraph {
    followers: u32,
    recorder: bool,
    depths: Vec<(String, u32)>,
    streams: Vec<JsonStream>,
    critical_path: Vec<(String, String, String)>,
}

/// JSON, every stream and consumer with its lag, and the critical path.
pub fn json(g: &Graph) -> String {
    let view = JsonGraph {
        followers: g.roster.followers,
        recorder: g.roster.recorder,
        depths: g.roles().iter().map(|r| (r.name(), g.depth(*r))).collect(),
        streams: g
            .streams
            .iter()
            .map(|st| JsonStream {
                service: format!("formation/<run>/{}", st.short_name()),
                payload: st.payload.name(),
                publishers: st.publishers.iter().map(Role::name).collect(),
                consumers: st
                    .consumers
                    .iter()
                    .map(|c| JsonConsumer {
                        role: c.role.name(),
                        lag: match c.lag {
                            Lag::Same => "k",
                            Lag::Previous => "k-1",
                        },
                        waits: c.take == Take::Wait,
                        woken: c.wake,
                    })
                    .collect(),
            })
            .collect(),
        critical_path: g
            .critical_path()
            .iter()
            .map(|(f, id, t)| (f.name(), g.stream(*id).short_name(), t.name()))
            .collect(),
    };
    serde_json::to_string_pretty(&view).unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Roster;

    #[test]
    fn docs_ipc_md_shows_the_graph_of_the_default_scenario() {
        let doc =
            std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../../docs/ipc.md"))
                .unwrap_or_default();
        let table = markdown(&Graph::new(Roster::new(2)));
        assert!(
            doc.contains(&table),
            "docs/ipc.md is out of date; its graph section must read:\n\n{table}"
        );
    }

    #[test]
    fn every_rendering_names_every_stream() {
        let g = Graph::new(Roster::new(3));
        for st in &g.streams {
            let name = st.short_name();
            assert!(text(&g).contains(&name), "text lacks {name}");
            assert!(
                dot(&g).contains(&name) || st.consumers.is_empty(),
                "dot lacks {name}"
            );
            assert!(json(&g).contains(&name), "json lacks {name}");
        }
        let j: serde_json::Value = serde_json::from_str(&json(&g)).unwrap();
        assert_eq!(j["critical_path"].as_array().unwrap().len(), 3);
    }
}
