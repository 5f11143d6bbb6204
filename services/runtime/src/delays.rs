//! The step delays of a run's `delay` faults, as a small table in shared memory: one slot per
//! participant (milliseconds added to each step, the first tick, how many ticks), written by
//! whoever injects the fault (the orchestrator, or the agent of the participant's host) before
//! the run starts or while it goes, and read by the participant at each tick without a system
//! call. A delay changes when ticks happen, never what they compute.

use super::{RunDir, RuntimeError};
use formation_tasks::Role;
use std::os::fd::AsFd;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

/// Words of one slot: milliseconds, first tick, ticks.
const WORDS: usize = 3;

/// One participant's delay: `ms` added to each step of ticks `from .. from + ticks`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub struct Delay {
    pub ms: u64,
    pub from: u64,
    pub ticks: u64,
}

impl Delay {
    /// The time added to tick `k`'s step.
    pub fn at(&self, k: u64) -> Duration {
        let within = k >= self.from && k - self.from < self.ticks;
        match within {
            true => Duration::from_millis(self.ms),
            false => Duration::ZERO,
        }
    }
}

/// The table of a run, mapped into this process.
pub struct DelayTable {
    words: *const AtomicU64,
    slots: usize,
    len: usize,
}

// SAFETY: the mapping is shared memory read and written only through atomics
unsafe impl Send for DelayTable {}

/// The slot of `role` among the `roles` of a run (every process, in the tick graph's order).
pub fn slot_of(roles: &[Role], role: Role) -> Option<usize> {
    roles.iter().position(|r| *r == role)
}

impl DelayTable {
    /// Makes the table of run `dir` with room for `slots` participants, every delay off.
    pub fn create(dir: &RunDir, slots: usize) -> Result<Self, RuntimeError> {
        let path = dir.delays_file();
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create_new(true)
            .open(&path)
            .map_err(|e| io(&path, "making", e))?;
        let len = slots * WORDS * 8;
        file.set_len(len as u64)
            .map_err(|e| io(&path, "sizing", e))?;
        Self::map(&file, slots, len, &path)
    }

    /// Maps the table of run `dir`, if it has one.
    pub fn open(dir: &RunDir) -> Result<Option<Self>, RuntimeError> {
        let path = dir.delays_file();
        let file = match std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .open(&path)
        {
            Ok(f) => f,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(io(&path, "opening", e)),
        };
        let len = file.metadata().map_err(|e| io(&path, "reading", e))?.len() as usize;
        if len == 0 || !len.is_multiple_of(WORDS * 8) {
            return Err(RuntimeError::File {
                path: path.display().to_string(),
                problem: format!("{len} bytes is no table of delays"),
            });
        }
        Self::map(&file, len / (WORDS * 8), len, &path).map(Some)
    }

    fn map(
        file: &std::fs::File,
        slots: usize,
        len: usize,
        path: &std::path::Path,
    ) -> Result<Self, RuntimeError> {
        use rustix::mm::{mmap, MapFlags, ProtFlags};
        // SAFETY: a fresh shared mapping of the whole file, which nobody truncates while the
        // run lasts (the run's folder is removed only once every participant is gone); it is
        // accessed only as atomics, and unmapped in Drop
        let ptr = unsafe {
            mmap(
                std::ptr::null_mut(),
                len,
                ProtFlags::READ | ProtFlags::WRITE,
                MapFlags::SHARED,
                file.as_fd(),
                0,
            )
        }
        .map_err(|e| io(path, "mapping", e.into()))?;
        Ok(Self {
            words: ptr.cast::<AtomicU64>(),
            slots,
            len,
        })
    }

    fn word(&self, slot: usize, i: usize) -> Option<&AtomicU64> {
        (slot < self.slots).then(|| {
            // SAFETY: inside the mapping (slot < slots), 8-byte aligned (a page-aligned base)
            unsafe { &*self.words.add(slot * WORDS + i) }
        })
    }

    /// The delay in `slot` now (off for a slot the table does not have).
    pub fn get(&self, slot: usize) -> Delay {
        let (Some(ms), Some(from), Some(ticks)) =
            (self.word(slot, 0), self.word(slot, 1), self.word(slot, 2))
        else {
            return Delay::default();
        };
        let ticks = ticks.load(Ordering::Acquire);
        Delay {
            ms: ms.load(Ordering::Relaxed),
            from: from.load(Ordering::Relaxed),
            ticks,
        }
    }

    /// Sets the delay of `slot`; false if the table has no such slot.
    pub fn set(&self, slot: usize, d: Delay) -> bool {
        let (Some(ms), Some(from), Some(ticks)) =
            (self.word(slot, 0), self.word(slot, 1), self.word(slot, 2))
        else {
            return false;
        };
        // off while it changes, so no reader takes half of the old and half of the new
        ticks.store(0, Ordering::Release);
        ms.store(d.ms, Ordering::Relaxed);
        from.store(d.from, Ordering::Relaxed);
        ticks.store(d.ticks, Ordering::Release);
        true
    }
}

impl Drop for DelayTable {
    fn drop(&mut self) {
        // SAFETY: the mapping made in `map`, of `len` bytes, used by nothing after this
        let _ = unsafe { rustix::mm::munmap(self.words as *mut std::ffi::c_void, self.len) };
    }
}

fn io(path: &std::path::Path, what: &str, e: std::io::Error) -> RuntimeError {
    RuntimeError::File {
        path: path.display().to_string(),
        problem: format!("{what} the table of delays: {e}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::run_dir::TestRun;

    #[test]
    fn a_delay_written_by_one_mapping_is_read_by_another() {
        let run = TestRun::new("delays");
        let writer = DelayTable::create(&run.dir, 5).unwrap();
        let reader = DelayTable::open(&run.dir).unwrap().unwrap();
        assert_eq!(reader.get(3), Delay::default());
        let d = Delay {
            ms: 30,
            from: 100,
            ticks: 50,
        };
        assert!(writer.set(3, d));
        assert_eq!(reader.get(3), d);
        assert!(!writer.set(5, d), "no slot 5");
        assert_eq!(reader.get(7), Delay::default());
        assert_eq!(d.at(99), Duration::ZERO);
        assert_eq!(d.at(100), Duration::from_millis(30));
        assert_eq!(d.at(149), Duration::from_millis(30));
        assert_eq!(d.at(150), Duration::ZERO);
        // a run without a table has no delays
        let other = TestRun::new("nodelays");
        assert!(DelayTable::open(&other.dir).unwrap().is_none());
    }
}
