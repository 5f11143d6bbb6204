//! Fault injection: `--fault kill:RF1@12s`, `--fault stop:RL@5s+2s`,
//! `--fault delay:RV2@3s+1s=30ms` (times in simulated seconds, or `@1200` in ticks), and what
//! the summary says about each fault.

use anyhow::{bail, Context, Result};
use formation_tasks::{Role, Roster};
use serde::Serialize;

/// The longest stop (wall seconds): a participant stopped for longer is better killed.
pub const MAX_STOP_S: f64 = 3600.0;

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

/// A fault asked for while the run goes (`formation fault`, a viewer's fault service): the
/// `--fault` syntax without the time, for now, or the end of a stop.
#[derive(Debug, Clone, PartialEq)]
pub enum LiveFault {
    /// `kill:RF1`, `stop:RL+2s` (`stop:RL`: until `cont:RL`), `delay:RV2+1s=30ms`; its tick
    /// is set when it goes out.
    Now(FaultSpec),
    /// `cont:RL`: ends a stop now.
    Cont(Role),
}

impl LiveFault {
    /// Parses `kind:PARTICIPANT[+LENGTH][=DELAY]` or `cont:PARTICIPANT`, checked against the
    /// run's `roster` and its peers' `give_up_s`.
    pub fn parse(text: &str, dt: f64, roster: &Roster, give_up_s: u64) -> Result<Self> {
        let usage = "a fault is kind:PARTICIPANT, e.g. kill:RF1, stop:RL+2s (stop:RL, then \
                     cont:RL), delay:RV2+1s=30ms";
        let (kind, rest) = text
            .split_once(':')
            .with_context(|| format!("fault {text:?}: {usage}"))?;
        let who_end = rest.find(['+', '=', '@']).unwrap_or(rest.len());
        if rest[who_end..].starts_with('@') {
            bail!("fault {text:?}: it goes out now, so it has no time (@…): {usage}");
        }
        let (who, tail) = rest.split_at(who_end);
        let target = Role::parse(who)
            .filter(|r| *r != Role::Recorder && roster.has(*r))
            .with_context(|| {
                let n = roster.followers;
                format!(
                    "fault {text:?}: this run has no participant '{who}' (clock, world, RL, RV1 \
                     … RV{n}, RF1 … RF{n})"
                )
            })?;
        if kind == "cont" {
            if !tail.is_empty() {
                bail!("fault {text:?}: a cont takes nothing but the participant");
            }
            return Ok(LiveFault::Cont(target));
        }
        // a stop without a length lasts until its cont (its peers give up meanwhile if it
        // outlasts --give-up, as for any stop)
        let open_stop = kind == "stop" && tail.is_empty();
        let tail = match open_stop {
            true => format!("+{MAX_STOP_S}s"),
            false => tail.to_string(),
        };
        let spec = FaultSpec::parse_as(&format!("{kind}:{who}@0{tail}"), &format!("{text:?}"), dt)?;
        if !open_stop {
            spec.check(text, roster, u64::MAX, give_up_s)?;
        }
        Ok(LiveFault::Now(spec))
    }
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
    /// The run's tick period (s), for messages.
    pub dt: f64,
}

fn seconds(text: &str) -> Result<f64> {
    let (number, scale) = match text.strip_suffix("ms") {
        Some(ms) => (ms, 1e-3),
        None => (text.strip_suffix('s').unwrap_or(text), 1.0),
    };
    let v: f64 = number
        .parse::<f64>()
        .map(|v| v * scale)
        .with_context(|| format!("'{text}' is not a time (like 12s, 0.5s or 500ms)"))?;
    if !(v.is_finite() && v >= 0.0) {
        bail!("'{text}': a time must be a finite number ≥ 0");
    }
    Ok(v)
}

impl FaultSpec {
    /// Parses `kind:PARTICIPANT@WHEN[+LENGTH][=DELAY]`.
    pub fn parse(text: &str, dt: f64) -> Result<Self> {
        Self::parse_as(text, &format!("--fault {text}"), dt)
    }

