//! How a live publisher keeps up with a run it must never slow (the Foxglove server, the ROS 2
//! bridge): it publishes the latest tick, at most every [`MIN_PERIOD`] of wall time. While
//! ticks come slower than that (`--realtime` up to 2.5) it publishes every tick; while they come
//! faster (a fast run) the latest every [`FAST_PERIOD`], about the rate a display shows, so a
//! fast run pays for no picture nobody sees.

use std::time::{Duration, Instant};

/// A publisher publishes at most this often (wall time) while it sees every tick.
pub const MIN_PERIOD: Duration = Duration::from_millis(4);
/// ... and at most this often once ticks come faster than it publishes.
pub const FAST_PERIOD: Duration = Duration::from_millis(16);

/// How fast ticks come is measured over this much wall time: long enough that a burst (a held
/// tick, then the ones after it at once) is not taken for a fast run.
pub const RATE_WINDOW: Duration = Duration::from_millis(100);

/// When a publisher may publish next.
pub struct Pace {
    /// When it last woke to publish.
    last: Instant,
    /// The first tick of the window the rate is measured over, and when it was published.
    window: Option<(u64, Instant)>,
    /// Ticks come faster than [`MIN_PERIOD`].
    fast: bool,
}

impl Default for Pace {
    fn default() -> Self {
        Self {
            last: Instant::now() - MIN_PERIOD,
            window: None,
            fast: false,
        }
    }
}

impl Pace {
    /// After a publisher published up to `tick` (`None`: nothing new): waits until it may
    /// publish again.
    pub fn wait_after(&mut self, tick: Option<u64>) {
        let now = Instant::now();
        self.observe(tick, now);
        let period = if self.fast { FAST_PERIOD } else { MIN_PERIOD };
        let next = self.last + period;
        if next > now {
            std::thread::sleep(next - now);
        }
        self.last = Instant::now();
    }

    /// Tick `tick` was published at `now`: once a [`RATE_WINDOW`] has gone by, whether ticks
    /// came faster than [`MIN_PERIOD`] over it.
    fn observe(&mut self, tick: Option<u64>, now: Instant) {
        let Some(t) = tick else {
            return;
        };
        match self.window {
            Some((first, at)) if now - at >= RATE_WINDOW => {
                if t > first {
                    let per_tick = (now - at).as_secs_f64() / (t - first) as f64;
                    self.fast = per_tick < MIN_PERIOD.as_secs_f64();
                } else {
                    self.fast = false;
                }
                self.window = Some((t, now));
            }
            Some(_) => {}
            None => self.window = Some((t, now)),
        }
    }

    /// Whether ticks come faster than [`MIN_PERIOD`] (a publisher then publishes the latest).
    pub fn fast(&self) -> bool {
        self.fast
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Ticks every `every` from `tick` on, for `ticks`, observed as they come.
    fn feed(pace: &mut Pace, start: Instant, from: u64, ticks: u64, every: Duration) -> Instant {
        let mut at = start;
        for k in from..from + ticks {
            at += every;
            pace.observe(Some(k), at);
        }
        at
    }

    #[test]
    fn real_time_ticks_are_each_published_and_a_burst_does_not_make_a_run_fast() {
        let mut pace = Pace::default();
        let t0 = Instant::now();
        // 10 ms ticks (real time): every one
        let at = feed(&mut pace, t0, 0, 30, Duration::from_millis(10));
        assert!(!pace.fast());
        // a held tick, then 20 at once, then real time again
        let at = feed(
            &mut pace,
            at + Duration::from_millis(60),
            30,
            20,
            Duration::ZERO,
        );
        assert!(!pace.fast(), "a burst inside a window");
        let at = feed(&mut pace, at, 50, 30, Duration::from_millis(10));
        assert!(!pace.fast(), "the burst stuck");
        // 5 ms ticks (--realtime 2): still every one
        let at = feed(&mut pace, at, 80, 60, Duration::from_millis(5));
        assert!(!pace.fast());
        // a fast run: 0.1 ms a tick
        let at = feed(&mut pace, at, 140, 3000, Duration::from_micros(100));
        assert!(pace.fast());
        // and paced again
        feed(&mut pace, at, 3140, 30, Duration::from_millis(10));
        assert!(!pace.fast());
        // nothing new changes nothing
        pace.observe(None, Instant::now());
        assert!(!pace.fast());
    }
}
