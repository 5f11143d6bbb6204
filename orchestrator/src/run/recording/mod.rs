//! `--record run.mcap`: a run as Foxglove draws it and every message of it as it was sent.
//!
//! - The Foxglove channels ([`foxglove`]): `/tf`, `/scene`, `/paths`, `/errors/<robot>` and
//!   `/log`, on Foxglove's protobuf schemas, drawn as the live view (`--foxglove`) draws them,
//!   so the recording opens in Foxglove with the layout of docs/foxglove.
//! - The run's own channels ([`json`]): every message of every stream of the tick graph as it
//!   was sent, JSON with a JSON schema (readable without protobuf, by Python's `mcap`), and
//!   `/faults`, one message per fault at the tick it was injected or, for a death nobody
//!   injected, detected. They are what a replay of the run reads, so they stay beside the
//!   drawing, which holds only what a viewer needs.
//!
//! Chunks are lz4-compressed. Log and publish times are the simulated time t_k from 0, so a
//! recording of the same scenario is the same in process and distributed, except that only
//! distributed runs have acks, faults and stalls.

pub mod foxglove;
pub mod json;
pub mod read;

use crate::run::faults::FaultRecord;
use anyhow::{Context, Result};
use formation_tasks::record::{Frame, FrameSink, Recorder};
use formation_tasks::{Graph, Roster};
use ipc_types::{Ack, Payload};
use json::*;
use mcap::records::MessageHeader;
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

/// The channel of the run's faults.
pub const FAULTS: &str = "/faults";

/// Every fault of the run, on [`FAULTS`] of `recorder`'s recording if it makes one: each
/// fault's record as the summary has it, with the tick it is logged at; and on the log, what
/// happened at each of its ticks.
pub fn write_faults(recorder: &mut Recorder<'_>, faults: &[FaultRecord]) -> Result<()> {
    for f in faults {
        let tick = f.tick_injected.or(f.tick_detected).unwrap_or(0);
        let mut value = serde_json::to_value(f).context("a fault as JSON")?;
        if let Value::Object(fields) = &mut value {
            fields.insert("tick".into(), tick.into());
        }
        recorder
            .event(FAULTS, tick, &value)
            .context("recording a fault")?;
        for (tick, warning, text) in f.log_lines() {
            recorder
                .note(tick, warning, &text)
                .context("recording a fault")?;
        }
    }
    Ok(())
}

/// Every stall of the run, on the log of `recorder`'s recording if it makes one.
pub fn write_stalls(
    recorder: &mut Recorder<'_>,
    stalls: &[formation_runtime::report::Stall],
) -> Result<()> {
    for s in stalls {
        let note = crate::view::track::Note::of_stall(s);
        recorder
            .note(
                note.tick,
                note.level == crate::view::track::Level::Warning,
                &note.text,
            )
            .context("recording a stall")?;
    }
    Ok(())
}

/// The MCAP recording of a run of `s` at `path`, if one was asked for.
pub fn open(
    path: Option<&Path>,
    s: &formation_tasks::scenario::Scenario,
) -> Result<Option<Box<dyn FrameSink>>> {
    Ok(match path {
        Some(p) => Some(Box::new(McapSink::create(p, s)?)),
        None => None,
    })
}

/// The name of the recording's metadata record: the resolved scenario (`scenario`, TOML, as
/// scenario.toml holds it) and the wire protocol's version (`protocol`), what a replay needs.
pub const METADATA: &str = "formation";

/// An MCAP file being written.
pub struct McapSink {
    writer: mcap::Writer<BufWriter<File>>,
    dt: f64,
    channels: BTreeMap<String, u16>,
    /// The channel topic of each stream of the tick graph, by index (none for snapshots).
    topics: Vec<Option<String>>,
    sequence: BTreeMap<u16, u32>,
    ack_names: Vec<String>,
    views: foxglove::Views,
}