    /// [`FaultSpec::parse`], its errors naming the fault as `shown`.
    fn parse_as(text: &str, shown: &str, dt: f64) -> Result<Self> {
        let usage = "a fault is kind:PARTICIPANT@TIME, e.g. kill:RF1@12s, stop:RL@5s+2s, \
                     delay:RV2@3s+1s=30ms or kill:world@1200 (ticks)";
        let (kind, rest) = text
            .split_once(':')
            .with_context(|| format!("{shown}: {usage}"))?;
        let kind = match kind {
            "kill" => FaultKind::Kill,
            "stop" => FaultKind::Stop,
            "delay" => FaultKind::Delay,
            other => bail!("{shown}: unknown kind '{other}' (kill, stop or delay)"),
        };
        let (who, when) = rest
            .split_once('@')
            .with_context(|| format!("{shown}: {usage}"))?;
        let target = Role::parse(who)
            .filter(|r| *r != Role::Recorder)
            .with_context(|| {
                format!("{shown}: '{who}' is no participant (clock, world, RL, RV1, RF1, …)")
            })?;
        let (when, delay) = match when.split_once('=') {
            Some((w, d)) => (w, Some(d)),
            None => (when, None),
        };
        let (at, length) = match when.split_once('+') {
            Some((a, l)) => (a, Some(seconds(l).with_context(|| shown.to_string())?)),
            None => (when, None),
        };
        let tick = if at.ends_with('s') {
            let k = seconds(at).with_context(|| shown.to_string())? / dt;
            // a time between two ticks is refused, as --from refuses it (rounding to a
            // tick would kill at another time than the one asked for)
            if k.is_finite() && (k - k.round()).abs() > 1e-6 * k.abs().max(1.0) {
                bail!("{shown}: {at} is not a tick of a run at dt = {dt} s");
            }
            // saturates for absurd times, which `check` then refuses as past the run
            k.round() as u64
        } else {
            // `tick:N` as `--from` writes it, or N
            at.strip_prefix("tick:")
                .unwrap_or(at)
                .parse()
                .with_context(|| {
                    format!("{shown}: '{at}' is neither seconds (12s) nor a tick (1200, tick:1200)")
                })?
        };
        let delay_ms = match delay {
            Some(d) => Some(
                d.strip_suffix("ms")
                    .unwrap_or(d)
                    .parse::<u64>()
                    .with_context(|| format!("{shown}: '{d}' is not a delay like 30ms"))?,
            ),
            None => None,
        };
        match kind {
            FaultKind::Stop if length.is_none() => {
                bail!("{shown}: a stop needs its length, e.g. stop:RL@5s+2s")
            }
            FaultKind::Delay if length.is_none() || delay_ms.is_none() => {
                bail!("{shown}: a delay needs its length and step delay, e.g. delay:RV2@3s+1s=30ms")
            }
            FaultKind::Kill if length.is_some() || delay_ms.is_some() => {
                bail!("{shown}: a kill takes no length")
            }
            FaultKind::Stop if length.is_some_and(|l| l > MAX_STOP_S) => {
                bail!("{shown}: a stop lasts at most {MAX_STOP_S} s")
            }
            _ => {}
        }
        Ok(Self {
            kind,
            target,
            tick,
            length_s: length,
            delay_ms,
            dt,
        })
    }

    /// Refuses a fault the run cannot have: for a participant it does not have, at a tick
    /// past its last, or a delay that outlasts how long its peers wait (`give_up_s`).
    pub fn check(&self, text: &str, roster: &Roster, ticks: u64, give_up_s: u64) -> Result<()> {
        if !roster.has(self.target) {
            let n = roster.followers;
            bail!(
                "--fault {text}: this run has no {} (it has clock, world, RL, RV1 … RV{n}, RF1 … RF{n})",
                self.target.name()
            );
        }
        if self.tick >= ticks {
            bail!(
                "--fault {text}: the run's ticks are 0 to {} (t = 0 to {} s of simulated time)",
                ticks.saturating_sub(1),
                ticks.saturating_sub(1) as f64 * self.dt
            );
        }
        if let (FaultKind::Stop, Some(len)) = (self.kind, self.length_s) {
            if len >= give_up_s as f64 {
                bail!(
                    "--fault {text}: a stop of {len} s outlasts the {give_up_s} s its peers wait \
                     (--give-up)"
                );
            }
        }
        if let Some(ms) = self.delay_ms {
            if ms >= give_up_s.saturating_mul(1000) {
                bail!(
                    "--fault {text}: a step delayed {ms} ms outlasts the {give_up_s} s its peers \
                     wait (--give-up)"
                );
            }
        }
        Ok(())
    }

    /// Whether the orchestrator sends it (a kill or stop, between two ticks); a delay its
    /// participant applies itself.
    pub fn is_signal(&self) -> bool {
        self.kind != FaultKind::Delay
    }

