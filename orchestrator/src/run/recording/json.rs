//! The recording's JSON channels: every message of the run as it was sent, one channel per
//! stream of the tick graph, each with its JSON schema.

use ipc_types::{
    Command, Diagnostics, Header, Message, Payload, RobotId, RobotState, Scan, ScanHit, Tick,
    VirtualState, MAX_SCAN_HITS,
};
use serde_json::{json, Value};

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

/// The JSON schema of every channel a recording has, by name.
pub(super) fn schemas() -> Vec<(&'static str, Value)> {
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

pub(super) fn state_json(s: &RobotState, t: f64) -> Value {
    json!({ "tick": s.header.tick, "t": t, "robot": s.robot.name(), "x": s.x, "y": s.y,
            "theta": s.theta, "omega_r": s.omega_r, "omega_l": s.omega_l })
}

pub(super) fn virtual_json(v: &VirtualState, t: f64) -> Value {
    json!({ "tick": v.header.tick, "t": t, "robot": v.robot.name(), "x": v.x, "y": v.y,
            "theta": v.theta, "omega_r": v.omega_r, "omega_l": v.omega_l,
            "tau_r": v.tau_r, "tau_l": v.tau_l, "diag": diag(&v.diag) })
}

pub(super) fn command_json(c: &Command, t: f64) -> Value {
    json!({ "tick": c.header.tick, "t": t, "robot": c.robot.name(), "tau_r": c.tau_r,
            "tau_l": c.tau_l, "diag": diag(&c.diag) })
}

pub(super) fn scan_json(s: &Scan, t: f64) -> Value {
    let hits: Vec<Value> = s
        .hits()
        .iter()
        .map(|h| json!({ "obstacle": h.obstacle, "range": h.range, "bearing": h.bearing, "radius": h.radius }))
        .collect();
    json!({ "tick": s.header.tick, "t": t, "robot": s.robot.name(), "hits": hits })
}

pub(super) fn tick_json(k: &Tick) -> Value {
    json!({ "tick": k.header.tick, "t": k.t, "last": k.last == 1 })
}

/// The JSON of a message of the tick graph at time `t`, as the recording writes it (none for
/// acks and snapshots, which have channels of their own or none).
pub fn message_json(m: &Message, t: f64) -> Option<Value> {
    Some(match m {
        Message::Tick(tick) => tick_json(tick),
        Message::State(s) => state_json(s, t),
        Message::Virtual(v) => virtual_json(v, t),
        Message::Scan(s) => scan_json(s, t),
        Message::Command(c) => command_json(c, t),
        Message::Ack(_) | Message::Snapshot(_) => return None,
    })
}

/// Why a recorded message cannot be read back.
#[derive(Debug)]
pub struct Unreadable {
    pub field: String,
    pub why: &'static str,
}

impl std::fmt::Display for Unreadable {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "field {}: {}", self.field, self.why)
    }
}

impl std::error::Error for Unreadable {}

fn field<'a>(v: &'a Value, name: &str) -> Result<&'a Value, Unreadable> {
    v.get(name).ok_or_else(|| Unreadable {
        field: name.into(),
        why: "missing",
    })
}

fn f64_of(v: &Value, name: &str) -> Result<f64, Unreadable> {
    field(v, name)?.as_f64().ok_or_else(|| Unreadable {
        field: name.into(),
        why: "not a number",
    })
}

fn u64_of(v: &Value, name: &str) -> Result<u64, Unreadable> {
    field(v, name)?.as_u64().ok_or_else(|| Unreadable {
        field: name.into(),
        why: "not a whole number",
    })
}

fn robot_of(v: &Value) -> Result<RobotId, Unreadable> {
    field(v, "robot")?
        .as_str()
        .and_then(RobotId::parse)
        .ok_or_else(|| Unreadable {
            field: "robot".into(),
            why: "not a robot's name",
        })
}

fn diag_of(v: &Value) -> Result<Diagnostics, Unreadable> {
    let d = field(v, "diag")?;
    Ok(Diagnostics {
        ref_x: f64_of(d, "ref_x")?,
        ref_y: f64_of(d, "ref_y")?,
        e_x: f64_of(d, "e_x")?,
        e_y: f64_of(d, "e_y")?,
        eta_ref_r: f64_of(d, "eta_ref_r")?,
        eta_ref_l: f64_of(d, "eta_ref_l")?,
        offset_x: f64_of(d, "offset_x")?,
        offset_y: f64_of(d, "offset_y")?,
        tau_es_r: f64_of(d, "tau_es_r")?,
        tau_es_l: f64_of(d, "tau_es_l")?,
    })
}

/// The pose and wheel speeds of a state or virtual state written as `v`.
fn state_of(v: &Value, header: Header) -> Result<RobotState, Unreadable> {
    Ok(RobotState {
        header,
        robot: robot_of(v)?,
        x: f64_of(v, "x")?,
        y: f64_of(v, "y")?,
        theta: f64_of(v, "theta")?,
        omega_r: f64_of(v, "omega_r")?,
        omega_l: f64_of(v, "omega_l")?,
    })
}

