//! `formation replay RUN.mcap --participant NAME`: re-runs one participant on exactly the
//! inputs its recording holds for it, tick by tick, through the harness that steps one task
//! (formation-tasks `harness.rs`), and compares every message it publishes with the recorded
//! one: `identical over N ticks`, or the first tick, stream and field where they part.
//! `--scenario FILE` builds the participant from another scenario (other gains, planner,
//! observer): a what-if against the recorded inputs. `--external` leaves the participant to
//! an external program, fed the same inputs over iceoryx2 ([`external`]).
//!
//! What a recording must hold (every `--record` of this version does): the metadata record
//! `formation` (run/recording/read.rs) with the resolved scenario and the wire protocol's version, the JSON channel
//! of every stream of the tick graph (the exact messages), and its summary section (written
//! when the run ends: a recording without one was cut short).

use crate::run::recording::json::{message_json, message_of};
use crate::run::recording::read::{each_message, message_counts, metadata};
use anyhow::{bail, Context, Result};
use formation_tasks::harness::Harness;
use formation_tasks::scenario::Scenario;
use formation_tasks::Role;
use ipc_types::{Message, Payload};
use serde_json::Value;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Instant;

mod external;

/// Re-run one participant against a recording and compare what it publishes.
#[derive(clap::Args, Debug)]
#[command(
    after_help = "Exit status: 0 identical, 1 the replay parts from the recording, 2 the \
                        recording or the participant could not be used.\n\nExamples:\n  \
                        formation run circle --record run.mcap\n  \
                        formation replay run.mcap --participant RF1\n  \
                        formation replay run.mcap --participant RF1 --scenario what-if.toml\n  \
                        formation replay run.mcap --participant RF2 --external &\n  \
                        python3 clients/python/examples/follower.py RF2"
)]
pub struct ReplayArgs {
    /// A recording written by `formation run --record`.
    pub recording: PathBuf,
    /// Who to replay: world, RL, RV1…RVn or RF1…RFn.
    #[arg(long)]
    pub participant: String,
    /// Build the participant from this scenario instead of the recorded one (same followers
    /// and dt: the recorded inputs are those of such a run).
    #[arg(long, value_name = "FILE", conflicts_with = "external")]
    pub scenario: Option<PathBuf>,
    /// Leave the participant to an external program (the Python client's `Participant`, e.g.
    /// clients/python/examples/follower.py): the replay is a run of its own that the program
    /// finds as it finds any run, fed the recorded inputs tick by tick.
    #[arg(long)]
    pub external: bool,
    /// With --external: seconds to wait for the program to attach, and then for each of its
    /// ticks (1 to 3600).
    #[arg(long, value_name = "S", default_value_t = 60,
          value_parser = clap::value_parser!(u64).range(1..=3600), requires = "external")]
    pub give_up: u64,
}

/// Where a replay parts from its recording.
#[derive(Debug, Clone, PartialEq)]
pub struct Parting {
    pub tick: u64,
    pub stream: String,
    pub field: String,
    pub recorded: String,
    pub replayed: String,
}

/// What a replay found.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    Identical {
        ticks: u64,
        messages: u64,
        stood_in: Option<u64>,
    },
    Parted(Parting),
}

/// The recording's messages a replay needs: by stream name and tick.
struct Recorded {
    scenario: Scenario,
    /// The ticks compared: every tick of the run, or those before a stand-in took the
    /// participant's place.
    ticks: u64,
    /// The tick from which the run went on without the participant, if it did: its recorded
    /// messages from there are the stand-in's (docs/faults.md).
    stood_in: Option<u64>,
    inputs: HashMap<(String, u64), Message>,
    outputs: HashMap<(String, u64), Value>,
}