    /// The step delay a delayed participant applies.
    pub fn delay(&self, dt: f64) -> Option<formation_runtime::delays::Delay> {
        match (self.kind, self.length_s, self.delay_ms) {
            (FaultKind::Delay, Some(len), Some(ms)) => Some(formation_runtime::delays::Delay {
                ms,
                from: self.tick,
                ticks: (len / dt).round() as u64,
            }),
            _ => None,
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
    pub policy: formation_tasks::scenario::Policy,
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
    /// What came of it: `recovered` (restarted, caught up), `continued` (a stop ended),
    /// `delayed`, `went on without it` (hold, brake, drop), `finished before it` (the kill or
    /// stop came after the participant's last step), or `pending` (the run ended first).
    pub outcome: Outcome,
    /// Set when the participant was not killed but lost with the host it ran on (its agent,
    /// the host or the link to it gone): that host's name.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lost_with_host: Option<String>,
    /// How the process ended, for a death: `signal: 9 (SIGKILL)`, `exit status: 130` (it
    /// answered a SIGINT or SIGTERM), …; null for the others and when nobody can tell (an
    /// external program that is gone, a process killed while it started).
    pub exit: Option<String>,
    /// The first tick a stand-in published for it (under hold, brake or drop): a fork of the
    /// run (`--from`) stands in for it from that tick as this run did.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tick_stood_in: Option<u64>,
}

/// What came of a fault.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    Recovered,
    Continued,
    Delayed,
    WentOnWithoutIt,
    FinishedBeforeIt,
    /// A stopped participant died before its stop ended (nothing left to continue).
    DiedWhileStopped,
    Pending,
}

impl FaultRecord {
    /// A fault as it is injected (or, with `injected` false, observed) at `tick`.
    pub fn new(kind: FaultKind, participant: Role, injected: bool, tick: Option<u64>) -> Self {
        Self {
            kind,
            participant: participant.name(),
            policy: formation_tasks::scenario::Policy::Wait,
            injected,
            tick_injected: if injected { tick } else { None },
            tick_detected: None,
            tick_recovered: None,
            ticks_lost: 0,
            detect_ms: None,
            restart_ms: None,
            outcome: Outcome::Pending,
            lost_with_host: None,
            exit: None,
            tick_stood_in: None,
        }
    }

