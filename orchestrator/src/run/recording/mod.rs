//! `--record run.mcap`: every message of a run on its own channel, JSON-encoded with a JSON
//! schema, readable by Foxglove and by the Python `mcap` package. Log and publish times are the
//! simulated time t_k, so a recording of the same scenario is the same in process and
//! distributed, except that only distributed runs have acks and faults (on `/faults`, one
//! message per fault at the tick it was injected or, for a death nobody injected, detected).

use crate::run::faults::FaultRecord;
use anyhow::{Context, Result};
use formation_tasks::record::{Frame, FrameSink, Recorder};
use formation_tasks::{Graph, Roster};
use ipc_types::{
    Ack, Command, Diagnostics, Message, Payload, RobotState, Scan, Tick, VirtualState,
};
use mcap::records::MessageHeader;
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

/// The channel of the run's faults.
pub const FAULTS: &str = "/faults";

/// Every fault of the run, on [`FAULTS`] of `recorder`'s recording if it makes one: each
/// fault's record as the summary has it, with the tick it is logged at.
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
    }
    Ok(())
}

fn number() -> Value {
    json!({ "type": "number" })
}
fn integer() -> Value {
    json!({ "type": "integer" })
}
fn text() -> Value {
    json!({ "type": "string" })
}
fn boolean() -> Value {
    json!({ "type": "boolean" })
}
/// A value of JSON type `t`, or null.
fn or_null(t: &str) -> Value {
    json!({ "type": [t, "null"] })
}

fn object(title: &str, fields: &[(&str, Value)]) -> Value {
    let props: serde_json::Map<String, Value> = fields
        .iter()
        .map(|(k, v)| (k.to_string(), v.clone()))
        .collect();
    json!({ "title": title, "type": "object", "properties": props })
}

fn diagnostics_schema() -> Value {
    let fields: Vec<(&str, Value)> = [
        "ref_x",
        "ref_y",
        "e_x",
        "e_y",
        "eta_ref_r",
        "eta_ref_l",
        "offset_x",
        "offset_y",
        "tau_es_r",
        "tau_es_l",
    ]
    .iter()
    .map(|k| (*k, number()))
    .collect();
    object("Diagnostics", &fields)
}

fn pose_fields() -> Vec<(&'static str, Value)> {
    vec![
        ("tick", integer()),
        ("t", number()),
        ("robot", text()),
        ("x", number()),
        ("y", number()),
        ("theta", number()),
        ("omega_r", number()),
        ("omega_l", number()),
    ]
}

fn diag(d: &Diagnostics) -> Value {
    json!({
        "ref_x": d.ref_x, "ref_y": d.ref_y, "e_x": d.e_x, "e_y": d.e_y,
        "eta_ref_r": d.eta_ref_r, "eta_ref_l": d.eta_ref_l,
        "offset_x": d.offset_x, "offset_y": d.offset_y,
        "tau_es_r": d.tau_es_r, "tau_es_l": d.tau_es_l,
    })
}

/// The MCAP recording of a run of `s` at `path`, if one was asked for.
pub fn open(
    path: Option<&Path>,
    s: &formation_tasks::scenario::Scenario,
) -> Result<Option<Box<dyn FrameSink>>> {
    Ok(match path {
        Some(p) => Some(Box::new(McapSink::create(p, s.dt, s.followers.len())?)),
        None => None,
    })
}

