//! What a pause costs this machine's caches: the same reads of a small working set timed back
//! to back and after sleeping as long as a paced run's tick. A paced run's processes sleep
//! between two ticks; on a machine whose caches lose what they held in that time (a virtual
//! machine whose cores serve others meanwhile), every tick of a paced run starts cold, and
//! its processes pay for it in CPU that a fast run never pays (docs/tick-cpu.md).

use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// One cache line per node of the chain.
const LINE: usize = 64;
/// The working set: well inside one core's L2 here, about what a paced tick's processes touch.
const WORKING_SET: usize = 256 * 1024;
/// The longest pause measured (a scenario's tick may be longer).
pub const LONGEST_PAUSE: Duration = Duration::from_millis(100);

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ColdCache {
    /// The working set, read one cache line at a time in a random order.
    pub working_set_kib: usize,
    /// Rounds of each kind.
    pub rounds: u32,
    /// The pause before each cold round.
    pub sleep_us: u64,
    /// One round of reads straight after the one before.
    pub hot_p50_ns: u64,
    /// One round of reads after sleeping `sleep_us`.
    pub after_sleep_p50_ns: u64,
}

impl ColdCache {
    /// Nanoseconds per cache line of the working set, hot and after the pause.
    pub fn per_line_ns(&self) -> (f64, f64) {
        let lines = (self.working_set_kib * 1024 / LINE).max(1) as f64;
        (
            self.hot_p50_ns as f64 / lines,
            self.after_sleep_p50_ns as f64 / lines,
        )
    }

    /// After the pause ÷ hot.
    pub fn times_slower(&self) -> f64 {
        self.after_sleep_p50_ns as f64 / self.hot_p50_ns.max(1) as f64
    }

    /// Whether the figures are a probe's (not zeros from an edited JSON).
    pub fn measured(&self) -> bool {
        self.working_set_kib > 0 && self.rounds > 0 && self.hot_p50_ns > 0
    }
}

/// A chain through every cache line of the working set in a random (but fixed) order: each
/// node holds the index of the next, so no read can start before the one before has ended.
fn chain() -> Vec<usize> {
    let stride = LINE / std::mem::size_of::<usize>();
    let nodes = WORKING_SET / LINE;
    let mut order: Vec<usize> = (0..nodes).collect();
    // xorshift64: the same order every run
    let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
    for i in (1..nodes).rev() {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        order.swap(i, (x % (i as u64 + 1)) as usize);
    }
    let mut next = vec![0usize; nodes * stride];
    for (i, &node) in order.iter().enumerate() {
        next[node * stride] = order[(i + 1) % nodes] * stride;
    }
    next
}

/// One walk of the whole chain, timed.
fn walk(next: &[usize]) -> Duration {
    let start = Instant::now();
    let mut at = 0;
    for _ in 0..WORKING_SET / LINE {
        at = next.get(at).copied().unwrap_or(0);
    }
    std::hint::black_box(at);
    start.elapsed()
}

fn p50(mut v: Vec<Duration>) -> u64 {
    v.sort();
    v.get(v.len() / 2).map_or(0, |d| d.as_nanos() as u64)
}

/// `rounds` walks back to back, then `rounds` walks each after sleeping `sleep` (at most
/// [`LONGEST_PAUSE`]); none once `stop` is set.
pub fn measure(sleep: Duration, rounds: u32, stop: &AtomicBool) -> Option<ColdCache> {
    let sleep = sleep.min(LONGEST_PAUSE);
    let next = chain();
    walk(&next);
    let hot = (0..rounds).map(|_| walk(&next)).collect();
    let mut cold = Vec::new();
    for _ in 0..rounds {
        if stop.load(Ordering::Relaxed) {
            return None;
        }
        std::thread::sleep(sleep);
        cold.push(walk(&next));
    }
    Some(ColdCache {
        working_set_kib: WORKING_SET / 1024,
        rounds,
        sleep_us: sleep.as_micros() as u64,
        hot_p50_ns: p50(hot),
        after_sleep_p50_ns: p50(cold),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_chain_goes_through_every_line_once() {
        let next = chain();
        let stride = LINE / std::mem::size_of::<usize>();
        let nodes = WORKING_SET / LINE;
        let mut seen = vec![false; nodes];
        let mut at = 0;
        for _ in 0..nodes {
            assert!(!seen[at / stride], "line {} visited twice", at / stride);
            seen[at / stride] = true;
            at = next[at];
        }
        assert_eq!(at, 0, "the chain closes where it began");
        assert!(seen.iter().all(|s| *s));
    }

    #[test]
    fn a_probe_reports_what_it_timed() {
        let c = measure(Duration::from_micros(100), 5, &AtomicBool::new(false)).unwrap();
        assert_eq!(c.working_set_kib, 256);
        assert_eq!(c.sleep_us, 100);
        assert!(c.measured());
        // a long tick is paused for at most LONGEST_PAUSE; a stop ends the probe
        let stop = AtomicBool::new(true);
        assert!(measure(Duration::from_secs(3600), 5, &stop).is_none());
        assert!(c.hot_p50_ns > 0 && c.after_sleep_p50_ns > 0);
        let (hot, cold) = c.per_line_ns();
        assert!(hot > 0.0 && cold > 0.0);
    }
}