/// The first field where `a` and `b` differ (`diag.e_x`), with both values; `t` (the time the
/// recorder wrote it at) is not a field of the message.
fn first_difference(path: &str, a: &Value, b: &Value) -> Option<(String, String, String)> {
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            let keys: std::collections::BTreeSet<&String> = x.keys().chain(y.keys()).collect();
            keys.into_iter()
                .filter(|k| !(path.is_empty() && k.as_str() == "t"))
                .find_map(|k| {
                    let p = if path.is_empty() {
                        k.clone()
                    } else {
                        format!("{path}.{k}")
                    };
                    first_difference(
                        &p,
                        x.get(k).unwrap_or(&Value::Null),
                        y.get(k).unwrap_or(&Value::Null),
                    )
                })
        }
        (Value::Array(x), Value::Array(y)) if x.len() == y.len() => x
            .iter()
            .zip(y)
            .enumerate()
            .find_map(|(i, (x, y))| first_difference(&format!("{path}[{i}]"), x, y)),
        // to the bit: −0.0 is not 0.0
        (Value::Number(x), Value::Number(y)) if x.is_f64() || y.is_f64() => {
            match x.as_f64().map(f64::to_bits) == y.as_f64().map(f64::to_bits) {
                true => None,
                false => Some((path.to_string(), a.to_string(), b.to_string())),
            }
        }
        _ if a == b => None,
        _ => Some((path.to_string(), a.to_string(), b.to_string())),
    }
}

/// The recording's topics a replay reads, each with whether it is an input of the participant
/// (or what it publishes) and its payload: what `harness` takes (with `everything_else`, every
/// stream it does not publish) and what it publishes; refused if an input lacks ticks.
fn wanted(
    path: &Path,
    scenario: &Scenario,
    harness: &Harness,
    counts: &HashMap<String, u64>,
    everything_else: bool,
) -> Result<HashMap<String, (bool, Payload)>> {
    let ticks = scenario.ticks();
    let publishes = harness.publishes();
    let streams = external::streams(scenario);
    let takes: Vec<String> = match everything_else {
        true => streams
            .keys()
            .filter(|s| !publishes.contains(s))
            .cloned()
            .collect(),
        false => harness.wants(0).into_iter().map(|(s, _)| s).collect(),
    };
    let mut wanted = HashMap::new();
    for (stream, input) in takes
        .into_iter()
        .map(|s| (s, true))
        .chain(publishes.into_iter().map(|s| (s, false)))
    {
        let topic = format!("/{stream}");
        let Some(n) = counts.get(&topic).copied() else {
            // streams a recording has no channel for (snapshots) are not compared
            continue;
        };
        if input && n < ticks.saturating_sub(1) {
            bail!(
                "{}: {topic} holds {n} messages of {ticks} ticks",
                path.display()
            );
        }
        // acks are the runtime's, not the task's
        match streams.get(&stream).copied() {
            Some(Payload::Ack | Payload::Snapshot) | None => {}
            Some(payload) => {
                wanted.insert(topic, (input, payload));
            }
        }
    }
    Ok(wanted)
}

