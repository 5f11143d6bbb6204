//! The recording's JSON channels: every message of the run as it was sent, one channel per
//! stream of the tick graph, each with its JSON schema.

use ipc_types::{Command, Diagnostics, RobotState, Scan, Tick, VirtualState};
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