/// The JSON schema of every channel a recording has, by name.
fn schemas() -> Vec<(&'static str, Value)> {
    let mut state = pose_fields();
    let robot_state = object("RobotState", &state);
    state.extend([
        ("tau_r", number()),
        ("tau_l", number()),
        ("diag", diagnostics_schema()),
    ]);
    let hit = object(
        "ScanHit",
        &[
            ("obstacle", integer()),
            ("range", number()),
            ("bearing", number()),
            ("radius", number()),
        ],
    );
    fn stamped(fields: &[(&'static str, Value)]) -> Vec<(&'static str, Value)> {
        let mut all = vec![("tick", integer()), ("t", number()), ("robot", text())];
        all.extend(fields.iter().cloned());
        all
    }
    vec![
        (
            "formation.Tick",
            object(
                "Tick",
                &[("tick", integer()), ("t", number()), ("last", boolean())],
            ),
        ),
        ("formation.RobotState", robot_state),
        ("formation.VirtualState", object("VirtualState", &state)),
        (
            "formation.Scan",
            object(
                "Scan",
                &stamped(&[("hits", json!({"type": "array", "items": hit}))]),
            ),
        ),
        (
            "formation.Command",
            object(
                "Command",
                &stamped(&[
                    ("tau_r", number()),
                    ("tau_l", number()),
                    ("diag", diagnostics_schema()),
                ]),
            ),
        ),
        (
            "formation.Ack",
            object(
                "Ack",
                &[
                    ("tick", or_null("integer")),
                    ("ready", boolean()),
                    ("participant", text()),
                    ("compute_ns", integer()),
                    ("wait_ns", integer()),
                    ("rejected", integer()),
                ],
            ),
        ),
        ("formation.Fault", fault_schema()),
    ]
}

/// A fault's record as `summary.json` has it, with the tick it is logged at.
fn fault_schema() -> Value {
    object(
        "Fault",
        &[
            ("tick", integer()),
            ("kind", text()),
            ("participant", text()),
            ("policy", text()),
            ("injected", boolean()),
            ("tick_injected", or_null("integer")),
            ("tick_detected", or_null("integer")),
            ("tick_recovered", or_null("integer")),
            ("ticks_lost", integer()),
            ("detect_ms", or_null("number")),
            ("restart_ms", or_null("number")),
            ("outcome", text()),
            ("lost_with_host", text()),
            ("exit", or_null("string")),
        ],
    )
}

/// An MCAP file being written.
pub struct McapSink {
    writer: mcap::Writer<BufWriter<File>>,
    dt: f64,
    channels: BTreeMap<String, u16>,
    /// The channel topic of each stream of the tick graph, by index (none for snapshots).
    topics: Vec<Option<String>>,
    sequence: BTreeMap<u16, u32>,
    ack_names: Vec<String>,
}

impl McapSink {
    pub fn create(path: &Path, dt: f64, followers: usize) -> Result<Self> {
        let file = File::create(path).with_context(|| format!("creating {}", path.display()))?;
        let mut writer = mcap::WriteOptions::new()
            .compression(None)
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
        Ok(Self {
            writer,
            dt,
            channels,
            topics,
            sequence: BTreeMap::new(),
            ack_names: graph.ackers().iter().map(|r| r.name()).collect(),
        })
    }

    fn write(&mut self, topic: &str, tick: u64, value: &Value) -> std::io::Result<()> {
        let Some(&channel_id) = self.channels.get(topic) else {
            return Err(std::io::Error::other(format!(
                "recording: no channel {topic} (a stream the recording was not made for)"
            )));
        };
        let seq = self.sequence.entry(channel_id).or_insert(0);
        *seq += 1;
        let time = (tick as f64 * self.dt * 1e9).round() as u64;
        self.writer
            .write_to_known_channel(
                &MessageHeader {
                    channel_id,
                    sequence: *seq,
                    log_time: time,
                    publish_time: time,
                },
                value.to_string().as_bytes(),
            )
            .map_err(std::io::Error::other)
    }

    fn t(&self, tick: u64) -> f64 {
        tick as f64 * self.dt
    }
}

fn state_json(s: &RobotState, t: f64) -> Value {
    json!({ "tick": s.header.tick, "t": t, "robot": s.robot.name(), "x": s.x, "y": s.y,
            "theta": s.theta, "omega_r": s.omega_r, "omega_l": s.omega_l })
}

fn virtual_json(v: &VirtualState, t: f64) -> Value {
    json!({ "tick": v.header.tick, "t": t, "robot": v.robot.name(), "x": v.x, "y": v.y,
            "theta": v.theta, "omega_r": v.omega_r, "omega_l": v.omega_l,
            "tau_r": v.tau_r, "tau_l": v.tau_l, "diag": diag(&v.diag) })
}

fn command_json(c: &Command, t: f64) -> Value {
    json!({ "tick": c.header.tick, "t": t, "robot": c.robot.name(), "tau_r": c.tau_r,
            "tau_l": c.tau_l, "diag": diag(&c.diag) })
}

fn scan_json(s: &Scan, t: f64) -> Value {
    let hits: Vec<Value> = s
        .hits()
        .iter()
        .map(|h| json!({ "obstacle": h.obstacle, "range": h.range, "bearing": h.bearing, "radius": h.radius }))
        .collect();
    json!({ "tick": s.header.tick, "t": t, "robot": s.robot.name(), "hits": hits })
}

fn tick_json(k: &Tick) -> Value {
    json!({ "tick": k.header.tick, "t": k.t, "last": k.last == 1 })
}

impl FrameSink for McapSink {
    fn event(&mut self, channel: &str, tick: u64, value: &Value) -> std::io::Result<()> {
        self.write(channel, tick, value)
    }

    fn frame(&mut self, f: &Frame<'_>) -> std::io::Result<()> {
        let k = f.tick;
        let t = self.t(k);
        for (id, m) in f.slots.iter().enumerate() {
            let Some(m) = m else { continue };
            let value = match m {
                Message::Tick(tick) => tick_json(tick),
                Message::State(s) => state_json(s, t),
                Message::Virtual(v) => virtual_json(v, t),
                Message::Scan(s) => scan_json(s, t),
                Message::Command(c) => command_json(c, t),
                Message::Ack(_) | Message::Snapshot(_) => continue,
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
        Ok(())
    }

    fn finish(&mut self) -> std::io::Result<()> {
        self.writer
            .finish()
            .map(|_| ())
            .map_err(std::io::Error::other)
    }
}