impl McapSink {
    pub fn create(path: &Path, s: &formation_tasks::scenario::Scenario) -> Result<Self> {
        let followers = s.followers.len();
        let file = File::create(path).with_context(|| format!("creating {}", path.display()))?;
        let mut writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Lz4))
            .profile("")
            .create(BufWriter::new(file))
            .context("starting the MCAP file")?;
        let mut ids = BTreeMap::new();
        for (name, schema) in schemas() {
            let id = writer.add_schema(name, "jsonschema", schema.to_string().as_bytes())?;
            ids.insert(name, id);
        }
        let id = |name: &str| ids.get(name).copied().unwrap_or_default();
        let (tick_s, state_s, virtual_s, scan_s, command_s, ack_s, fault_s) = (
            id("formation.Tick"),
            id("formation.RobotState"),
            id("formation.VirtualState"),
            id("formation.Scan"),
            id("formation.Command"),
            id("formation.Ack"),
            id("formation.Fault"),
        );
        let mut channels = BTreeMap::new();
        let mut add =
            |w: &mut mcap::Writer<BufWriter<File>>, topic: String, schema: u16| -> Result<()> {
                let id = w.add_channel(schema, &topic, "json", &BTreeMap::new())?;
                channels.insert(topic, id);
                Ok(())
            };
        // the topic of each stream, by its index in the graph (what a frame is indexed by)
        let mut topics = Vec::new();
        // a channel per stream of the tick graph (snapshots are not recorded)
        let graph = Graph::new(Roster::new(followers));
        for stream in &graph.streams {
            let schema = match stream.payload {
                Payload::Tick => tick_s,
                Payload::RobotState => state_s,
                Payload::VirtualState => virtual_s,
                Payload::Scan => scan_s,
                Payload::Command => command_s,
                Payload::Ack => ack_s,
                Payload::Snapshot => {
                    topics.push(None);
                    continue;
                }
            };
            let topic = format!("/{}", stream.short_name());
            add(&mut writer, topic.clone(), schema)?;
            topics.push(Some(topic));
        }
        add(&mut writer, FAULTS.into(), fault_s)?;
        writer
            .write_metadata(&mcap::records::Metadata {
                name: METADATA.into(),
                metadata: BTreeMap::from([
                    (
                        "scenario".into(),
                        toml::to_string(s).context("the scenario as TOML")?,
                    ),
                    ("protocol".into(), ipc_types::PROTOCOL_VERSION.to_string()),
                ]),
            })
            .context("writing the recording's metadata")?;
        for (topic, schema) in foxglove::Views::channels(followers) {
            let schema = match schema {
                Some(sc) => writer.add_schema(&sc.name, &sc.encoding, &sc.data)?,
                None => 0,
            };
            let id = writer.add_channel(schema, &topic, "protobuf", &BTreeMap::new())?;
            channels.insert(topic, id);
        }
        Ok(Self {
            writer,
            dt: s.dt,
            views: foxglove::Views::new(s),
            channels,
            topics,
            sequence: BTreeMap::new(),
            ack_names: graph.ackers().iter().map(|r| r.name()).collect(),
        })
    }

    fn write(&mut self, topic: &str, tick: u64, value: &Value) -> std::io::Result<()> {
        self.write_bytes(topic, tick, value.to_string().as_bytes())
    }

    fn write_bytes(&mut self, topic: &str, tick: u64, bytes: &[u8]) -> std::io::Result<()> {
        let Some(&channel_id) = self.channels.get(topic) else {
            return Err(std::io::Error::other(format!(
                "recording: no channel {topic} (a stream the recording was not made for)"
            )));
        };
        let seq = self.sequence.entry(channel_id).or_insert(0);
        *seq += 1;
        let time = crate::view::draw::sim_ns(tick, self.dt);
        self.writer
            .write_to_known_channel(
                &MessageHeader {
                    channel_id,
                    sequence: *seq,
                    log_time: time,
                    publish_time: time,
                },
                bytes,
            )
            .map_err(std::io::Error::other)
    }

    fn t(&self, tick: u64) -> f64 {
        tick as f64 * self.dt
    }
}

impl FrameSink for McapSink {
    fn event(&mut self, channel: &str, tick: u64, value: &Value) -> std::io::Result<()> {
        self.write(channel, tick, value)
    }

    fn note(&mut self, tick: u64, warning: bool, text: &str) -> std::io::Result<()> {
        let d = self.views.line(tick, warning, text)?;
        self.write_bytes(&d.topic, d.tick, &d.bytes)
    }

    fn frame(&mut self, f: &Frame<'_>) -> std::io::Result<()> {
        let k = f.tick;
        let t = self.t(k);
        for (id, m) in f.slots.iter().enumerate() {
            let Some(value) = m.as_ref().and_then(|m| message_json(m, t)) else {
                continue;
            };
            let Some(Some(topic)) = self.topics.get(id).cloned() else {
                return Err(std::io::Error::other(format!(
                    "recording: stream {id} has no channel"
                )));
            };
            self.write(&topic, k, &value)?;
        }
        for a in f.acks {
            let a: &Ack = a;
            let name = self
                .ack_names
                .get(a.participant as usize)
                .cloned()
                .unwrap_or_else(|| a.participant.to_string());
            // READY is no tick: logged at the tick it came with, with no tick (its marker,
            // u64::MAX, is past what a JavaScript reader such as Foxglove's holds exactly)
            let ready = a.header.tick == ipc_types::READY;
            let tick = (!ready).then_some(a.header.tick);
            let v = json!({ "tick": tick, "ready": ready, "participant": name,
                            "compute_ns": a.compute_ns, "wait_ns": a.wait_ns,
                            "rejected": a.rejected });
            self.write("/ack", tick.unwrap_or(k), &v)?;
        }
        for d in self.views.draw(f)? {
            self.write_bytes(&d.topic, d.tick, &d.bytes)?;
        }
        Ok(())
    }

    fn finish(&mut self) -> std::io::Result<()> {
        self.writer
            .finish()
            .map(|_| ())
            .map_err(std::io::Error::other)
    }
}