impl Recorded {
    /// The messages of `recording` that `harness` takes and publishes.
    /// With `everything_else`, the inputs kept are every stream the participant does not
    /// publish (what an external program may read), not only those its own task takes.
    fn read(
        path: &Path,
        bytes: &[u8],
        harness_of: &dyn Fn(&Scenario) -> Result<Harness>,
        everything_else: bool,
    ) -> Result<(Self, Harness)> {
        let (summary, scenario) = metadata(path, bytes)?;
        let harness = harness_of(&scenario)?;
        let counts = message_counts(&summary);
        let count = |topic: &str| counts.get(topic).copied();
        let ticks = scenario.ticks();
        let recorded = count("/tick").unwrap_or(0);
        if recorded != ticks {
            bail!(
                "{}: holds {recorded} ticks of a run of {ticks}: it is not a whole run (cut \
                 short, damaged, or a fork's)",
                path.display()
            );
        }
        let wanted = wanted(path, &scenario, &harness, &counts, everything_else)?;
        let mut inputs = HashMap::new();
        let mut outputs = HashMap::new();
        let mut stood_in = None;
        let name = harness.task().role().name();
        each_message(path, bytes, |topic, data| {
            if topic == "/faults" {
                let f: Value = serde_json::from_slice(data).unwrap_or_default();
                if f["participant"] == name.as_str() && f["outcome"] == "went_on_without_it" {
                    // (a recording older than tick_stood_in: from its death)
                    let from = f["tick_stood_in"].as_u64().or(f["tick_detected"].as_u64());
                    if let Some(t) = from {
                        stood_in = Some(stood_in.map_or(t, |s: u64| s.min(t)));
                    }
                }
                return Ok(());
            }
            let Some((input, payload)) = wanted.get(topic) else {
                return Ok(());
            };
            let v: Value = serde_json::from_slice(data)
                .with_context(|| format!("{}: a message on {topic} is not JSON", path.display()))?;
            let stream = topic.trim_start_matches('/').to_string();
            let tick = v["tick"]
                .as_u64()
                .with_context(|| format!("{}: a message on {topic} has no tick", path.display()))?;
            if *input {
                let msg = message_of(*payload, &v, 0)
                    .with_context(|| format!("{}: {topic} of tick {tick}", path.display()))?;
                inputs.insert((stream, tick), msg);
            } else {
                outputs.insert((stream, tick), v);
            }
            Ok(())
        })?;
        if stood_in == Some(0) {
            bail!(
                "{}: the run went on without {name} from tick 0: it holds none of {name}'s own \
                 messages, only its stand-in's",
                path.display()
            );
        }
        Ok((
            Self {
                scenario,
                ticks: stood_in.map_or(ticks, |t| t.min(ticks)),
                stood_in,
                inputs,
                outputs,
            },
            harness,
        ))
    }
}

/// What message `m`, replayed at tick `k` on `stream`, says against the recording: the
/// recorded one to the bit (true), nothing to compare it with (false: a stream or tick the
/// recording has no message of), or where they part.
fn compare(r: &Recorded, k: u64, stream: String, m: &Message) -> Result<bool, Parting> {
    let Some(replayed) = message_json(m, k as f64 * r.scenario.dt) else {
        return Ok(false);
    };
    let tick = m.header().tick;
    let Some(recorded) = r.outputs.get(&(stream.clone(), tick)) else {
        if r.outputs.keys().any(|(s, _)| *s == stream) && tick < r.ticks {
            return Err(Parting {
                tick: k,
                stream,
                field: "(the message)".into(),
                recorded: "nothing".into(),
                replayed: replayed.to_string(),
            });
        }
        return Ok(false);
    };
    match first_difference("", recorded, &replayed) {
        Some((field, recorded, replayed)) => Err(Parting {
            tick: k,
            stream,
            field,
            recorded,
            replayed,
        }),
        None => Ok(true),
    }
}

/// Steps `harness` on every recorded tick and compares what it publishes.
fn replay(r: &Recorded, harness: &mut Harness) -> Result<Outcome> {
    let mut messages = 0;
    for k in 0..r.ticks {
        for (stream, tick) in harness.wants(k) {
            let Some(tick) = tick else { continue };
            let m = r.inputs.get(&(stream.clone(), tick)).with_context(|| {
                format!("the recording lacks {stream} of tick {tick} (cut short?)")
            })?;
            harness.give_message(m.clone())?;
        }
        let out: Vec<Message> = harness.step(k).to_vec();
        for m in out {
            let Some(stream) = harness.stream_of(&m) else {
                continue;
            };
            match compare(r, k, stream, &m) {
                Ok(compared) => messages += u64::from(compared),
                Err(p) => return Ok(Outcome::Parted(p)),
            }
        }
    }
    Ok(Outcome::Identical {
        ticks: r.ticks,
        messages,
        stood_in: r.stood_in,
    })
}

