//! What the recorder's side of a live publisher (the Foxglove view, the ROS 2 bridge) shares
//! with its thread: a state behind a lock, and a wake-up when something is put in it.

use std::sync::{Condvar, Mutex, MutexGuard};
use std::time::Duration;

pub struct Mailbox<S> {
    state: Mutex<S>,
    wake: Condvar,
}

impl<S> Mailbox<S> {
    pub fn new(state: S) -> Self {
        Self {
            state: Mutex::new(state),
            wake: Condvar::new(),
        }
    }

    /// The state (a panic while it was held does not lose it).
    pub fn lock(&self) -> MutexGuard<'_, S> {
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Wakes the publisher: something was put in.
    pub fn wake(&self) {
        self.wake.notify_one();
    }

    /// The state once `idle` no longer holds for it, or once `every` went by without a wake-up.
    pub fn wait(&self, idle: impl Fn(&S) -> bool, every: Duration) -> MutexGuard<'_, S> {
        let mut st = self.lock();
        while idle(&st) {
            let (next, timeout) = self
                .wake
                .wait_timeout(st, every)
                .unwrap_or_else(|p| p.into_inner());
            st = next;
            if timeout.timed_out() {
                break;
            }
        }
        st
    }
}
