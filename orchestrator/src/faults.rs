//! Fault injection: `--fault kill:RF1@12s`, `--fault stop:RL@5s+2s`,
//! `--fault delay:RV2@3s+1s=30ms` (times in simulated seconds, or `@1200` in ticks), and what
//! the summary says about each fault.

use anyhow::{bail, Context, Result};
use serde::Serialize;
use services::runtime::Role;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum FaultKind {
    /// SIGKILL.
    Kill,
    /// SIGSTOP, then SIGCONT after the given wall time.
    Stop,
    /// The participant adds latency to each step for a while.
    Delay,
}

/// One `--fault`.
#[derive(Debug, Clone, PartialEq)]
pub struct FaultSpec {
    pub kind: FaultKind,
    pub target: Role,
    /// The tick it happens at.
    pub tick: u64,
    /// stop: wall seconds stopped; delay: simulated seconds delayed.
    pub length_s: Option<f64>,
    /// delay: milliseconds added to each step.
    pub delay_ms: Option<u64>,
}

fn seconds(text: &str) -> Result<f64> {
    let v: f64 = text
        .trim_end_matches('s')
        .parse()
        .with_context(|| format!("'{text}' is not a time in seconds (like 12s or 0.5s)"))?;
    if !(v.is_finite() && v >= 0.0) {
        bail!("'{text}': a time must be ≥ 0");
    }
    Ok(v)
}

impl FaultSpec {
    /// Parses `kind:PARTICIPANT@WHEN[+LENGTH][=DELAY]`.
    pub fn parse(text: &str, dt: f64) -> Result<Self> {
        let usage = "a fault is kind:PARTICIPANT@TIME, e.g. kill:RF1@12s, stop:RL@5s+2s, \
                     delay:RV2@3s+1s=30ms or kill:world@1200 (ticks)";
        let (kind, rest) = text
            .split_once(':')
            .with_context(|| format!("--fault {text}: {usage}"))?;
        let kind = match kind {
            "kill" => FaultKind::Kill,
            "stop" => FaultKind::Stop,
            "delay" => FaultKind::Delay,
            other => bail!("--fault {text}: unknown kind '{other}' (kill, stop or delay)"),
        };
        let (who, when) = rest
            .split_once('@')
            .with_context(|| format!("--fault {text}: {usage}"))?;
        let target = Role::parse(who)
            .filter(|r| *r != Role::Recorder)
            .with_context(|| {
                format!("--fault {text}: '{who}' is no participant (clock, world, RL, RV1, RF1, …)")
            })?;
        let (when, delay) = match when.split_once('=') {
            Some((w, d)) => (w, Some(d)),
            None => (when, None),
        };
        let (at, length) = match when.split_once('+') {
            Some((a, l)) => (
                a,
                Some(seconds(l).with_context(|| format!("--fault {text}"))?),
            ),
            None => (when, None),
        };
        let tick = if at.ends_with('s') {
            (seconds(at).with_context(|| format!("--fault {text}"))? / dt).round() as u64
        } else {
            at.parse().with_context(|| {
                format!("--fault {text}: '{at}' is neither seconds (12s) nor a tick")
            })?
        };
        let delay_ms = match delay {
            Some(d) => Some(
                d.trim_end_matches("ms")
                    .parse()
                    .with_context(|| format!("--fault {text}: '{d}' is not a delay like 30ms"))?,
            ),
            None => None,
        };
        match kind {
            FaultKind::Stop if length.is_none() => {
                bail!("--fault {text}: a stop needs its length, e.g. stop:RL@5s+2s")
            }
            FaultKind::Delay if length.is_none() || delay_ms.is_none() => {
                bail!("--fault {text}: a delay needs its length and step delay, e.g. delay:RV2@3s+1s=30ms")
            }
            FaultKind::Kill if length.is_some() || delay_ms.is_some() => {
                bail!("--fault {text}: a kill takes no length")
            }
            _ => {}
        }
        Ok(Self {
            kind,
            target,
            tick,
            length_s: length,
            delay_ms,
        })
    }

    /// The extra arguments a delayed participant is started with.
    pub fn delay_args(&self, dt: f64) -> Vec<String> {
        match (self.kind, self.length_s, self.delay_ms) {
            (FaultKind::Delay, Some(len), Some(ms)) => vec![
                "--delay-ms".into(),
                ms.to_string(),
                "--delay-from-tick".into(),
                self.tick.to_string(),
                "--delay-ticks".into(),
                ((len / dt).round() as u64).to_string(),
            ],
            _ => vec![],
        }
    }
}

/// A fault in `summary.json`: injected by `--fault` or `formation fault`, or observed (a
/// participant killed by anyone else).
#[derive(Debug, Clone, Serialize)]
pub struct FaultRecord {
    pub kind: FaultKind,
    pub participant: String,
    /// What the run did about it.
    pub policy: services::scenario::Policy,
    pub injected: bool,
    pub tick_injected: Option<u64>,
    pub tick_detected: Option<u64>,
    /// The tick the restarted (or continued) participant first acked.
    pub tick_recovered: Option<u64>,
    /// Ticks it had to step again from its last snapshot.
    pub ticks_lost: u64,
    /// Wall time from the kill to its detection (ms).
    pub detect_ms: Option<f64>,
    /// Wall time from detection to the restarted process's first step (ms).
    pub restart_ms: Option<f64>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_every_form() {
        let f = FaultSpec::parse("kill:RF1@12s", 0.01).unwrap();
        assert_eq!(
            (f.kind, f.target, f.tick),
            (FaultKind::Kill, Role::Follower(1), 1200)
        );
        let f = FaultSpec::parse("stop:RL@5s+2s", 0.01).unwrap();
        assert_eq!(
            (f.kind, f.tick, f.length_s),
            (FaultKind::Stop, 500, Some(2.0))
        );
        let f = FaultSpec::parse("delay:RV2@3s+1s=30ms", 0.01).unwrap();
        assert_eq!(
            (f.target, f.tick, f.delay_ms),
            (Role::Virtual(2), 300, Some(30))
        );
        assert_eq!(f.delay_args(0.01)[5], "100");
        let f = FaultSpec::parse("kill:world@1234", 0.01).unwrap();
        assert_eq!((f.target, f.tick), (Role::World, 1234));
    }

    #[test]
    fn rejects_bad_faults_clearly() {
        for (bad, says) in [
            ("kill:RF1", "kind:PARTICIPANT@TIME"),
            ("explode:RF1@1s", "unknown kind"),
            ("kill:RX1@1s", "no participant"),
            ("stop:RL@5s", "needs its length"),
            ("kill:RL@abc", "neither seconds"),
            ("kill:recorder@1s", "no participant"),
        ] {
            let e = format!("{:#}", FaultSpec::parse(bad, 0.01).unwrap_err());
            assert!(e.contains(says), "{bad}: {e}");
        }
    }
}
