//! What `formation` prints on stdout. A reader that goes away (`formation ps --all | head`)
//! is no error: printing stops quietly, and a command that prints until stopped (`ps --watch`)
//! sees [`reader_gone`] and ends.

use std::io::Write;
use std::sync::atomic::{AtomicBool, Ordering};

static GONE: AtomicBool = AtomicBool::new(false);

/// Writes `text` to stdout and flushes; after the reader has gone, does nothing.
pub fn write(text: std::fmt::Arguments<'_>) {
    if GONE.load(Ordering::Relaxed) {
        return;
    }
    let mut out = std::io::stdout().lock();
    if out.write_fmt(text).and_then(|()| out.flush()).is_err() {
        GONE.store(true, Ordering::Relaxed);
    }
}

/// Whether stdout's reader has gone.
pub fn reader_gone() -> bool {
    GONE.load(Ordering::Relaxed)
}

/// `println!` that stops quietly when stdout's reader has gone.
#[macro_export]
macro_rules! say {
    () => { $crate::output::write(format_args!("\n")) };
    ($($arg:tt)*) => { $crate::output::write(format_args!("{}\n", format_args!($($arg)*))) };
}

/// `print!` that stops quietly when stdout's reader has gone.
#[macro_export]
macro_rules! say_part {
    ($($arg:tt)*) => { $crate::output::write(format_args!($($arg)*)) };
}
