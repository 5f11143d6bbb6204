//! The run as a viewer sees it, on Foxglove's own schemas (protobuf), live (`--foxglove`,
//! [`live`]) and in a recording (`--record`, `crate::run::recording`): both draw each tick
//! with the same [`draw::Drawing`], so a recording shows what the live view showed.
//!
//! Channels: [`TRANSFORMS`] (a frame per robot, parent `world`), [`SCENE`] (bodies, headings,
//! slots, sensor ranges, detours, obstacles), [`PATHS`] (each robot's path so far),
//! `/errors/<robot>` ([`errors::RobotErrors`], for Plot panels) and [`LOG`] (faults, stalls,
//! collisions, warnings). Every log time and stamp is the simulated time t = tick·dt from 0.

pub mod draw;
pub mod errors;
pub mod live;
pub mod mailbox;
pub mod pace;
pub mod seen;
pub mod steer;
pub mod tap;
pub mod track;

use foxglove::messages::{log, Log};

pub const TRANSFORMS: &str = "/tf";
pub const SCENE: &str = "/scene";
pub const PATHS: &str = "/paths";
pub const LOG: &str = "/log";
/// What a view's log lines are named.
const LOG_NAME: &str = "formation";

/// Note `n` as a Foxglove log line, stamped with its tick's simulated time.
pub fn log_of(n: &track::Note, dt: f64) -> Log {
    let ns = draw::sim_ns(n.tick, dt);
    Log {
        timestamp: Some(draw::stamp(ns)),
        level: match n.level {
            track::Level::Info => log::Level::Info,
            track::Level::Warning => log::Level::Warning,
        } as i32,
        message: n.text.clone(),
        name: LOG_NAME.into(),
        ..Default::default()
    }
}

#[cfg(test)]
mod tests {
    use crate::run::recording::foxglove::Views;
    use foxglove::Encode;

    /// Every string value under `v`, with the key it is under.
    fn strings<'a>(key: &str, v: &'a serde_json::Value, out: &mut Vec<(String, &'a str)>) {
        match v {
            serde_json::Value::String(s) => out.push((key.to_string(), s)),
            serde_json::Value::Array(a) => a.iter().for_each(|v| strings(key, v, out)),
            serde_json::Value::Object(m) => m.iter().for_each(|(k, v)| strings(k, v, out)),
            _ => {}
        }
    }

    #[test]
    fn the_shipped_layout_names_only_channels_and_fields_a_run_has() {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../docs/foxglove/formation.json"
        );
        let layout: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
        let channels: Vec<String> = Views::channels(2).into_iter().map(|(t, _)| t).collect();
        let schema = super::errors::RobotErrors::get_schema().unwrap();
        // a field's name in the descriptor: tag 1 of FieldDescriptorProto, length, bytes
        let has_field = |name: &str| {
            let mut want = vec![0x0a, name.len() as u8];
            want.extend_from_slice(name.as_bytes());
            schema
                .data
                .windows(want.len())
                .any(|w| w == want.as_slice())
        };
        let mut values = Vec::new();
        strings("", &layout["configById"], &mut values);
        let mut plotted = 0;
        for (key, value) in values {
            if key == "value" {
                let (topic, field) = value.split_once('.').unwrap();
                assert!(
                    channels.iter().any(|c| c == topic),
                    "{value}: no channel {topic}"
                );
                assert!(
                    has_field(field),
                    "{value}: RobotErrors has no field {field}"
                );
                plotted += 1;
            } else if key == "topicToRender" {
                assert_eq!(value, super::LOG);
            }
        }
        for topic in layout["configById"]["3D!formation"]["topics"]
            .as_object()
            .unwrap()
            .keys()
        {
            assert!(
                channels.contains(topic),
                "the 3D panel shows {topic}, which no run has"
            );
        }
        assert!(plotted >= 8, "{plotted} plotted fields");
        // and the check can fail
        assert!(!has_field("no_such_field"));
    }
}