/// The message of a stream of `payload` that the recording wrote as `v`, in run `run_id`:
/// exactly the one sent (the JSON holds every float in its shortest round-trip form).
pub fn message_of(payload: Payload, v: &Value, run_id: u64) -> Result<Message, Unreadable> {
    let header = Header::new(run_id, u64_of(v, "tick")?);
    Ok(match payload {
        Payload::Tick => Message::Tick(Tick {
            header,
            t: f64_of(v, "t")?,
            last: u32::from(field(v, "last")?.as_bool().unwrap_or(false)),
            _pad: 0,
        }),
        Payload::RobotState => Message::State(state_of(v, header)?),
        Payload::VirtualState => {
            let s = state_of(v, header)?;
            Message::Virtual(VirtualState {
                header,
                robot: s.robot,
                x: s.x,
                y: s.y,
                theta: s.theta,
                omega_r: s.omega_r,
                omega_l: s.omega_l,
                tau_r: f64_of(v, "tau_r")?,
                tau_l: f64_of(v, "tau_l")?,
                diag: diag_of(v)?,
            })
        }
        Payload::Command => Message::Command(Command {
            header,
            robot: robot_of(v)?,
            tau_r: f64_of(v, "tau_r")?,
            tau_l: f64_of(v, "tau_l")?,
            diag: diag_of(v)?,
        }),
        Payload::Scan => {
            let hits = field(v, "hits")?.as_array().ok_or_else(|| Unreadable {
                field: "hits".into(),
                why: "not a list",
            })?;
            if hits.len() > MAX_SCAN_HITS {
                return Err(Unreadable {
                    field: "hits".into(),
                    why: "more hits than a scan holds",
                });
            }
            let mut scan = Scan {
                header,
                robot: robot_of(v)?,
                count: hits.len() as u32,
                _pad: 0,
                hits: [ScanHit::default(); MAX_SCAN_HITS],
            };
            for (slot, h) in scan.hits.iter_mut().zip(hits) {
                *slot = ScanHit {
                    obstacle: u64_of(h, "obstacle")? as u32,
                    _pad: 0,
                    range: f64_of(h, "range")?,
                    bearing: f64_of(h, "bearing")?,
                    radius: f64_of(h, "radius")?,
                };
            }
            Message::Scan(scan)
        }
        Payload::Ack | Payload::Snapshot => {
            return Err(Unreadable {
                field: "payload".into(),
                why: "acks and snapshots are not replayed",
            })
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_message_read_back_from_its_json_is_the_one_written_to_the_bit() {
        let h = Header::new(7, 42);
        let odd = [0.1 + 0.2, 1e-300, -2.5e17, std::f64::consts::PI, 5e-324];
        let diag = Diagnostics {
            ref_x: odd[0],
            e_y: odd[1],
            tau_es_l: odd[2],
            ..Diagnostics::default()
        };
        let state = RobotState {
            header: h,
            robot: RobotId::follower(2),
            x: odd[0],
            y: odd[1],
            theta: odd[2],
            omega_r: odd[3],
            omega_l: odd[4],
        };
        let mut scan = Scan {
            header: h,
            robot: RobotId::follower(1),
            count: 2,
            _pad: 0,
            hits: [ScanHit::default(); MAX_SCAN_HITS],
        };
        scan.hits[1] = ScanHit {
            obstacle: 3,
            _pad: 0,
            range: odd[3],
            bearing: odd[4],
            radius: odd[0],
        };
        let messages = [
            Message::Tick(Tick {
                header: h,
                t: 0.42,
                last: 1,
                _pad: 0,
            }),
            Message::State(state),
            Message::Virtual(VirtualState {
                header: h,
                robot: RobotId::virtual_robot(1),
                x: odd[4],
                y: odd[3],
                theta: odd[2],
                omega_r: odd[1],
                omega_l: odd[0],
                tau_r: odd[2],
                tau_l: odd[3],
                diag,
            }),
            Message::Scan(scan),
            Message::Command(Command {
                header: h,
                robot: RobotId::leader(),
                tau_r: odd[4],
                tau_l: odd[1],
                diag,
            }),
        ];
        for m in messages {
            let v = message_json(&m, 0.42).unwrap();
            // as the recording holds it: text, read back
            let v: Value = serde_json::from_str(&v.to_string()).unwrap();
            let back = message_of(m.payload(), &v, 7).unwrap();
            let (mut a, mut b) = (Vec::new(), Vec::new());
            m.write_bytes(&mut a);
            back.write_bytes(&mut b);
            assert_eq!(a, b, "{m:?} came back as {back:?}");
        }
        let e = message_of(Payload::Command, &serde_json::json!({"tick": 1}), 0).unwrap_err();
        assert_eq!(e.to_string(), "field robot: missing");
    }
}