/// Replays `args.participant` against `args.recording` (with `--external`, a run in
/// `runtime_dir` that `stop` ends).
pub fn run(args: &ReplayArgs, runtime_dir: &Path, stop: &Arc<AtomicBool>) -> Result<Outcome> {
    let role = Role::parse(&args.participant)
        .filter(|r| r.binary().is_some() && *r != Role::Clock)
        .with_context(|| {
            format!(
                "--participant {}: replay world, RL, RVi or RFi",
                args.participant
            )
        })?;
    let bytes = std::fs::read(&args.recording)
        .with_context(|| format!("reading {}", args.recording.display()))?;
    let other = match &args.scenario {
        Some(file) => Some(crate::commands::run::load(&file.to_string_lossy(), None)?.0),
        None => None,
    };
    let harness_of = |recorded: &Scenario| -> Result<Harness> {
        let s = match &other {
            Some(o) => {
                if o.followers.len() != recorded.followers.len() || o.dt != recorded.dt {
                    bail!(
                        "--scenario: {} followers at dt = {} s, the recording {} at dt = {} s: \
                         its inputs are not those of such a run",
                        o.followers.len(),
                        o.dt,
                        recorded.followers.len(),
                        recorded.dt
                    );
                }
                o
            }
            None => recorded,
        };
        Harness::build(s, 0, role)
            .map_err(|e| anyhow::anyhow!("--participant {}: {e}", args.participant))
    };
    let (recorded, mut harness) =
        Recorded::read(&args.recording, &bytes, &harness_of, args.external)?;
    if recorded.outputs.is_empty() {
        bail!(
            "{}: holds none of the messages {} publishes",
            args.recording.display(),
            role.name()
        );
    }
    if args.external {
        let wait = std::time::Duration::from_secs(args.give_up);
        return external::replay(
            &args.recording,
            &recorded,
            &harness,
            role,
            runtime_dir,
            wait,
            stop,
        );
    }
    replay(&recorded, &mut harness)
}

pub fn main(args: ReplayArgs, runtime_dir: &Path, stop: &Arc<AtomicBool>) -> ExitCode {
    let started = Instant::now();
    match run(&args, runtime_dir, stop) {
        Ok(Outcome::Identical {
            ticks,
            messages,
            stood_in,
        }) => {
            println!(
                "identical over {ticks} ticks: {} published {messages} messages, each the recorded one to the bit ({:.2} s)",
                args.participant,
                started.elapsed().as_secs_f64()
            );
            if let Some(t) = stood_in {
                println!(
                    "(the run went on without {} from tick {t}: what the recording holds of it \
                     from there is its stand-in's, and is not compared)",
                    args.participant
                );
            }
            ExitCode::SUCCESS
        }
        Ok(Outcome::Parted(p)) => {
            println!(
                "{} parts from the recording at tick {}, on {}, field {}: recorded {}, replayed {}",
                args.participant, p.tick, p.stream, p.field, p.recorded, p.replayed
            );
            ExitCode::from(1)
        }
        Err(_) if stop.load(std::sync::atomic::Ordering::Relaxed) => {
            eprintln!("formation replay: interrupted");
            ExitCode::from(130)
        }
        Err(e) => {
            eprintln!("formation replay: error: {e:#}");
            ExitCode::from(2)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn fields_are_compared_to_the_bit() {
        let a = json!({"t": 1.0, "tau_r": 0.5, "diag": {"offset_x": 0.0}});
        assert_eq!(first_difference("", &a, &a), None);
        // t is the recorder's, not the message's
        let later = json!({"t": 2.0, "tau_r": 0.5, "diag": {"offset_x": 0.0}});
        assert_eq!(first_difference("", &a, &later), None);
        let negative_zero = json!({"t": 1.0, "tau_r": 0.5, "diag": {"offset_x": -0.0}});
        assert_eq!(
            first_difference("", &a, &negative_zero),
            Some(("diag.offset_x".into(), "0.0".into(), "-0.0".into()))
        );
        let ulp = json!({"t": 1.0, "tau_r": f64::from_bits(0.5f64.to_bits() + 1), "diag": {"offset_x": 0.0}});
        assert_eq!(
            first_difference("", &a, &ulp).map(|d| d.0),
            Some("tau_r".to_string())
        );
    }
}