    /// What happened at each of its ticks, as lines of the run's log: (tick, whether it is a
    /// warning, text).
    pub fn log_lines(&self) -> Vec<(u64, bool, String)> {
        let (kind, outcome) = (serde_name(&self.kind), serde_name(&self.outcome));
        let p = &self.participant;
        let mut lines = Vec::new();
        if let Some(k) = self.tick_injected {
            lines.push((
                k,
                true,
                format!("fault: {kind} of {p} injected at tick {k}"),
            ));
        }
        if let Some(k) = self.tick_detected {
            let how = match (&self.exit, &self.lost_with_host) {
                (_, Some(host)) => format!(" (lost with host {host})"),
                (Some(exit), None) => format!(" ({exit})"),
                (None, None) => String::new(),
            };
            lines.push((
                k,
                true,
                format!("fault: {p} {kind} detected at tick {k}{how}"),
            ));
        }
        let end = self
            .tick_recovered
            .or(self.tick_detected)
            .or(self.tick_injected);
        if let Some(k) = end {
            let lost = match self.ticks_lost {
                0 => String::new(),
                n => format!(", {n} ticks stepped again"),
            };
            lines.push((k, false, format!("fault: {p} {outcome} at tick {k}{lost}")));
        }
        lines
    }
}

/// The name `summary.json` gives a fault's kind or outcome, in words.
fn serde_name(v: &impl Serialize) -> String {
    match serde_json::to_value(v) {
        Ok(serde_json::Value::String(s)) => s.replace('_', " "),
        _ => String::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn a_live_fault_is_the_fault_syntax_without_the_time() {
        let roster = Roster::new(2);
        let live = |t: &str| LiveFault::parse(t, 0.01, &roster, 30);
        match live("kill:RF1").unwrap() {
            LiveFault::Now(f) => {
                assert_eq!((f.kind, f.target), (FaultKind::Kill, Role::Follower(1)))
            }
            c => panic!("{c:?}"),
        }
        match live("stop:RL+2s").unwrap() {
            LiveFault::Now(f) => assert_eq!((f.kind, f.length_s), (FaultKind::Stop, Some(2.0))),
            c => panic!("{c:?}"),
        }
        match live("stop:RL").unwrap() {
            LiveFault::Now(f) => assert_eq!(f.length_s, Some(MAX_STOP_S)),
            c => panic!("{c:?}"),
        }
        match live("delay:RV2+1s=30ms").unwrap() {
            LiveFault::Now(f) => {
                assert_eq!(f.delay(0.01).map(|d| (d.ms, d.ticks)), Some((30, 100)))
            }
            c => panic!("{c:?}"),
        }
        assert_eq!(live("cont:RL").unwrap(), LiveFault::Cont(Role::Leader));
        for (bad, says) in [
            ("kill:RF3", "no participant 'RF3'"),
            ("kill:RF1@5s", "no time"),
            ("kill:recorder", "no participant"),
            ("nap:RF1", "unknown kind"),
            ("stop:RL+40s", "outlasts"),
            ("delay:RL+1s=31000ms", "outlasts"),
            ("cont:RL+2s", "nothing but"),
            ("RF1", "kind:PARTICIPANT"),
        ] {
            // the error names the fault as it was written, not as it is parsed
            if bad.starts_with("nap") {
                let e = format!("{:#}", live(bad).err().unwrap_or_else(|| panic!("{bad}")));
                assert!(!e.contains("@0"), "{e}");
            }
            let e = format!(
                "{:#}",
                live(bad).err().unwrap_or_else(|| panic!("{bad} parsed"))
            );
            assert!(e.contains(says), "{bad}: {e}");
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(512))]

        /// Any text parses or is refused; what parses can be injected (its lengths are
        /// durations) or is refused by the run's check.
        #[test]
        fn any_fault_text_parses_or_is_refused(
            text in "(kill|stop|delay|[a-z]{0,5})(:|)(clock|world|RL|RV[0-9]{1,3}|RF[0-9]{1,3}|[A-Za-z]{0,4})(@|)([0-9.e+-]{0,12}s?)(\\+[0-9.e+-]{0,12}s?)?(=[0-9-]{0,8}(ms)?)?",
            dt in prop_oneof![Just(0.01), 1e-9f64..10.0],
        ) {
            if let Ok(f) = FaultSpec::parse(&text, dt) {
                if let Some(l) = f.length_s {
                    prop_assert!(std::time::Duration::try_from_secs_f64(l).is_ok(), "{text}");
                }
                let _ = f.delay(dt);
                let _ = f.check(&text, &Roster::new(2), 12600, 30);
            }
        }
    }

    #[test]
    fn refuses_faults_the_run_cannot_have() {
        let roster = Roster::new(2);
        for (bad, says) in [
            ("kill:RF9@1s", "no RF9"),
            ("kill:RV3@1s", "no RV3"),
            ("kill:RL@126s", "ticks are 0 to 12599"),
            ("kill:RL@1e300s", "ticks are 0 to 12599"),
            ("delay:RL@1s+1s=30000ms", "outlasts"),
            ("stop:RL@1s+30s", "outlasts"),
        ] {
            let f = FaultSpec::parse(bad, 0.01).unwrap();
            let e = format!("{:#}", f.check(bad, &roster, 12600, 30).unwrap_err());
            assert!(e.contains(says), "{bad}: {e}");
        }
        let ok = FaultSpec::parse("kill:RF2@125.99s", 0.01).unwrap();
        ok.check("kill:RF2@125.99s", &roster, 12600, 30).unwrap();
    }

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
        assert_eq!(f.delay(0.01).map(|d| d.ticks), Some(100));
        let f = FaultSpec::parse("kill:world@1234", 0.01).unwrap();
        assert_eq!((f.target, f.tick), (Role::World, 1234));
        let e = FaultSpec::parse("kill:RF2@5.005s", 0.01).unwrap_err();
        assert!(format!("{e:#}").contains("not a tick"), "{e:#}");
        let f = FaultSpec::parse("kill:world@tick:1234", 0.01).unwrap();
        assert_eq!((f.target, f.tick), (Role::World, 1234));
        // a length in milliseconds, as a delay's step is
        let f = FaultSpec::parse("stop:RL@1s+500ms", 0.01).unwrap();
        assert_eq!((f.tick, f.length_s), (100, Some(0.5)));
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
            ("stop:RL@1s+1e20s", "at most 3600"),
            ("stop:RL@1s+infs", "finite"),
            ("delay:RL@1s+1s=-3ms", "not a delay"),
        ] {
            let e = format!("{:#}", FaultSpec::parse(bad, 0.01).unwrap_err());
            assert!(e.contains(says), "{bad}: {e}");
        }
    }
}
